//! SutureFormer in the browser: the wasm-bindgen layer of the teaching demo (`web/`).
//!
//! The JS API ([`api`], generated `.d.ts` in the wasm-pack package) is small and typed:
//!
//! - `Predictor` — from bundle bytes (verified by `sutureformer-bundle`, exactly as the
//!   CLI verifies a folder) or the embedded student ([`embedded`]); `pushImageData` /
//!   `pushRgba` a frame with its needle-tip point; `predict(n)` the rest of the path
//!   (streamed for `causal` models);
//! - `drawPath` on a `CanvasRenderingContext2D` in the paper's colours ([`draw`]);
//! - `densify` clicked keyframes with core's spline, `extrapolate` with core's
//!   extrapolators, `score` (ADE, FDE, Fréchet) with core's metrics ([`analysis`]);
//! - `SynthClip` — the embedded synthetic clip, rendered frame by frame ([`clip`]);
//! - `parseLabels` — a labels file in the reference format ([`labels`]).
//!
//! Everything below [`api`] is plain Rust (tested natively and under wasm-pack); the
//! bindings only convert types, and every error becomes a JS exception carrying the
//! [`Error`]'s message. Nothing panics on any input, and nothing is `unsafe`.
#![forbid(unsafe_code)]

pub mod analysis;
pub mod api;
pub mod clip;
pub mod draw;
pub mod embedded;
mod error;
pub mod labels;
pub mod predictor;

pub use error::Error;
