//! Reading a labels file in the reference format (data-format.md §1) for a user's clip:
//! `sutureformer-data`'s reader, the one the CLI's dataset reader uses, so a file gets
//! one verdict on both surfaces. Here the frame size is the video's: a size the file
//! states must equal it, and every point must lie inside it. An entry without
//! `frame_index` (on every entry or on none) takes its position in the file.

use sutureformer_core::geometry::FrameSize;
use sutureformer_data::labels::{Document, LabelsError};

use crate::Error;

/// One labelled frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelEntry {
    /// Video frame number: the entry's `frame_index`, else its position in the file
    /// (the first label's frame is the clip's first).
    pub frame_index: u32,
    /// Tip column (integer pixel).
    pub x: i64,
    /// Tip row (integer pixel).
    pub y: i64,
    /// Whether it is an expert keyframe.
    pub is_keyframe: bool,
    /// Annotation confidence in `[0, 1]`.
    pub confidence: f64,
}

/// A parsed labels file.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// The file's own `width`/`height`, when it has them.
    pub frame: Option<FrameSize>,
    /// One entry per frame, in time order.
    pub entries: Vec<LabelEntry>,
}

fn labels_error(e: LabelsError) -> Error {
    match e {
        LabelsError::Entry { index, message } => Error::Labels {
            index: Some(index),
            message,
        },
        other => Error::Labels {
            index: None,
            message: other.to_string(),
        },
    }
}

/// Parses a labels file; `frame` is the clip's frame size (from the video), which the
/// file's own size, when stated, must equal. Every point must lie inside the frame.
pub fn parse(text: &[u8], frame: FrameSize) -> Result<Labels, Error> {
    let doc = Document::parse(text).map_err(labels_error)?;
    let own = doc.frame_size().map_err(labels_error)?;
    if let Some(own) = own.filter(|&o| o != frame) {
        return Err(Error::Labels {
            index: None,
            message: format!(
                "says {}x{}, the video is {}x{}",
                own.width(),
                own.height(),
                frame.width(),
                frame.height()
            ),
        });
    }
    let labels = doc.labels(frame).map_err(labels_error)?;
    let entries = labels
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let frame_index = match l.frame_index {
                Some(f) => f,
                None => u32::try_from(i).map_err(|_| Error::Labels {
                    index: Some(i),
                    message: "too many labels".to_string(),
                })?,
            };
            Ok(LabelEntry {
                frame_index,
                x: l.x,
                y: l.y,
                is_keyframe: l.is_keyframe,
                confidence: l.confidence,
            })
        })
        .collect::<Result<Vec<_>, Error>>()?;
    Ok(Labels {
        frame: own,
        entries,
    })
}
