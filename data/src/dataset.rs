//! Reading (and writing labels of) datasets in the reference layout (data-format.md §1):
//!
//! ```text
//! <root>/dataset.json                       optional: name, frame size, patient split
//! <root>/<patient>/<trajectory>/<patient>_<trajectory>_labels.json
//! <root>/<patient>/<trajectory>/<frame files named in the labels>
//! ```
//!
//! The reader validates as the format says and rejects, naming the file and the entry:
//! missing or non-integer `pos_x/pos_y`, points outside the frame, confidence outside
//! [0, 1], fewer than two keyframes, non-increasing `frame_index`, missing frame files and
//! PNGs of another size than declared (the last two only when frames are needed).
//!
//! A trajectory's frame size comes from, in this order: the `width`/`height` of its labels
//! file, `dataset.json`, a size the user declares ([`Dataset::with_frame_size`], the
//! commands' `--frame-size WxH`, for labels-only datasets), its first frame PNG. A declared
//! size must agree with every source that is present: `dataset.json`, the labels' size and,
//! when neither exists, the first PNG; a disagreement is an error naming both sources.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sutureformer_core::geometry::{FrameSize, PixelPoint};
use sutureformer_core::split::{Setting, Skip, Split, split};

use crate::atomic::{WriteError, write_atomic};
pub use crate::labels::Label;
use crate::labels::{self, Document, LabelsError};

/// The name of the optional dataset manifest in the root folder.
pub const MANIFEST: &str = "dataset.json";

/// Everything that can be wrong with a dataset, naming the file (and entry) concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file or folder could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file is not valid JSON.
    #[error("{}: invalid JSON: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error (with line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A labels entry is invalid.
    #[error("{}: entry {index}: {message}", path.display())]
    Entry {
        /// The labels file.
        path: PathBuf,
        /// The entry's index in `labels`.
        index: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A file is well-formed JSON but its content is invalid.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The frame size can be found neither in `dataset.json`, the labels, a declared size
    /// nor a PNG.
    #[error("{}: cannot determine the frame size: no {MANIFEST} in {}, no width/height in the labels and no frame image; declare it with --frame-size WxH", path.display(), root.display())]
    NoFrameSize {
        /// The dataset root.
        root: PathBuf,
        /// The labels file whose frame size is unknown.
        path: PathBuf,
    },
    /// Two sources of a frame size disagree.
    #[error("frame size disagreement: {first} says {}x{}, {second} says {}x{}", first_size.0, first_size.1, second_size.0, second_size.1)]
    FrameSizeConflict {
        /// The first source (a file, or `--frame-size`).
        first: String,
        /// Its width and height.
        first_size: (u32, u32),
        /// The second source.
        second: String,
        /// Its width and height.
        second_size: (u32, u32),
    },
    /// A split name that the dataset does not define.
    #[error("unknown split {name:?}: the dataset defines {known}")]
    UnknownSplit {
        /// The requested split.
        name: String,
        /// The splits it has.
        known: String,
    },
    /// A split was requested but the dataset has no split definition.
    #[error("{}: no split definition: the dataset has no {MANIFEST}; name a split file", root.display())]
    NoSplit {
        /// The dataset root.
        root: PathBuf,
    },
    /// A patient named in a split has no folder.
    #[error("split {split:?} names patient {patient:?}, which has no trajectories under {}", root.display())]
    MissingPatient {
        /// The dataset root.
        root: PathBuf,
        /// The split.
        split: String,
        /// The patient id.
        patient: String,
    },
    /// A frame image named in the labels does not exist.
    #[error("{}: entry {index}: frame file {} is missing", path.display(), frame.display())]
    MissingFrame {
        /// The labels file.
        path: PathBuf,
        /// The entry's index.
        index: usize,
        /// The missing image.
        frame: PathBuf,
    },
    /// A frame image does not have the declared size.
    #[error("{}: is {found_w}x{found_h}, the dataset declares {want_w}x{want_h}", path.display())]
    FrameSizeMismatch {
        /// The image.
        path: PathBuf,
        /// Declared width.
        want_w: u32,
        /// Declared height.
        want_h: u32,
        /// Actual width.
        found_w: u32,
        /// Actual height.
        found_h: u32,
    },
    /// A frame image could not be decoded.
    #[error("{}: cannot read image: {message}", path.display())]
    Image {
        /// The image.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// Writing a file failed.
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// The patient-level split of a dataset.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Splits {
    /// Training patients.
    #[serde(default)]
    pub train: Vec<String>,
    /// Validation patients.
    #[serde(default)]
    pub val: Vec<String>,
    /// Test patients.
    #[serde(default)]
    pub test: Vec<String>,
}

impl Splits {
    /// The patients of a split by name (`train`, `val` or `test`).
    pub fn get(&self, name: &str) -> Option<&[String]> {
        match name {
            "train" => Some(&self.train),
            "val" => Some(&self.val),
            "test" => Some(&self.test),
            _ => None,
        }
    }

    /// Reads a split file: `{"train": [...], "val": [...], "test": [...]}`.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        read_json(path)
    }
}

