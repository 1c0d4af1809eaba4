//! One module per subcommand, each with its `Args` and its `run`.

pub mod baseline;
#[cfg(feature = "onnx")]
pub mod bench;
pub mod densify;
pub mod eval;
pub mod predict;
pub mod prepare;
pub mod render;
pub mod score;
pub mod stream_check;
pub mod synth;
