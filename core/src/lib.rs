//! The portable core of SutureFormer: needle-tip trajectory prediction from endoscopic
//! video as goal-conditioned offline reinforcement learning in pixel space.
//!
//! Everything here is `#![no_std]`, allocation-free unless the `alloc` feature is on, and
//! computes every transcendental function through [`libm`] so that the same inputs give
//! the same output bits on x86-64, wasm32 and bare-metal ARM.
//!
//! | module | holds |
//! |---|---|
//! | [`geometry`] | frame size, normalised/pixel points, clamping, the 9-action table, discretisation, one rollout step |
//! | [`annotate`] | natural cubic spline densification of keyframes, confidence |
//! | [`split`] | the kfK observation/prediction split |
//! | [`extrapolate`] | test-time guidance: quadratic, hold, constant velocity, circle |
//! | [`kinematic`] | the learned kinematic predictor (ridge weights borrowed from safetensors): baseline and guidance |
//! | [`guide`] | a model's guidance source: an extrapolator or a kinematic predictor |
//! | [`metrics`] | ADE, FDE, discrete Fréchet distance, the two protocols, aggregation |
//! | [`observe`] | the crop and the guidance channel of an observed frame |
//! | [`reward`] | expert transitions, rewards and done flags for training |
//! | [`nn`] | native kernels: convolution, linear, LayerNorm, GELU, softmax, attention |
//! | [`model`] | the SutureFormer family on those kernels: zero-copy safetensors weights, coordinate features, encode, stream, policy step |
//! | [`rollout`] | the prediction loop, generic over a backend (encode + policy step) |
//! | `session` | (feature `alloc`) one streaming prediction: the track, crops and stream of a clip pushed frame by frame |
//!
//! ```
//! use sutureformer_core::geometry::{FrameSize, PixelPoint};
//! let frame = FrameSize::new(1264, 902)?;
//! let p = frame.to_normalized(PixelPoint::new(1263.0, 901.0));
//! assert_eq!((p.x, p.y), (1.0, 1.0));
//! # Ok::<(), sutureformer_core::Error>(())
//! ```
#![no_std]
#![cfg_attr(docsrs, feature(doc_cfg))]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod annotate;
mod error;
pub mod extrapolate;
pub mod geometry;
pub mod guide;
pub mod kinematic;
pub mod metrics;
pub mod model;
pub mod name;
pub mod nn;
pub mod observe;
pub mod reward;
pub mod rollout;
#[cfg(feature = "alloc")]
pub mod session;
pub mod split;
pub mod step_input;

pub use error::{Error, Result};
