//! SutureFormer's data formats, each read and written in one place.
//!
//! Without features (what the browser build uses): [`labels`] (the reference labels
//! format from bytes and to bytes) and [`keyframes`] (expert keyframes, the mapping of a
//! synthetic clip's keyframes and their densification into labels) and [`names`] (the
//! command-line names of its enums and `sutureformer-eval`'s, without clap). With `fs`:
//! [`dataset`] (the folder layout, `dataset.json`, splits), [`synthetic`] (the synthetic
//! dataset's naming, manifest, `scene.json` and generation), [`frames`] (where a
//! trajectory's crops come from), [`source`] (one clip with its frames), [`shards`] (the
//! training-tensor shards) and [`atomic`] (files written under a temporary name and
//! renamed). No command-line parsing lives here.

pub mod keyframes;
pub mod labels;
pub mod names;

#[cfg(feature = "fs")]
pub mod atomic;
#[cfg(feature = "fs")]
pub mod dataset;
#[cfg(feature = "fs")]
pub mod frames;
#[cfg(feature = "fs")]
pub mod shards;
#[cfg(feature = "fs")]
pub mod source;
#[cfg(feature = "fs")]
pub mod synthetic;
