//! The crate's single error type.

use core::fmt;

/// Everything that can go wrong in this crate. No function of the crate panics; each
/// failure is reported as one of these variants.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error {
    /// A configuration range has `min > max` or a non-finite bound.
    InvalidRange {
        /// The configuration field, as spelled in [`crate::SceneConfig`].
        field: &'static str,
    },
    /// A configuration value lies outside the domain the generator supports.
    OutOfDomain {
        /// The configuration field, as spelled in [`crate::SceneConfig`].
        field: &'static str,
    },
    /// A frame index at or past the end of the clip.
    FrameIndex {
        /// The requested frame.
        frame: u32,
        /// Number of frames in the clip.
        n_frames: u32,
    },
    /// The output buffer is shorter than the rendered image.
    BufferTooSmall {
        /// Bytes the image needs (`w * h * 3`).
        needed: usize,
        /// Bytes the caller provided.
        got: usize,
    },
    /// A render window whose byte size does not fit in `usize`.
    WindowTooLarge {
        /// Requested window width.
        width: u32,
        /// Requested window height.
        height: u32,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::InvalidRange { field } => {
                write!(f, "config field `{field}`: min > max or non-finite bound")
            }
            Error::OutOfDomain { field } => {
                write!(
                    f,
                    "config field `{field}`: value outside the supported domain"
                )
            }
            Error::FrameIndex { frame, n_frames } => {
                write!(f, "frame {frame} out of range (clip has {n_frames} frames)")
            }
            Error::BufferTooSmall { needed, got } => {
                write!(f, "output buffer too small: need {needed} bytes, got {got}")
            }
            Error::WindowTooLarge { width, height } => {
                write!(f, "render window {width}x{height} is too large")
            }
        }
    }
}

impl core::error::Error for Error {}
