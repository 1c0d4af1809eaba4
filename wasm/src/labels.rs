//! Reading a labels file in the reference format (data-format.md §1) for a user's clip:
//! `{"labels": [{"frame_file", "pos_x", "pos_y", "is_keyframe", "confidence"}, ...]}`,
//! optionally with `width`/`height` and per-entry `frame_index`; unknown fields are
//! ignored. Refused with the entry index: missing or non-integer `pos_x/pos_y`, points
//! outside the frame, confidence outside `[0, 1]`, non-increasing `frame_index`, fewer
//! than two keyframes.

use serde_json::Value;
use sutureformer_core::geometry::FrameSize;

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

fn entry_err(index: usize, message: impl Into<String>) -> Error {
    Error::Labels {
        index: Some(index),
        message: message.into(),
    }
}

fn file_err(message: impl Into<String>) -> Error {
    Error::Labels {
        index: None,
        message: message.into(),
    }
}

/// Parses a labels file; `frame` is the clip's frame size (from the video), which the
/// file's own size, when stated, must equal. Every point must lie inside the frame.
pub fn parse(text: &[u8], frame: FrameSize) -> Result<Labels, Error> {
    let doc: Value = serde_json::from_slice(text).map_err(|e| file_err(e.to_string()))?;
    let size = |key: &str| -> Result<Option<u32>, Error> {
        match doc.get(key) {
            None => Ok(None),
            Some(v) => v
                .as_u64()
                .and_then(|n| u32::try_from(n).ok())
                .map(Some)
                .ok_or_else(|| file_err(format!("\"{key}\" is not a frame size"))),
        }
    };
    let own = match (size("width")?, size("height")?) {
        (Some(w), Some(h)) => {
            Some(FrameSize::new(w, h).map_err(|e| file_err(format!("width/height: {e}")))?)
        }
        (None, None) => None,
        _ => return Err(file_err("has only one of \"width\" and \"height\"")),
    };
    if let Some(own) = own.filter(|&o| o != frame) {
        return Err(file_err(format!(
            "says {}x{}, the video is {}x{}",
            own.width(),
            own.height(),
            frame.width(),
            frame.height()
        )));
    }
    let list = doc
        .get("labels")
        .and_then(Value::as_array)
        .ok_or_else(|| file_err("no \"labels\" array"))?;
    let mut entries: Vec<LabelEntry> = Vec::with_capacity(list.len());
    for (index, e) in list.iter().enumerate() {
        let int = |key: &str| {
            e.get(key)
                .and_then(Value::as_i64)
                .ok_or_else(|| entry_err(index, format!("\"{key}\" is missing or not an integer")))
        };
        let (x, y) = (int("pos_x")?, int("pos_y")?);
        let (sx, sy) = frame.scale();
        if !(0..=sx as i64).contains(&x) || !(0..=sy as i64).contains(&y) {
            return Err(entry_err(
                index,
                format!(
                    "({x}, {y}) is outside the {}x{} frame",
                    frame.width(),
                    frame.height()
                ),
            ));
        }
        let is_keyframe = e
            .get("is_keyframe")
            .and_then(Value::as_bool)
            .ok_or_else(|| entry_err(index, "\"is_keyframe\" is missing or not a boolean"))?;
        let confidence = e
            .get("confidence")
            .and_then(Value::as_f64)
            .filter(|c| (0.0..=1.0).contains(c))
            .ok_or_else(|| entry_err(index, "\"confidence\" is missing or not in [0, 1]"))?;
        let frame_index = match e.get("frame_index") {
            None => u32::try_from(index).map_err(|_| entry_err(index, "too many labels"))?,
            Some(v) => v
                .as_u64()
                .and_then(|n| u32::try_from(n).ok())
                .ok_or_else(|| entry_err(index, "\"frame_index\" is not a frame number"))?,
        };
        if let Some(prev) = entries.last()
            && frame_index <= prev.frame_index
        {
            return Err(entry_err(
                index,
                format!(
                    "frame_index {frame_index} does not follow {} (strictly increasing)",
                    prev.frame_index
                ),
            ));
        }
        entries.push(LabelEntry {
            frame_index,
            x,
            y,
            is_keyframe,
            confidence,
        });
    }
    let keyframes = entries.iter().filter(|e| e.is_keyframe).count();
    if keyframes < 2 {
        return Err(file_err(format!(
            "{keyframes} keyframes; a trajectory needs at least 2"
        )));
    }
    Ok(Labels {
        frame: own,
        entries,
    })
}
