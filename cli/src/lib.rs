//! The `sutureformer` command-line tool's library: the dataset reader and the commands,
//! usable from other tools and tests.

pub mod atomic;
pub mod baseline;
#[cfg(feature = "onnx")]
pub mod bench;
pub mod bundle;
pub mod dataset;
pub mod densify;
pub mod embedded;
pub mod eval;
pub mod figure;
pub mod kinematic;
pub mod kinematic_guidance;
pub mod overlay;
pub mod predict;
pub mod prepare;
pub mod render;
pub mod score;
pub mod source;
pub mod streamcheck;
pub mod synth;
