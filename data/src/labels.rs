//! A labels file in the reference format (data-format.md §1), from bytes and to bytes:
//! the one reader and writer the CLI's dataset reader and the browser's `parseLabels`
//! share, so that both give one file one verdict.
//!
//! `{"width"?, "height"?, "labels": [{"frame_file", "pos_x", "pos_y", "is_keyframe",
//! "confidence", "frame_index"?, "true_x"?, "true_y"?, "tip_visible"?}, ...]}`; unknown
//! fields are ignored. Refused, with the entry's index: a missing or non-integer
//! `pos_x/pos_y` (integral floats such as `3.0`, as numpy writes them, are integers),
//! points outside the frame, a confidence outside `[0, 1]`, a missing `frame_file` or
//! `is_keyframe`, a `frame_index` that does not increase or that only some entries have;
//! for the whole file: fewer than two keyframes, only one of `width`/`height`.
//!
//! Reading is two steps because a trajectory's frame size may come from elsewhere (a
//! dataset manifest, a video, a PNG) and the points are checked against it:
//! [`Document::parse`] checks the JSON and tells the file's own size
//! ([`Document::frame_size`]); [`Document::labels`] validates every entry for a frame.
//!
//! ```
//! use sutureformer_core::geometry::FrameSize;
//! use sutureformer_data::labels::Document;
//!
//! let text = br#"{"labels": [
//!     {"frame_file": "a.png", "pos_x": 1, "pos_y": 2, "is_keyframe": true, "confidence": 1.0},
//!     {"frame_file": "b.png", "pos_x": 3.0, "pos_y": 4, "is_keyframe": true, "confidence": 1}]}"#;
//! let doc = Document::parse(text).unwrap();
//! assert_eq!(doc.frame_size().unwrap(), None);
//! let labels = doc.labels(FrameSize::new(10, 10).unwrap()).unwrap();
//! assert_eq!((labels[1].x, labels[1].y), (3, 4));
//! ```

use serde::Serialize;
use serde_json::Value;
use sutureformer_core::geometry::FrameSize;

/// One labels entry (one video frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// Frame image, relative to the trajectory folder.
    pub frame_file: String,
    /// Annotated tip column (integer pixel).
    pub x: i64,
    /// Annotated tip row (integer pixel).
    pub y: i64,
    /// Whether this is an expert keyframe.
    pub is_keyframe: bool,
    /// 1.0 on keyframes, 0.45..0.9 on interpolated frames.
    pub confidence: f64,
    /// Video frame number, when the file records it (on every entry or on none).
    pub frame_index: Option<u32>,
    /// Rendered tip position (synthetic data only).
    pub truth: Option<[f64; 2]>,
    /// Whether the tip is visible (synthetic data only).
    pub tip_visible: Option<bool>,
}

/// What is wrong with a labels file; the caller adds which file it is.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LabelsError {
    /// Not JSON.
    #[error("invalid JSON: {0}")]
    Json(#[source] serde_json::Error),
    /// Well-formed JSON, but the file as a whole is invalid.
    #[error("{0}")]
    File(String),
    /// One entry is invalid.
    #[error("entry {index}: {message}")]
    Entry {
        /// Its index in `labels`.
        index: usize,
        /// What is wrong with it.
        message: String,
    },
}

/// A labels file whose JSON is valid and which has a `labels` array; its entries are
/// checked by [`labels`](Self::labels).
#[derive(Debug, Clone, PartialEq)]
pub struct Document {
    doc: Value,
}

impl Document {
    /// Parses the JSON; refuses a file without a `labels` array.
    pub fn parse(bytes: &[u8]) -> Result<Self, LabelsError> {
        let doc: Value = serde_json::from_slice(bytes).map_err(LabelsError::Json)?;
        if !doc.get("labels").is_some_and(Value::is_array) {
            return Err(LabelsError::File("no \"labels\" array".to_string()));
        }
        Ok(Self { doc })
    }

