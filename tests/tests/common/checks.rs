// The golden test functions, included by golden.rs (native and Node) and
// golden_browser.rs (Chromium): one set of checks on every target.

use sutureformer_golden::native::{self, BUNDLES};
use sutureformer_golden::scene;

/// Prints a line: on stdout natively, on the console under wasm-bindgen-test.
macro_rules! report {
    ($($arg:tt)*) => {{
        #[cfg(target_arch = "wasm32")]
        wasm_bindgen_test::console_log!($($arg)*);
        #[cfg(not(target_arch = "wasm32"))]
        println!($($arg)*);
    }};
}

/// The value of a check, or a panic with its error.
fn ok<T>(r: sutureformer_golden::Result<T>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn native_matches_pytorch_on_every_golden_bundle() {
    for b in &BUNDLES {
        let got = ok(native::run_bundle(b));
        report!("{}", ok(native::check_parity(b, &got)).trim_end());
    }
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn guidance_channel_is_rebuilt_exactly() {
    for b in &BUNDLES {
        ok(native::check_guidance(b));
    }
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn native_outputs_hash_to_the_committed_values() {
    let mut report = String::new();
    let mut equal = true;
    for b in &BUNDLES {
        let h = ok(native::native_hash(b));
        let want = native::committed_hash(b.name);
        equal &= want == Some(h);
        report.push_str(&format!("{} {h:016x}\n", b.name));
    }
    report!("native output hashes:\n{}", report.trim_end());
    assert!(
        equal,
        "native output hashes differ from tests/golden/native-hash.txt:\n{report}"
    );
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn rendered_bytes_match_the_golden_hashes() {
    let got = ok(scene::check_render_hashes());
    report!("synth {}: {got:#018x?}", sutureformer_synth::VERSION);
}
