//! Cross-target golden checks: one implementation, run by the same test functions
//! natively (`cargo test -p sutureformer-golden`) and on wasm32 under Node
//! (`wasm-pack test --node tests`), so that equal hashes prove bit-identical results.
//!
//! - [`run`] (`no_std`, no allocation; all this crate builds without its default `std`
//!   feature): every native output on a golden folder's inputs and their hash, shared by
//!   [`native`] and the bare-metal harness `tests/cortex-m`;
//! - [`native`]: core's native runtime on the golden bundles of `tests/golden/` (parity
//!   with PyTorch's outputs, the guidance channel rebuilt exactly, and an FNV-1a hash of
//!   every native output against `tests/golden/native-hash.txt`);
//! - [`scene`]: hashes of the bytes that `sutureformer-synth` renders;
//! - [`firmware`]: the clip of the Cortex-M firmware example and the hash of its
//!   predicted path (`tests/golden/firmware-hash.txt`), checked natively too.
//!
//! Every input is compiled in with `include_bytes!`/`include_str!`: nothing here needs a
//! file system, threads or a clock. The checks return [`Result`]; only the test
//! functions panic.
//!
//! ```
//! let h = sutureformer_golden::fnv1a(*b"a");
//! assert_eq!(h, 0xaf63_dc4c_8601_ec8c);
//! ```

#![cfg_attr(not(feature = "std"), no_std)]

pub mod firmware;
#[cfg(feature = "std")]
pub mod native;
pub mod run;
#[cfg(feature = "std")]
pub mod scene;

/// The outcome of a check: the error says what differs.
#[cfg(feature = "std")]
pub type Result<T> = core::result::Result<T, Box<dyn std::error::Error>>;

/// FNV-1a, 64 bit, over `bytes` in order.
pub fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}
