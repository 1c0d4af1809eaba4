//! The golden checks of `sutureformer-golden`, as test functions that run natively
//! (`cargo test -p sutureformer-golden`) and on wasm32 under Node
//! (`wasm-pack test --node tests`; `golden_browser.rs` runs them in Chromium): equal
//! results everywhere prove the native runtime and the renderer bit-identical across
//! targets.

include!("common/checks.rs");