    fn entries(&self) -> &[Value] {
        self.doc
            .get("labels")
            .and_then(Value::as_array)
            .map_or(&[], Vec::as_slice)
    }

    /// The number of entries.
    pub fn len(&self) -> usize {
        self.entries().len()
    }

    /// Whether it has no entries.
    pub fn is_empty(&self) -> bool {
        self.entries().is_empty()
    }

    /// The file's own `width`/`height`: both or neither, positive integers.
    pub fn frame_size(&self) -> Result<Option<FrameSize>, LabelsError> {
        let invalid = |message: String| LabelsError::File(message);
        let dim = |name: &str| -> Result<Option<u32>, LabelsError> {
            match self.doc.get(name) {
                None | Some(Value::Null) => Ok(None),
                Some(v) => v
                    .as_u64()
                    .and_then(|n| u32::try_from(n).ok())
                    .map(Some)
                    .ok_or_else(|| {
                        invalid(format!("{name} is not a frame size in pixels (got {v})"))
                    }),
            }
        };
        match (dim("width")?, dim("height")?) {
            (Some(w), Some(h)) => FrameSize::new(w, h)
                .map(Some)
                .map_err(|e| invalid(e.to_string())),
            (None, None) => Ok(None),
            (Some(_), None) => Err(invalid("width without height".to_string())),
            (None, Some(_)) => Err(invalid("height without width".to_string())),
        }
    }

    /// The first entry's `frame_file`, when it is a string (where a reader without any
    /// stated frame size looks for one).
    pub fn first_frame_file(&self) -> Option<&str> {
        self.entries()
            .first()
            .and_then(|e| e.get("frame_file"))
            .and_then(Value::as_str)
    }

    /// Every entry, validated for a clip of `frame` (points inside it), in file order.
    pub fn labels(&self, frame: FrameSize) -> Result<Vec<Label>, LabelsError> {
        let entries = self.entries();
        let mut labels: Vec<Label> = Vec::with_capacity(entries.len());
        for (index, entry) in entries.iter().enumerate() {
            let at = |message: String| LabelsError::Entry { index, message };
            let label = parse_label(entry, frame).map_err(at)?;
            if let Some(prev) = labels.last() {
                check_order(prev, &label).map_err(at)?;
            }
            labels.push(label);
        }
        let keyframes = labels.iter().filter(|l| l.is_keyframe).count();
        if keyframes < 2 {
            return Err(LabelsError::File(format!(
                "{keyframes} keyframes; a trajectory needs at least 2"
            )));
        }
        Ok(labels)
    }
}

fn integer_field(entry: &Value, name: &str) -> Result<i64, String> {
    let v = entry
        .get(name)
        .ok_or_else(|| format!("{name} is missing"))?;
    if let Some(i) = v.as_i64() {
        return Ok(i);
    }
    // Integral floats (3.0, as numpy writes them) are integers too.
    match v.as_f64() {
        Some(f) if f.fract() == 0.0 && f.abs() < 9.0e15 => Ok(f as i64),
        _ => Err(format!("{name} is not an integer (got {v})")),
    }
}