/// `dataset.json`: our manifest of a dataset. Unknown fields are kept in `extra`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version of this manifest.
    pub format_version: u32,
    /// Dataset name.
    pub name: String,
    /// Default frame width in pixels.
    pub width: u32,
    /// Default frame height in pixels.
    pub height: u32,
    /// The patient-level split.
    pub split: Splits,
    /// Everything else (for synthetic data: the generator and its configuration).
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// Identifies a trajectory: `<patient>/<trajectory>`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TrajectoryId {
    /// Patient folder name.
    pub patient: String,
    /// Trajectory folder name.
    pub trajectory: String,
}

impl std::fmt::Display for TrajectoryId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.patient, self.trajectory)
    }
}

/// A loaded, validated trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Its id.
    pub id: TrajectoryId,
    /// Its folder.
    pub dir: PathBuf,
    /// Its frame size.
    pub frame: FrameSize,
    /// One entry per frame, in time order.
    pub labels: Vec<Label>,
}

impl Trajectory {
    /// Where the trajectory splits under a setting, or why the setting skips it.
    pub fn split(&self, setting: Setting) -> Result<Split, Skip> {
        split(self.labels.iter().map(|l| l.is_keyframe), setting)
    }

    /// The annotated tip pixels of a range of frames.
    pub fn pixels(&self, range: std::ops::Range<usize>) -> Vec<PixelPoint> {
        self.labels[range]
            .iter()
            .map(|l| PixelPoint::new(l.x as f64, l.y as f64))
            .collect()
    }
}

/// Where a trajectory lives on disk, before it is loaded.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryRef {
    /// Its id.
    pub id: TrajectoryId,
    /// Its folder.
    pub dir: PathBuf,
    /// Its labels file.
    pub labels_path: PathBuf,
}

/// A dataset found on disk: its manifest (if any) and its trajectories, sorted by id.
#[derive(Debug, Clone)]
pub struct Dataset {
    root: PathBuf,
    manifest: Option<Manifest>,
    splits: Option<Splits>,
    trajectories: Vec<TrajectoryRef>,
    frame: Option<FrameSize>,
    declared: Option<FrameSize>,
}

/// The name of a user-declared frame size in messages.
pub const DECLARED: &str = "--frame-size";

/// Parses a frame size written `WxH` (e.g. `1264x902`).
pub fn parse_frame_size(s: &str) -> Result<FrameSize, String> {
    let bad = || format!("expected a frame size WxH such as 1264x902, got {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    FrameSize::new(w, h).map_err(|e| e.to_string())
}

fn conflict(first: String, a: FrameSize, second: String, b: FrameSize) -> DatasetError {
    DatasetError::FrameSizeConflict {
        first,
        first_size: (a.width(), a.height()),
        second,
        second_size: (b.width(), b.height()),
    }
}

/// The labels file name of a trajectory: `<patient>_<trajectory>_labels.json`.
pub fn labels_file_name(id: &TrajectoryId) -> String {
    format!("{}_{}_labels.json", id.patient, id.trajectory)
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, DatasetError> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })
}

