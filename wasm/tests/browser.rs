//! The wasm layer in a real browser (`wasm-pack test --headless --chrome wasm`): the
//! pipeline's committed hash, SIMD128 on, paths drawn on a canvas in the paper's
//! colours, and errors arriving in JS as exceptions with their message.

#![cfg(target_arch = "wasm32")]

mod common;

use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_test::{wasm_bindgen_test, wasm_bindgen_test_configure};
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement};

use sutureformer_wasm::api;

wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
fn streamed_predictions_equal_a_full_recompute_and_the_committed_hash() {
    let report = common::check_pipeline();
    wasm_bindgen_test::console_log!("{report}");
}

#[wasm_bindgen_test]
fn built_with_simd128_and_without_relaxed_simd() {
    assert!(api::simd128());
    // Checked when the test is compiled: a build with relaxed SIMD does not build.
    const { assert!(!cfg!(target_feature = "relaxed-simd")) };
}

fn canvas(w: u32, h: u32) -> CanvasRenderingContext2d {
    let doc = web_sys::window().unwrap().document().unwrap();
    let c: HtmlCanvasElement = doc.create_element("canvas").unwrap().dyn_into().unwrap();
    c.set_width(w);
    c.set_height(h);
    c.get_context("2d").unwrap().unwrap().dyn_into().unwrap()
}

fn pixel(ctx: &CanvasRenderingContext2d, x: f64, y: f64) -> [u8; 4] {
    let d = ctx.get_image_data(x, y, 1.0, 1.0).unwrap().data();
    [d[0], d[1], d[2], d[3]]
}

#[wasm_bindgen_test]
fn paths_are_drawn_in_the_papers_colours() {
    let ctx = canvas(100, 60);
    for (kind, y, rgb) in [
        ("observed", 10.0, [255, 221, 0]),
        ("truth", 25.0, [40, 220, 60]),
        ("prediction", 40.0, [235, 40, 40]),
    ] {
        api::draw_path(&ctx, &[10.0, y, 90.0, y], kind, 4.0)
            .map_err(JsValue::from)
            .unwrap();
        let [r, g, b, a] = pixel(&ctx, 50.0, y);
        assert_eq!(([r, g, b], a), (rgb, 255), "{kind}");
        // Nothing drawn far from the line.
        assert_eq!(pixel(&ctx, 50.0, y + 6.0)[3], 0, "{kind}");
    }
    // The baseline is dashed: its colour on the dash at the start, gaps further on.
    api::draw_path(&ctx, &[0.0, 55.0, 100.0, 55.0], "baseline", 2.0)
        .map_err(JsValue::from)
        .unwrap();
    let on: Vec<bool> = (0..60)
        .map(|x| pixel(&ctx, f64::from(x) + 0.5, 55.0)[3] == 255)
        .collect();
    assert!(on[2] && on.iter().any(|&o| !o), "{on:?}");
    assert_eq!(pixel(&ctx, 2.5, 55.0)[..3], [40, 120, 255]);
}

fn message(e: JsValue) -> String {
    e.dyn_into::<js_sys::Error>()
        .map(|e| String::from(e.message()))
        .unwrap_or_default()
}

#[wasm_bindgen_test]
fn tampered_bundles_are_refused_by_from_bundle_naming_the_file() {
    common::tamper::every_flipped_byte_is_refused_naming_the_file();
}

#[wasm_bindgen_test]
fn errors_become_js_exceptions_with_their_message() {
    let ctx = canvas(10, 10);
    let e = api::draw_path(&ctx, &[1.0, 2.0, 3.0], "truth", 1.0)
        .map_err(JsValue::from)
        .unwrap_err();
    assert!(message(e).contains("interleaved"));
    let e = api::draw_path(&ctx, &[1.0, 2.0], "purple", 1.0)
        .map_err(JsValue::from)
        .unwrap_err();
    assert!(message(e).contains("path kind"));
    let mut p = api::Predictor::embedded().map_err(JsValue::from).unwrap();
    let e = p.predict(3).map_err(JsValue::from).err().unwrap();
    assert!(message(e).contains("no frame has been pushed"));
    let e = api::Predictor::from_bundle(b"{}", b"", b"", b"", None)
        .map_err(JsValue::from)
        .err()
        .unwrap();
    assert!(message(e).contains("model.json"));
    let e = api::densify(&[0], &[1.0, 1.0], 10, 10)
        .map_err(JsValue::from)
        .err()
        .unwrap();
    assert!(message(e).contains("densifying"));
}

#[wasm_bindgen_test]
fn image_data_frames_stream_like_rgba_bytes() {
    let mut a = api::Predictor::embedded().map_err(JsValue::from).unwrap();
    let mut b = api::Predictor::embedded().map_err(JsValue::from).unwrap();
    for t in 0..3 {
        let rgba = common::frame(t);
        let (x, y) = common::tip(t);
        let img = web_sys::ImageData::new_with_u8_clamped_array_and_sh(
            wasm_bindgen::Clamped(&rgba),
            common::W,
            common::H,
        )
        .unwrap();
        a.push_image_data(&img, x, y, 1.0)
            .map_err(JsValue::from)
            .unwrap();
        b.push_rgba(
            &js_sys::Uint8Array::from(&rgba[..]),
            common::W,
            common::H,
            x,
            y,
            1.0,
        )
        .map_err(JsValue::from)
        .unwrap();
    }
    let pa = a.predict(4).map_err(JsValue::from).unwrap().positions();
    let pb = b.predict(4).map_err(JsValue::from).unwrap().positions();
    assert_eq!(pa.len(), 8);
    assert_eq!(pa, pb);
}