fn parse_label(entry: &Value, frame: FrameSize) -> Result<Label, String> {
    if !entry.is_object() {
        return Err(format!("expected an object, got {entry}"));
    }
    let x = integer_field(entry, "pos_x")?;
    let y = integer_field(entry, "pos_y")?;
    if !(0..i64::from(frame.width())).contains(&x) || !(0..i64::from(frame.height())).contains(&y) {
        return Err(format!(
            "point ({x}, {y}) is outside the {}x{} frame",
            frame.width(),
            frame.height()
        ));
    }
    let is_keyframe = entry
        .get("is_keyframe")
        .ok_or("is_keyframe is missing")?
        .as_bool()
        .ok_or("is_keyframe is not a boolean")?;
    let confidence = entry
        .get("confidence")
        .ok_or("confidence is missing")?
        .as_f64()
        .ok_or("confidence is not a number")?;
    if !(0.0..=1.0).contains(&confidence) {
        return Err(format!("confidence {confidence} is outside [0, 1]"));
    }
    let frame_file = entry
        .get("frame_file")
        .ok_or("frame_file is missing")?
        .as_str()
        .ok_or("frame_file is not a string")?
        .to_string();
    let frame_index = match entry.get("frame_index") {
        None | Some(Value::Null) => None,
        Some(_) => {
            let i = integer_field(entry, "frame_index")?;
            Some(u32::try_from(i).map_err(|_| format!("frame_index {i} is out of range"))?)
        }
    };
    let truth = match (entry.get("true_x"), entry.get("true_y")) {
        (Some(a), Some(b)) => match (a.as_f64(), b.as_f64()) {
            (Some(a), Some(b)) => Some([a, b]),
            _ => return Err("true_x/true_y are not numbers".to_string()),
        },
        _ => None,
    };
    let tip_visible = entry.get("tip_visible").and_then(Value::as_bool);
    Ok(Label {
        frame_file,
        x,
        y,
        is_keyframe,
        confidence,
        frame_index,
        truth,
        tip_visible,
    })
}

fn check_order(prev: &Label, next: &Label) -> Result<(), String> {
    match (prev.frame_index, next.frame_index) {
        (Some(a), Some(b)) if b <= a => Err(format!(
            "frame_index {b} does not increase (previous entry: {a})"
        )),
        (Some(_), None) | (None, Some(_)) => {
            Err("frame_index is present in some entries but not in others".to_string())
        }
        _ => Ok(()),
    }
}

/// One entry as written to a labels file.
#[derive(Debug, Serialize)]
struct LabelOut<'a> {
    frame_file: &'a str,
    pos_x: i64,
    pos_y: i64,
    is_keyframe: bool,
    confidence: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    frame_index: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    true_x: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    true_y: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tip_visible: Option<bool>,
}

