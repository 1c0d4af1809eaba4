//! The golden checks of `tests/tests/golden.rs` in a real browser
//! (`wasm-pack test --headless --chrome tests`): the same functions, so equal results
//! prove the native runtime bit-identical in Chromium too.

#![cfg(target_arch = "wasm32")]

wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);

include!("common/checks.rs");