fn sorted_subdirs(dir: &Path) -> Result<Vec<(String, PathBuf)>, DatasetError> {
    let io = |source| DatasetError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        if !entry.file_type().map_err(io)?.is_dir() {
            continue;
        }
        let name = entry.file_name();
        let Some(name) = name.to_str() else {
            return Err(DatasetError::Invalid {
                path: entry.path(),
                message: "folder name is not valid UTF-8".to_string(),
            });
        };
        if !name.starts_with('.') {
            out.push((name.to_string(), entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

impl Dataset {
    /// Finds the dataset under `root`. `splits` names a split file, used when the dataset
    /// has no `dataset.json` (or to override its split).
    pub fn open(root: &Path, splits: Option<&Path>) -> Result<Self, DatasetError> {
        let manifest_path = root.join(MANIFEST);
        let manifest: Option<Manifest> = if manifest_path.exists() {
            Some(read_json(&manifest_path)?)
        } else {
            None
        };
        let frame = match &manifest {
            Some(m) => {
                Some(
                    FrameSize::new(m.width, m.height).map_err(|e| DatasetError::Invalid {
                        path: manifest_path.clone(),
                        message: e.to_string(),
                    })?,
                )
            }
            None => None,
        };
        let splits = match splits {
            Some(p) => Some(Splits::read(p)?),
            None => manifest.as_ref().map(|m| m.split.clone()),
        };
        let mut trajectories = Vec::new();
        for (patient, pdir) in sorted_subdirs(root)? {
            for (trajectory, tdir) in sorted_subdirs(&pdir)? {
                let id = TrajectoryId {
                    patient: patient.clone(),
                    trajectory,
                };
                let labels_path = tdir.join(labels_file_name(&id));
                if !labels_path.is_file() {
                    return Err(DatasetError::Invalid {
                        path: tdir,
                        message: format!(
                            "trajectory folder without its labels file {}",
                            labels_file_name(&id)
                        ),
                    });
                }
                trajectories.push(TrajectoryRef {
                    id,
                    dir: tdir,
                    labels_path,
                });
            }
        }
        Ok(Self {
            root: root.to_path_buf(),
            manifest,
            splits,
            trajectories,
            frame,
            declared: None,
        })
    }

    /// A dataset of no trajectories rooted at `dir`, for loading one loose labels file
    /// ([`Dataset::load`] of a [`TrajectoryRef`] whose frames live in `dir`): its frame
    /// size comes from the labels' own `width`/`height`, else the first frame image.
    pub fn loose(dir: &Path) -> Self {
        Self {
            root: dir.to_path_buf(),
            manifest: None,
            splits: None,
            trajectories: Vec::new(),
            frame: None,
            declared: None,
        }
    }

    /// Declares the frame size (`--frame-size`) of a dataset that may record it nowhere
    /// (no `dataset.json`, no `width`/`height` in the labels, no frames). Where the dataset
    /// does record it, the two must agree: `dataset.json` is checked here, the labels and
    /// (when they are the only other source) the first PNG of each trajectory when it is
    /// loaded.
    pub fn with_frame_size(mut self, frame: FrameSize) -> Result<Self, DatasetError> {
        if let Some(m) = self.frame
            && m != frame
        {
            return Err(conflict(
                DECLARED.to_string(),
                frame,
                self.root.join(MANIFEST).display().to_string(),
                m,
            ));
        }
        self.declared = Some(frame);
        Ok(self)
    }

    /// The declared frame size, if any.
    pub fn declared_frame_size(&self) -> Option<FrameSize> {
        self.declared
    }

    /// The dataset's root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `dataset.json`, when present.
    pub fn manifest(&self) -> Option<&Manifest> {
        self.manifest.as_ref()
    }

    /// Whether a patient split is defined (by `dataset.json` or a split file).
    pub fn has_splits(&self) -> bool {
        self.splits.is_some()
    }

    /// Every trajectory found, sorted by id.
    pub fn trajectories(&self) -> &[TrajectoryRef] {
        &self.trajectories
    }

    /// The trajectories of a named split (`None`: all of them). Every patient the split
    /// names must have trajectories.
    pub fn select(&self, split: Option<&str>) -> Result<Vec<&TrajectoryRef>, DatasetError> {
        let Some(name) = split else {
            return Ok(self.trajectories.iter().collect());
        };
        let splits = self.splits.as_ref().ok_or_else(|| DatasetError::NoSplit {
            root: self.root.clone(),
        })?;
        let patients = splits.get(name).ok_or_else(|| DatasetError::UnknownSplit {
            name: name.to_string(),
            known: "train, val and test".to_string(),
        })?;
        for p in patients {
            if !self.trajectories.iter().any(|t| &t.id.patient == p) {
                return Err(DatasetError::MissingPatient {
                    root: self.root.clone(),
                    split: name.to_string(),
                    patient: p.clone(),
                });
            }
        }
        Ok(self
            .trajectories
            .iter()
            .filter(|t| patients.contains(&t.id.patient))
            .collect())
    }

    /// Loads and validates one trajectory. With `frames_needed`, every frame file must
    /// exist and be a PNG of the trajectory's frame size.
    pub fn load(&self, t: &TrajectoryRef, frames_needed: bool) -> Result<Trajectory, DatasetError> {
        let path = &t.labels_path;
        let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
            path: path.clone(),
            source,
        })?;
        let at = |e: LabelsError| labels_error(path, e);
        let doc = Document::parse(&bytes).map_err(at)?;
        let frame = self.frame_size(t, &doc)?;
        let labels = doc.labels(frame).map_err(at)?;
        if frames_needed {
            for (index, l) in labels.iter().enumerate() {
                let frame_path = t.dir.join(&l.frame_file);
                if !frame_path.is_file() {
                    return Err(DatasetError::MissingFrame {
                        path: path.clone(),
                        index,
                        frame: frame_path,
                    });
                }
                let (w, h) = png_size(&frame_path)?;
                if (w, h) != (frame.width(), frame.height()) {
                    return Err(DatasetError::FrameSizeMismatch {
                        path: frame_path,
                        want_w: frame.width(),
                        want_h: frame.height(),
                        found_w: w,
                        found_h: h,
                    });
                }
            }
        }
        Ok(Trajectory {
            id: t.id.clone(),
            dir: t.dir.clone(),
            frame,
            labels,
        })
    }

    /// A trajectory's frame size: its labels' own, else `dataset.json`'s, else the declared
    /// one, else its first PNG's; a declared size must agree with the source it meets.
    fn frame_size(&self, t: &TrajectoryRef, doc: &Document) -> Result<FrameSize, DatasetError> {
        let path = &t.labels_path;
        if let Some(own) = doc.frame_size().map_err(|e| labels_error(path, e))? {
            match self.declared {
                Some(d) if d != own => {
                    return Err(conflict(
                        DECLARED.to_string(),
                        d,
                        path.display().to_string(),
                        own,
                    ));
                }
                _ => return Ok(own),
            }
        }
        if let Some(m) = self.frame {
            // `with_frame_size` checked the declared size against the manifest.
            return Ok(m);
        }
        let first = doc
            .first_frame_file()
            .map(|f| t.dir.join(f))
            .filter(|p| p.is_file());
        let png = match first {
            Some(first) => {
                let (w, h) = png_size(&first)?;
                let f = FrameSize::new(w, h).map_err(|e| DatasetError::Image {
                    path: first.clone(),
                    message: e.to_string(),
                })?;
                Some((first, f))
            }
            None => None,
        };
        match (self.declared, png) {
            (Some(d), Some((first, f))) if d != f => Err(conflict(
                DECLARED.to_string(),
                d,
                first.display().to_string(),
                f,
            )),
            (Some(d), _) => Ok(d),
            (None, Some((_, f))) => Ok(f),
            (None, None) => Err(DatasetError::NoFrameSize {
                root: self.root.clone(),
                path: path.clone(),
            }),
        }
    }
}

/// A labels file's error as a dataset error naming the file.
fn labels_error(path: &Path, e: LabelsError) -> DatasetError {
    let path = path.to_path_buf();
    match e {
        LabelsError::Json(source) => DatasetError::Json { path, source },
        LabelsError::Entry { index, message } => DatasetError::Entry {
            path,
            index,
            message,
        },
        LabelsError::File(message) => DatasetError::Invalid { path, message },
        // `LabelsError` is non-exhaustive for other crates only.
    }
}

/// The size of an image file, reading only its header.
pub fn png_size(path: &Path) -> Result<(u32, u32), DatasetError> {
    let reader = image::ImageReader::open(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    header_size(reader, path)
}

/// The size of an image in memory (`path` names it in errors), reading only its header:
/// what [`png_size`] does on a file's first bytes.
pub fn image_size(bytes: &[u8], path: &Path) -> Result<(u32, u32), DatasetError> {
    header_size(image::ImageReader::new(std::io::Cursor::new(bytes)), path)
}

fn header_size<R: std::io::BufRead + std::io::Seek>(
    reader: image::ImageReader<R>,
    path: &Path,
) -> Result<(u32, u32), DatasetError> {
    let image_error = |message: String| DatasetError::Image {
        path: path.to_path_buf(),
        message,
    };
    let (w, h) = reader
        .with_guessed_format()
        .map_err(|source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .into_dimensions()
        .map_err(|e| image_error(e.to_string()))?;
    // A header may declare an empty image (found by the png_header fuzz target).
    if w == 0 || h == 0 {
        return Err(image_error(format!(
            "the header declares an empty {w}x{h} image"
        )));
    }
    Ok((w, h))
}

/// Writes a labels file (atomically) in the reference format, plus our `width` and
/// `height` so the file carries its own frame size ([`labels::to_bytes`]).
pub fn write_labels(path: &Path, frame: FrameSize, labels: &[Label]) -> Result<(), DatasetError> {
    write_atomic(path, &labels::to_bytes(frame, labels))?;
    Ok(())
}

/// Writes `value` as pretty JSON with a final newline, atomically.
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), DatasetError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A labels file of `n` frames `NNN.png` (keyframes at every third frame), the tip at
    /// `(10 + i, 5)`, with the file's own size when `size` is given.
    fn labels_text(size: Option<(u32, u32)>, n: usize) -> String {
        let entries: Vec<String> = (0..n)
            .map(|i| {
                format!(
                    r#"{{"frame_file": "{i:03}.png", "pos_x": {}, "pos_y": 5, "is_keyframe": {}, "confidence": {}}}"#,
                    10 + i,
                    i % 3 == 0,
                    if i % 3 == 0 { "1.0" } else { "0.5" }
                )
            })
            .collect();
        let size = size.map_or(String::new(), |(w, h)| {
            format!(r#""width": {w}, "height": {h}, "#)
        });
        format!(r#"{{{size}"labels": [{}]}}"#, entries.join(", "))
    }

    /// Writes trajectory `patient/trajectory` under `root` with the given labels text.
    fn put(root: &Path, patient: &str, trajectory: &str, text: &str) -> PathBuf {
        let id = TrajectoryId {
            patient: patient.into(),
            trajectory: trajectory.into(),
        };
        let dir = root.join(patient).join(trajectory);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(labels_file_name(&id));
        std::fs::write(&path, text).unwrap();
        path
    }

    fn manifest_json(root: &Path, w: u32, h: u32, split: &str) {
        std::fs::write(
            root.join(MANIFEST),
            format!(
                r#"{{"format_version": 1, "name": "tiny", "width": {w}, "height": {h}, "split": {split}, "generator": {{"name": "elsewhere"}}}}"#
            ),
        )
        .unwrap();
    }

    fn png(path: &Path, w: u32, h: u32) {
        image::RgbImage::new(w, h).save(path).unwrap();
    }

    fn size(w: u32, h: u32) -> FrameSize {
        FrameSize::new(w, h).unwrap()
    }

    fn only(data: &Dataset) -> &TrajectoryRef {
        assert_eq!(data.trajectories().len(), 1);
        &data.trajectories()[0]
    }

    #[test]
    fn frame_sizes_parse_as_w_x_h() {
        assert_eq!(parse_frame_size("1264x902"), Ok(size(1264, 902)));
        assert_eq!(parse_frame_size("64X48"), Ok(size(64, 48)));
        for bad in [
            "", "64", "64x", "x48", "64x48x2", "-4x4", "4.5x4", "64 x 48",
        ] {
            let e = parse_frame_size(bad).unwrap_err();
            assert!(e.contains("expected a frame size WxH"), "{bad:?}: {e}");
        }
        // Parsed, but not a frame size (W-1 divides).
        assert!(parse_frame_size("1x48").is_err());
    }

    #[test]
    fn names_ids_and_splits() {
        let id = TrajectoryId {
            patient: "007".into(),
            trajectory: "002".into(),
        };
        assert_eq!(id.to_string(), "007/002");
        assert_eq!(labels_file_name(&id), "007_002_labels.json");
        let s = Splits {
            train: vec!["a".into()],
            val: vec!["b".into()],
            test: vec![],
        };
        assert_eq!(s.get("train"), Some(&["a".to_string()][..]));
        assert_eq!(s.get("val"), Some(&["b".to_string()][..]));
        assert_eq!(s.get("test"), Some(&[][..]));
        assert_eq!(s.get("Train"), None);
    }

    #[test]
    fn open_lists_trajectories_sorted_and_skips_hidden_folders_and_files() {
        let d = tempfile::tempdir().unwrap();
        let text = labels_text(Some((100, 80)), 7);
        put(d.path(), "p2", "t1", &text);
        put(d.path(), "p1", "t2", &text);
        put(d.path(), "p1", "t1", &text);
        std::fs::create_dir_all(d.path().join(".cache/x")).unwrap();
        std::fs::write(d.path().join("README.txt"), "not a patient").unwrap();
        let data = Dataset::open(d.path(), None).unwrap();
        let ids: Vec<String> = data
            .trajectories()
            .iter()
            .map(|t| t.id.to_string())
            .collect();
        assert_eq!(ids, ["p1/t1", "p1/t2", "p2/t1"]);
        assert_eq!(data.trajectories()[1].dir, d.path().join("p1/t2"));
        assert!(data.manifest().is_none());
        assert!(!data.has_splits());
        assert_eq!(data.root(), d.path());
        assert_eq!(data.select(None).unwrap().len(), 3);
        // A split without a split definition.
        let e = data.select(Some("train")).unwrap_err();
        assert!(
            matches!(&e, DatasetError::NoSplit { root } if root == d.path()),
            "{e}"
        );
    }

    #[test]
    fn a_trajectory_folder_without_its_labels_file_is_refused_naming_it() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("p/t")).unwrap();
        std::fs::write(d.path().join("p/t/labels.json"), "{}").unwrap();
        let e = Dataset::open(d.path(), None).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Invalid { path, message }
                if path == &d.path().join("p/t") && message.contains("p_t_labels.json")),
            "{e}"
        );
    }

    #[test]
    fn splits_select_patients_and_refuse_unknown_names_and_missing_patients() {
        let d = tempfile::tempdir().unwrap();
        let text = labels_text(Some((100, 80)), 7);
        for (p, t) in [("a", "0"), ("a", "1"), ("b", "0"), ("c", "0")] {
            put(d.path(), p, t, &text);
        }
        manifest_json(
            d.path(),
            100,
            80,
            r#"{"train": ["a", "c"], "val": ["b"], "test": []}"#,
        );
        let data = Dataset::open(d.path(), None).unwrap();
        assert!(data.has_splits());
        assert_eq!(data.manifest().unwrap().name, "tiny");
        // Unknown manifest fields are kept.
        assert!(data.manifest().unwrap().extra.contains_key("generator"));
        let ids = |split| -> Vec<String> {
            data.select(Some(split))
                .unwrap()
                .iter()
                .map(|t| t.id.to_string())
                .collect()
        };
        assert_eq!(ids("train"), ["a/0", "a/1", "c/0"]);
        assert_eq!(ids("val"), ["b/0"]);
        assert!(ids("test").is_empty());
        let e = data.select(Some("holdout")).unwrap_err();
        assert!(
            matches!(&e, DatasetError::UnknownSplit { name, .. } if name == "holdout"),
            "{e}"
        );
        assert!(e.to_string().contains("train, val and test"), "{e}");

        // A split file overrides the manifest's split; a patient without a folder is
        // refused naming the split and the patient.
        let split_file = d.path().join("other-split.json");
        std::fs::write(&split_file, r#"{"train": ["b"], "test": ["a", "zz"]}"#).unwrap();
        let data = Dataset::open(d.path(), Some(&split_file)).unwrap();
        let train: Vec<_> = data.select(Some("train")).unwrap();
        assert_eq!(train.len(), 1);
        assert_eq!(train[0].id.patient, "b");
        assert!(data.select(Some("val")).unwrap().is_empty());
        let e = data.select(Some("test")).unwrap_err();
        assert!(
            matches!(&e, DatasetError::MissingPatient { split, patient, .. }
                if split == "test" && patient == "zz"),
            "{e}"
        );
        // An unreadable split file names itself.
        let e = Dataset::open(d.path(), Some(&d.path().join("nope.json"))).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Io { path, .. } if path.ends_with("nope.json")),
            "{e}"
        );
    }

    #[test]
    fn invalid_manifests_are_refused_naming_the_file() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join(MANIFEST), "{ not json").unwrap();
        let e = Dataset::open(d.path(), None).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Json { path, .. } if path == &d.path().join(MANIFEST)),
            "{e}"
        );
        manifest_json(d.path(), 1, 80, "{}");
        let e = Dataset::open(d.path(), None).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Invalid { path, .. } if path == &d.path().join(MANIFEST)),
            "{e}"
        );
    }

    #[test]
    fn the_labels_own_size_comes_first() {
        let d = tempfile::tempdir().unwrap();
        let path = put(d.path(), "p", "t", &labels_text(Some((100, 80)), 7));
        png(&d.path().join("p/t/000.png"), 60, 40);
        manifest_json(d.path(), 200, 150, "{}");
        let data = Dataset::open(d.path(), None).unwrap();
        let t = data.load(only(&data), false).unwrap();
        assert_eq!(t.frame, size(100, 80));
        // A declared size that agrees with dataset.json but not with the labels.
        let data = data.with_frame_size(size(200, 150)).unwrap();
        assert_eq!(data.declared_frame_size(), Some(size(200, 150)));
        let e = data.load(only(&data), false).unwrap_err();
        match &e {
            DatasetError::FrameSizeConflict {
                first,
                first_size,
                second,
                second_size,
            } => {
                assert_eq!(first, DECLARED);
                assert_eq!(*first_size, (200, 150));
                assert_eq!(second, &path.display().to_string());
                assert_eq!(*second_size, (100, 80));
            }
            other => panic!("{other}"),
        }
    }

    #[test]
    fn dataset_json_comes_before_a_declared_size_and_the_png() {
        let d = tempfile::tempdir().unwrap();
        put(d.path(), "p", "t", &labels_text(None, 7));
        png(&d.path().join("p/t/000.png"), 60, 40);
        manifest_json(d.path(), 200, 150, "{}");
        let data = Dataset::open(d.path(), None).unwrap();
        assert_eq!(data.load(only(&data), false).unwrap().frame, size(200, 150));
        let same = data.clone().with_frame_size(size(200, 150)).unwrap();
        assert_eq!(same.load(only(&same), false).unwrap().frame, size(200, 150));
        let e = data.with_frame_size(size(64, 48)).unwrap_err();
        assert!(
            matches!(&e, DatasetError::FrameSizeConflict { first, second, first_size: (64, 48), second_size: (200, 150) }
                if first == DECLARED && second.ends_with(MANIFEST)),
            "{e}"
        );
    }

    #[test]
    fn a_declared_size_comes_before_the_first_png_and_must_agree_with_it() {
        let d = tempfile::tempdir().unwrap();
        put(d.path(), "p", "t", &labels_text(None, 7));
        let first = d.path().join("p/t/000.png");
        png(&first, 60, 40);
        let data = Dataset::open(d.path(), None).unwrap();
        // Nothing else: the first PNG's size.
        assert_eq!(data.load(only(&data), false).unwrap().frame, size(60, 40));
        let agree = data.clone().with_frame_size(size(60, 40)).unwrap();
        assert_eq!(agree.load(only(&agree), false).unwrap().frame, size(60, 40));
        let disagree = data.with_frame_size(size(50, 40)).unwrap();
        let e = disagree.load(only(&disagree), false).unwrap_err();
        assert!(
            matches!(&e, DatasetError::FrameSizeConflict { first: a, second, first_size: (50, 40), second_size: (60, 40) }
                if a == DECLARED && second == &first.display().to_string()),
            "{e}"
        );
        // No PNG: only the declared size, or nothing.
        std::fs::remove_file(&first).unwrap();
        let data = Dataset::open(d.path(), None).unwrap();
        let e = data.load(only(&data), false).unwrap_err();
        assert!(
            matches!(&e, DatasetError::NoFrameSize { root, path }
                if root == d.path() && path == &only(&data).labels_path),
            "{e}"
        );
        assert!(e.to_string().contains("--frame-size"), "{e}");
        let data = data.with_frame_size(size(50, 40)).unwrap();
        assert_eq!(data.load(only(&data), false).unwrap().frame, size(50, 40));
        // ... but frames are needed: the first frame file is missing.
        let e = data.load(only(&data), true).unwrap_err();
        assert!(
            matches!(&e, DatasetError::MissingFrame { index: 0, frame, .. }
                if frame == &first),
            "{e}"
        );
    }

    #[test]
    fn frames_needed_checks_every_file_and_its_size() {
        let d = tempfile::tempdir().unwrap();
        let path = put(d.path(), "p", "t", &labels_text(Some((60, 40)), 7));
        let dir = d.path().join("p/t");
        for i in 0..7 {
            if i != 4 {
                png(&dir.join(format!("{i:03}.png")), 60, 40);
            }
        }
        let data = Dataset::open(d.path(), None).unwrap();
        // Labels only: the missing frame does not matter.
        let t = data.load(only(&data), false).unwrap();
        assert_eq!(t.labels.len(), 7);
        let e = data.load(only(&data), true).unwrap_err();
        assert!(
            matches!(&e, DatasetError::MissingFrame { path: p, index: 4, frame }
                if p == &path && frame == &dir.join("004.png")),
            "{e}"
        );
        png(&dir.join("004.png"), 61, 40);
        let e = data.load(only(&data), true).unwrap_err();
        assert!(
            matches!(&e, DatasetError::FrameSizeMismatch { path: p, want_w: 60, want_h: 40, found_w: 61, found_h: 40 }
                if p == &dir.join("004.png")),
            "{e}"
        );
        png(&dir.join("004.png"), 60, 40);
        assert_eq!(data.load(only(&data), true).unwrap(), t);
        // A frame file that is no image.
        std::fs::write(dir.join("002.png"), b"not a png").unwrap();
        let e = data.load(only(&data), true).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Image { path: p, .. } if p == &dir.join("002.png")),
            "{e}"
        );
    }

    #[test]
    fn labels_errors_name_the_file_and_the_entry() {
        let d = tempfile::tempdir().unwrap();
        // Entry 2's tip (12, 5) lies one past the last column of a 12x80 frame.
        let path = put(d.path(), "p", "t", &labels_text(Some((12, 80)), 7));
        let data = Dataset::open(d.path(), None).unwrap();
        let e = data.load(only(&data), false).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Entry { path: p, index: 2, message }
                if p == &path && message.contains("outside the 12x80 frame")),
            "{e}"
        );
        std::fs::write(&path, "[1, 2").unwrap();
        let e = data.load(only(&data), false).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Json { path: p, .. } if p == &path),
            "{e}"
        );
        std::fs::write(&path, r#"{"width": 10, "labels": []}"#).unwrap();
        let e = data.load(only(&data), false).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Invalid { path: p, message }
                if p == &path && message == "width without height"),
            "{e}"
        );
    }

    #[test]
    fn written_labels_load_back_and_split() {
        let d = tempfile::tempdir().unwrap();
        let id = TrajectoryId {
            patient: "000".into(),
            trajectory: "001".into(),
        };
        let frame = size(64, 48);
        // 10 frames, keyframes 0, 3, 6, 9: kf3 observes frames 0..=6.
        let labels: Vec<Label> = (0..10)
            .map(|i| Label {
                frame_file: format!("{i:06}.png"),
                x: 2 * i,
                y: 47 - i,
                is_keyframe: i % 3 == 0,
                confidence: if i % 3 == 0 { 1.0 } else { 0.75 },
                frame_index: Some(10 + i as u32),
                truth: Some([2.0 * i as f64 + 0.25, 47.5 - i as f64]),
                tip_visible: Some(i != 5),
            })
            .collect();
        let path = d
            .path()
            .join(&id.patient)
            .join(&id.trajectory)
            .join(labels_file_name(&id));
        write_labels(&path, frame, &labels).unwrap();
        let data = Dataset::open(d.path(), None).unwrap();
        let t = data.load(only(&data), false).unwrap();
        assert_eq!(t.id, id);
        assert_eq!(t.frame, frame);
        assert_eq!(t.labels, labels);
        let s = t.split(Setting::Kf3).unwrap();
        assert_eq!((s.n_obs, s.n_pred), (7, 3));
        assert_eq!(
            t.split(Setting::Kf6),
            Err(Skip::TooFewKeyframes {
                found: 4,
                needed: 7
            })
        );
        assert_eq!(
            t.pixels(7..10),
            [
                PixelPoint::new(14.0, 40.0),
                PixelPoint::new(16.0, 39.0),
                PixelPoint::new(18.0, 38.0)
            ]
        );
        // A loose labels file next to its frames.
        let loose = Dataset::loose(path.parent().unwrap());
        assert!(loose.trajectories().is_empty() && loose.manifest().is_none());
        assert_eq!(loose.load(only(&data), false).unwrap(), t);
    }

    #[test]
    fn write_json_is_pretty_with_a_final_newline() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("sub/split.json");
        let s = Splits {
            train: vec!["a".into()],
            val: vec![],
            test: vec!["b".into()],
        };
        write_json(&path, &s).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.ends_with("}\n") && text.contains("\n  \"train\": ["),
            "{text}"
        );
        assert_eq!(Splits::read(&path).unwrap(), s);
        // Missing keys of a split file are empty.
        std::fs::write(&path, r#"{"test": ["x"]}"#).unwrap();
        assert_eq!(
            Splits::read(&path).unwrap(),
            Splits {
                test: vec!["x".into()],
                ..Splits::default()
            }
        );
    }

    #[test]
    fn png_size_reads_the_header_and_names_bad_files() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.png");
        png(&p, 7, 3);
        assert_eq!(png_size(&p).unwrap(), (7, 3));
        let e = png_size(&d.path().join("none.png")).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Io { path, .. } if path.ends_with("none.png")),
            "{e}"
        );
        std::fs::write(&p, b"garbage").unwrap();
        let e = png_size(&p).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Image { path, .. } if path == &p),
            "{e}"
        );
        // In memory: the same answers from the same bytes.
        png(&p, 7, 3);
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(image_size(&bytes, &p).unwrap(), (7, 3));
        // An empty image (the png_header fuzz target's finding: a GIF header of height 0).
        let gif = b"GIF87a\xb0\xf0\x00\x00\x08\x00\x00\x00\x00\x00\x00;";
        let e = image_size(gif, &p).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
        let e = image_size(&bytes[..20], &p).unwrap_err();
        assert!(
            matches!(&e, DatasetError::Image { path, .. } if path == &p),
            "{e}"
        );
    }
}
