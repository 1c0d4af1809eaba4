//! The plain-Rust layer under the JS API, natively (`cargo test -p sutureformer-wasm`)
//! and on wasm32 under Node (`wasm-pack test --node wasm`).

mod common;

use sutureformer_core::annotate::Keyframe;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, PixelPoint};
use sutureformer_wasm::predictor::Predictor;
use sutureformer_wasm::{analysis, clip::SynthClip, embedded, labels};

macro_rules! tests {
    ($($(#[$m:meta])* fn $name:ident() $body:block)*) => {$(
        $(#[$m])*
        #[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
        #[cfg_attr(not(target_arch = "wasm32"), test)]
        fn $name() $body
    )*};
}

/// Under Node: `Predictor.fromBundle` refuses a tampered bundle naming the file (wasm32
/// only: a `JsError` needs a JS host; natively the same verification is the bundle
/// crate's, tested there and through the CLI).
#[cfg(target_arch = "wasm32")]
#[wasm_bindgen_test::wasm_bindgen_test]
fn tampered_bundles_are_refused_by_from_bundle_naming_the_file() {
    common::tamper::every_flipped_byte_is_refused_naming_the_file();
}

/// `sutureformer predict`'s keyframe ADE of the embedded model on the embedded clip
/// (pinned in cli/tests/predict.rs too).
const EMBEDDED_ADE: f64 = 36.73;

tests! {
    fn streamed_predictions_equal_a_full_recompute_and_the_committed_hash() {
        let report = common::check_pipeline();
        #[cfg(target_arch = "wasm32")]
        wasm_bindgen_test::console_log!("{report}");
        #[cfg(not(target_arch = "wasm32"))]
        println!("{report}");
    }

    fn embedded_student_verifies_and_streams() {
        let b = embedded::bundle().unwrap();
        assert_eq!(b.guidance().name(), "causal");
        let mut p = Predictor::new(b, None).unwrap();
        assert!(p.is_empty());
        let (x, y) = common::tip(0);
        p.push_rgba(&common::frame(0), common::W, common::H, x, y, 1.0).unwrap();
        let pred = p.predict(7).unwrap();
        assert_eq!((pred.positions.len(), pred.goals.len()), (7, 7));
        let f = FrameSize::new(common::W, common::H).unwrap();
        assert!(pred.positions.iter().all(|&q| f.contains(q)));
    }

    /// The embedded model on the embedded clip (the CLI's default clip: the same seed,
    /// trajectory and pixels) streamed frame by frame up to the kf6 split gives the
    /// prediction `sutureformer predict` makes with no arguments: its keyframe ADE against
    /// the clip's labels is the value `cli/tests/predict.rs` pins (models/README.md).
    fn embedded_student_on_the_embedded_clip_scores_what_predict_scores() {
        let clip = SynthClip::embedded().unwrap();
        let f = clip.frame_size();
        let split = clip.split(sutureformer_core::split::Setting::Kf6).unwrap();
        let mut p = Predictor::new(embedded::bundle().unwrap(), None).unwrap();
        let s = p.model().crop();
        let mut win = vec![0u8; 3 * s * s];
        let labels = clip.labels().to_vec();
        for (t, l) in labels.iter().enumerate().take(split.n_obs) {
            clip.render_window(t as u32, l.x, l.y, s as u32, &mut win).unwrap();
            p.push_window(&win, f.width(), f.height(), l.x, l.y, l.confidence).unwrap();
        }
        let pred = p.predict(split.n_pred).unwrap();
        let future = &labels[split.n_obs..];
        let errors: Vec<f64> = pred
            .positions
            .iter()
            .zip(future)
            .filter(|(_, l)| l.is_keyframe)
            .map(|(q, l)| (q.x - l.x as f64).hypot(q.y - l.y as f64))
            .collect();
        assert_eq!(errors.len(), 3, "kf6 scores three predicted keyframes");
        let ade = errors.iter().sum::<f64>() / errors.len() as f64;
        assert!((ade - EMBEDDED_ADE).abs() < 0.01, "embedded model ADE {ade}");
    }

    fn bad_inputs_are_errors_naming_them() {
        let mut p = Predictor::new(common::golden("student-causal"), Some(3)).unwrap();
        let msg = |e: sutureformer_wasm::Error| e.to_string();
        assert!(msg(p.predict(3).unwrap_err()).contains("no frame"));
        let f = common::frame(0);
        let (w, h) = (common::W, common::H);
        assert!(msg(p.push_rgba(&f[4..], w, h, 1.0, 1.0, 1.0).unwrap_err()).contains("RGBA frame"));
        assert!(msg(p.push_rgba(&f, w, h, f64::NAN, 1.0, 1.0).unwrap_err()).contains("not finite"));
        assert!(msg(p.push_rgba(&f, w, h, 1.0, 1.0, 1.5).unwrap_err()).contains("confidence"));
        assert!(msg(p.push_rgba(&f, 1, 1, 1.0, 1.0, 1.0).unwrap_err()).contains("frame size"));
        // Failed pushes leave nothing behind.
        assert_eq!(p.len(), 0);
        // Far-away points are clamped into the frame.
        p.push_rgba(&f, w, h, -1e300, 1e300, 1.0).unwrap();
        assert_eq!(p.observed().next(), Some(PixelPoint::new(0.0, f64::from(h - 1))));
        let other = vec![0u8; 64 * 64 * 4];
        assert!(msg(p.push_rgba(&other, 64, 64, 1.0, 1.0, 1.0).unwrap_err()).contains("reset"));
        assert!(msg(p.predict(0).unwrap_err()).contains("frames to predict"));
        assert!(p.predict(usize::MAX).is_err());
        p.push_rgba(&f, w, h, 5.0, 5.0, 1.0).unwrap();
        p.push_rgba(&f, w, h, 5.0, 5.0, 1.0).unwrap();
        assert!(msg(p.push_rgba(&f, w, h, 5.0, 5.0, 1.0).unwrap_err()).contains("holds 3 frames"));
        p.reset().unwrap();
        p.push_rgba(&other, 64, 64, 1.0, 1.0, 1.0).unwrap();
        assert_eq!(p.predict(2).unwrap().positions.len(), 2);
        assert!(Predictor::new(common::golden("student-causal"), Some(0)).is_err());
        assert!(Predictor::new(common::golden("student-causal"), Some(1 << 20)).is_err());
    }

    fn a_reset_predictor_repeats_itself_bit_for_bit() {
        let mut p = Predictor::new(common::golden("student-causal-s3"), None).unwrap();
        let first = common::run(&mut p);
        p.reset().unwrap();
        assert_eq!(common::run(&mut p), first);
    }

    fn tampered_bundles_are_refused_like_the_cli_refuses_them() {
        let manifest = include_bytes!("../../tests/golden/student-causal/model.json");
        let mut weights = include_bytes!("../../tests/golden/student-causal/weights.safetensors").to_vec();
        let enc = include_bytes!("../../tests/golden/student-causal/encoder.onnx");
        let pol = include_bytes!("../../tests/golden/student-causal/policy.onnx");
        let last = weights.len() - 1;
        weights[last] ^= 1;
        let files = [weights, enc.to_vec(), pol.to_vec()];
        let e = sutureformer_bundle::Bundle::verify(manifest, |f| {
            sutureformer_bundle::FILES.iter().position(|&n| n == f).map(|i| files[i].clone())
        })
        .map_err(sutureformer_wasm::Error::from)
        .unwrap_err()
        .to_string();
        assert!(e.contains("weights.safetensors") && e.contains("SHA-256"), "{e}");
    }

    fn densify_and_extrapolate_use_core() {
        let f = FrameSize::new(100, 80).unwrap();
        let k = [
            Keyframe { frame_index: 2, x: 10.0, y: 10.0 },
            Keyframe { frame_index: 6, x: 50.0, y: 30.0 },
        ];
        let d = analysis::densify(&k, f).unwrap();
        // Two knots: the natural spline is the straight line.
        assert_eq!(d.len(), 5);
        assert_eq!((d[2].x, d[2].y, d[2].frame_index), (30, 20, 4));
        assert!(d[0].is_keyframe && !d[1].is_keyframe && d[4].is_keyframe);
        assert!(analysis::densify(&k[..1], f).is_err());
        let obs = [PixelPoint::new(10.0, 10.0), PixelPoint::new(20.0, 10.0)];
        let g = analysis::extrapolate(Extrapolator::ConstantVelocity, &obs, f, 3).unwrap();
        let xs: Vec<i64> = g.iter().map(|p| p.x.round() as i64).collect();
        assert_eq!(xs, [30, 40, 50]);
        assert!(analysis::extrapolate(Extrapolator::Hold, &[], f, 3).is_err());
        assert!(analysis::extrapolate(Extrapolator::Hold, &obs, f, 0).is_err());
        let s = analysis::score(&[PixelPoint::new(0.0, 0.0), PixelPoint::new(3.0, 4.0)],
            &[PixelPoint::new(0.0, 0.0), PixelPoint::new(0.0, 0.0)]).unwrap();
        assert_eq!((s.ade, s.fde, s.frechet), (2.5, 5.0, 5.0));
        assert!(analysis::score(&[], &[]).is_err());
        assert!(analysis::points(&[1.0, 2.0, 3.0]).is_err());
    }

    fn labels_in_the_reference_format_are_read_and_checked() {
        let f = FrameSize::new(100, 80).unwrap();
        let ok = br#"{"width": 100, "height": 80, "labels": [
            {"frame_file": "000000.png", "pos_x": 1, "pos_y": 2, "is_keyframe": true, "confidence": 1.0},
            {"frame_file": "000001.png", "pos_x": 3, "pos_y": 4, "is_keyframe": false, "confidence": 0.9, "extra": 1},
            {"frame_file": "000002.png", "pos_x": 99, "pos_y": 79, "is_keyframe": true, "confidence": 1.0}]}"#;
        let l = labels::parse(ok, f).unwrap();
        assert_eq!(l.entries.len(), 3);
        assert_eq!((l.entries[2].frame_index, l.entries[2].x, l.entries[2].y), (2, 99, 79));
        let bad = |text: &str| labels::parse(text.as_bytes(), f).unwrap_err().to_string();
        // The entry fields of the reference format; each case changes one thing.
        let entry = |x: &str, key: bool, extra: &str| {
            format!(
                r#"{{"frame_file": "f.png", "pos_x": {x}, "pos_y": 2, "is_keyframe": {key}, "confidence": 1{extra}}}"#
            )
        };
        let file = |entries: &[String]| format!(r#"{{"labels": [{}]}}"#, entries.join(","));
        let e = bad(&file(&[entry("1.5", true, ""), entry("3", true, "")]));
        assert!(e.contains("entry 0") && e.contains("pos_x"), "{e}");
        // Integral floats are integers (as the CLI reads them).
        let l = labels::parse(file(&[entry("1.0", true, ""), entry("3", true, "")]).as_bytes(), f)
            .unwrap();
        assert_eq!(l.entries[0].x, 1);
        let e = bad(&file(&[entry("1", true, ""), entry("100", true, "")]));
        assert!(e.contains("entry 1") && e.contains("outside"), "{e}");
        let e = bad(&file(&[entry("1", true, "").replace(r#""confidence": 1"#, r#""confidence": 1.2"#), entry("3", true, "")]));
        assert!(e.contains("confidence"), "{e}");
        let e = bad(&file(&[entry("1", true, r#", "frame_index": 5"#), entry("1", true, r#", "frame_index": 5"#)]));
        assert!(e.contains("entry 1") && e.contains("does not increase"), "{e}");
        // frame_index on some entries only is refused (as the CLI refuses it).
        let e = bad(&file(&[entry("1", true, r#", "frame_index": 5"#), entry("1", true, "")]));
        assert!(e.contains("entry 1") && e.contains("some entries"), "{e}");
        // frame_file is part of the format.
        let e = bad(&file(&[entry("1", true, "").replace(r#""frame_file": "f.png", "#, ""), entry("3", true, "")]));
        assert!(e.contains("entry 0") && e.contains("frame_file"), "{e}");
        let e = bad(&file(&[entry("1", true, "")]));
        assert!(e.contains("1 keyframes"), "{e}");
        let e = bad(r#"{"width": 64, "height": 80, "labels": []}"#);
        assert!(e.contains("64x80"), "{e}");
        assert!(bad("not json").contains("labels file"));
    }

    fn rendered_windows_stream_like_full_frames() {
        let mut c = SynthClip::embedded().unwrap();
        let f = c.frame_size();
        let (w, h) = (f.width(), f.height());
        let mut a = Predictor::new(embedded::bundle().unwrap(), None).unwrap();
        let mut b = Predictor::new(embedded::bundle().unwrap(), None).unwrap();
        let s = a.model().crop();
        let mut rgba = vec![0u8; w as usize * h as usize * 4];
        let mut win = vec![0u8; 3 * s * s];
        for (t, l) in c.labels().to_vec().iter().enumerate().take(3) {
            c.render_rgba(t as u32, &mut rgba).unwrap();
            a.push_rgba(&rgba, w, h, l.x as f64, l.y as f64, l.confidence).unwrap();
            c.render_window(t as u32, l.x, l.y, s as u32, &mut win).unwrap();
            b.push_window(&win, w, h, l.x, l.y, l.confidence).unwrap();
        }
        assert_eq!(a.predict(5).unwrap(), b.predict(5).unwrap());
        // An RGBA window (as a canvas's getImageData gives it) streams the same.
        let mut c2 = Predictor::new(embedded::bundle().unwrap(), None).unwrap();
        for (t, l) in c.labels().to_vec().iter().enumerate().take(3) {
            c.render_rgba(t as u32, &mut rgba).unwrap();
            let half = (s / 2) as i64;
            let mut rw = vec![0u8; 4 * s * s];
            for r in 0..s as i64 {
                for col in 0..s as i64 {
                    let (x, y) = (l.x - half + col, l.y - half + r);
                    if (0..i64::from(w)).contains(&x) && (0..i64::from(h)).contains(&y) {
                        let src = ((y * i64::from(w) + x) * 4) as usize;
                        let dst = ((r * s as i64 + col) * 4) as usize;
                        rw[dst..dst + 4].copy_from_slice(&rgba[src..src + 4]);
                    }
                }
            }
            c2.push_rgba_window(&rw, w, h, l.x, l.y, l.confidence).unwrap();
        }
        assert_eq!(c2.predict(5).unwrap(), b.predict(5).unwrap());
        assert!(c2.push_rgba_window(&win, w, h, 0, 0, 1.0).is_err());
        assert!(b.push_window(&win, w, h, -1, 0, 1.0).is_err());
        assert!(b.push_window(&win[1..], w, h, 0, 0, 1.0).is_err());
    }

    fn the_embedded_clip_has_densified_labels_and_renders_rgba() {
        let mut c = SynthClip::embedded().unwrap();
        let n = c.n_frames() as usize;
        assert_eq!(c.labels().len(), n);
        assert_eq!(c.labels().iter().filter(|l| l.is_keyframe).count(), 9);
        assert_eq!(c.truth().len(), n);
        let kf6 = c.split(sutureformer_core::split::Setting::Kf6).unwrap();
        assert!(kf6.n_obs > 1 && kf6.n_obs < n);
        let f = c.frame_size();
        let mut rgba = vec![0u8; f.width() as usize * f.height() as usize * 4];
        c.render_rgba(0, &mut rgba).unwrap();
        assert!(rgba.chunks_exact(4).all(|p| p[3] == 255));
        assert!(c.render_rgba(c.n_frames(), &mut rgba).is_err());
        assert!(c.render_rgba(0, &mut rgba[1..]).is_err());
    }
}