/// A labels file's bytes in the reference format, plus our `width` and `height` so the
/// file carries its own frame size: pretty JSON with a final newline.
pub fn to_bytes(frame: FrameSize, labels: &[Label]) -> Vec<u8> {
    #[derive(Serialize)]
    struct File<'a> {
        width: u32,
        height: u32,
        labels: Vec<LabelOut<'a>>,
    }
    let file = File {
        width: frame.width(),
        height: frame.height(),
        labels: labels
            .iter()
            .map(|l| LabelOut {
                frame_file: &l.frame_file,
                pos_x: l.x,
                pos_y: l.y,
                is_keyframe: l.is_keyframe,
                confidence: l.confidence,
                frame_index: l.frame_index,
                true_x: l.truth.map(|t| t[0]),
                true_y: l.truth.map(|t| t[1]),
                tip_visible: l.tip_visible,
            })
            .collect(),
    };
    // Serialising plain structs of strings, integers, floats and booleans cannot fail;
    // non-finite floats become `null`, which the reader then refuses.
    let mut bytes = serde_json::to_vec_pretty(&file).unwrap_or_default();
    bytes.push(b'\n');
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> FrameSize {
        FrameSize::new(100, 80).unwrap()
    }

    fn entry(x: &str, key: bool, extra: &str) -> String {
        format!(
            r#"{{"frame_file": "f.png", "pos_x": {x}, "pos_y": 5, "is_keyframe": {key}, "confidence": 1.0{extra}}}"#
        )
    }

    fn file(entries: &[String]) -> Vec<u8> {
        format!(r#"{{"labels": [{}]}}"#, entries.join(",")).into_bytes()
    }

    fn verdict(bytes: &[u8]) -> Result<Vec<Label>, LabelsError> {
        Document::parse(bytes)?.labels(frame())
    }

    #[test]
    fn integral_floats_are_integers_and_fractions_are_refused() {
        let l = verdict(&file(&[entry("3.0", true, ""), entry("4", true, "")])).unwrap();
        assert_eq!((l[0].x, l[1].x), (3, 4));
        let e = verdict(&file(&[entry("3.5", true, ""), entry("4", true, "")])).unwrap_err();
        assert!(
            matches!(&e, LabelsError::Entry { index: 0, message } if message.contains("not an integer")),
            "{e}"
        );
    }

    #[test]
    fn frame_index_on_some_entries_only_is_refused_naming_the_entry() {
        let e = verdict(&file(&[
            entry("1", true, r#", "frame_index": 0"#),
            entry("2", false, r#", "frame_index": 1"#),
            entry("3", true, ""),
        ]))
        .unwrap_err();
        assert!(
            matches!(&e, LabelsError::Entry { index: 2, message } if message.contains("some entries")),
            "{e}"
        );
        let e = verdict(&file(&[
            entry("1", true, r#", "frame_index": 4"#),
            entry("2", true, r#", "frame_index": 4"#),
        ]))
        .unwrap_err();
        assert!(matches!(&e, LabelsError::Entry { index: 1, .. }), "{e}");
    }

    #[test]
    fn hand_checked_refusals() {
        // Outside the 100x80 frame (x = 100 is one past the last column).
        let e = verdict(&file(&[entry("100", true, ""), entry("4", true, "")])).unwrap_err();
        assert_eq!(
            e.to_string(),
            "entry 0: point (100, 5) is outside the 100x80 frame"
        );
        let e = verdict(&file(&[entry("1", true, ""), entry("4", false, "")])).unwrap_err();
        assert_eq!(e.to_string(), "1 keyframes; a trajectory needs at least 2");
        let e = Document::parse(b"{\"labels\": 3}").unwrap_err();
        assert_eq!(e.to_string(), "no \"labels\" array");
        assert!(matches!(Document::parse(b"{"), Err(LabelsError::Json(_))));
        let d = Document::parse(br#"{"width": 4, "labels": []}"#).unwrap();
        assert_eq!(
            d.frame_size().unwrap_err().to_string(),
            "width without height"
        );
        let d = Document::parse(br#"{"width": 4, "height": 3.5, "labels": []}"#).unwrap();
        assert!(d.frame_size().is_err());
        let bad_conf = entry("1", true, "").replace("1.0}", "1.5}");
        let e = verdict(&file(&[bad_conf, entry("4", true, "")])).unwrap_err();
        assert_eq!(e.to_string(), "entry 0: confidence 1.5 is outside [0, 1]");
        let no_file = entry("1", true, "").replace(r#""frame_file": "f.png", "#, "");
        let e = verdict(&file(&[no_file, entry("4", true, "")])).unwrap_err();
        assert_eq!(e.to_string(), "entry 0: frame_file is missing");
    }

    #[test]
    fn written_files_read_back_identically() {
        let labels = vec![
            Label {
                frame_file: "000000.png".into(),
                x: 1,
                y: 2,
                is_keyframe: true,
                confidence: 1.0,
                frame_index: Some(0),
                truth: Some([1.25, 2.5]),
                tip_visible: Some(true),
            },
            Label {
                frame_file: "000001.png".into(),
                x: 99,
                y: 79,
                is_keyframe: true,
                confidence: 1.0,
                frame_index: Some(1),
                truth: None,
                tip_visible: None,
            },
        ];
        let bytes = to_bytes(frame(), &labels);
        assert_eq!(bytes.last(), Some(&b'\n'));
        let doc = Document::parse(&bytes).unwrap();
        assert_eq!(doc.frame_size().unwrap(), Some(frame()));
        assert_eq!(doc.first_frame_file(), Some("000000.png"));
        assert_eq!(doc.len(), 2);
        assert_eq!(doc.labels(frame()).unwrap(), labels);
    }
}
