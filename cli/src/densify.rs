//! `sutureformer densify`: expert keyframes in, a labels file in the reference format out
//! (method.md §3, data-format.md §1).

use std::path::{Path, PathBuf};

use serde::Deserialize;
use sutureformer_core::annotate::{self, Keyframe};
use sutureformer_core::geometry::FrameSize;

use crate::dataset::{DatasetError, Label, write_labels};

/// The input: `{"width": W, "height": H, "keyframes": [{"frame_index": i, "x": .., "y": ..}]}`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframesFile {
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// The keyframes, in time order.
    pub keyframes: Vec<KeyframeIn>,
}

/// One keyframe of the input.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframeIn {
    /// Video frame number.
    pub frame_index: u32,
    /// Tip column in pixels.
    pub x: f64,
    /// Tip row in pixels.
    pub y: f64,
}

/// A failed densification.
#[derive(Debug, thiserror::Error)]
pub enum DensifyError {
    /// Reading or writing failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The keyframes are invalid.
    #[error("{}: {source}", path.display())]
    Keyframes {
        /// The input file.
        path: PathBuf,
        /// What the core rejected.
        #[source]
        source: sutureformer_core::Error,
    },
}

/// The frame file name the labels use for a video frame: `{frame_index:06}.png`.
pub fn frame_file_name(frame_index: u32) -> String {
    format!("{frame_index:06}.png")
}

/// Densifies keyframes into labels (frame files named by [`frame_file_name`]).
pub fn densify_labels(
    frame: FrameSize,
    keyframes: &[Keyframe],
) -> Result<Vec<Label>, sutureformer_core::Error> {
    Ok(annotate::densify_vec(keyframes, frame)?
        .into_iter()
        .map(|l| Label {
            frame_file: frame_file_name(l.frame_index),
            x: l.x,
            y: l.y,
            is_keyframe: l.is_keyframe,
            confidence: l.confidence,
            frame_index: Some(l.frame_index),
            truth: None,
            tip_visible: None,
        })
        .collect())
}

/// Reads a keyframes file and writes its labels file; returns the number of labels.
pub fn run(input: &Path, output: &Path) -> Result<usize, DensifyError> {
    let bytes = std::fs::read(input).map_err(|source| DatasetError::Io {
        path: input.to_path_buf(),
        source,
    })?;
    let file: KeyframesFile =
        serde_json::from_slice(&bytes).map_err(|source| DatasetError::Json {
            path: input.to_path_buf(),
            source,
        })?;
    let core_err = |source| DensifyError::Keyframes {
        path: input.to_path_buf(),
        source,
    };
    let frame = FrameSize::new(file.width, file.height).map_err(core_err)?;
    let keys: Vec<Keyframe> = file
        .keyframes
        .iter()
        .map(|k| Keyframe {
            frame_index: k.frame_index,
            x: k.x,
            y: k.y,
        })
        .collect();
    let labels = densify_labels(frame, &keys).map_err(core_err)?;
    write_labels(output, frame, &labels)?;
    Ok(labels.len())
}
