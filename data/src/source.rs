//! The clip a prediction or a rendering runs on: a labelled trajectory and a way to get
//! any of its frames, whole or as a crop around the tip.
//!
//! Three kinds: the embedded default clip (rendered by `sutureformer-synth`, nothing read
//! from disk), a trajectory of a dataset in the reference layout (frames re-rendered from
//! `dataset.json` for synthetic datasets, else read from its PNG files), and a loose clip
//! (a folder of PNG or JPEG frames and one labels file naming them).

use std::path::{Path, PathBuf};

use image::RgbImage;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::observe::{crop_rgb, window_to_chw};
use sutureformer_synth::Clip;

use crate::dataset::{Dataset, DatasetError, Trajectory, TrajectoryId, TrajectoryRef};
use crate::synthetic as synth;

/// A clip that cannot be used, naming the file, trajectory or frame concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    /// The dataset or labels file is invalid.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The named trajectory is not in the dataset.
    #[error("{}: no trajectory {id} (it has {count}; ids are <patient>/<trajectory>)", root.display())]
    NoTrajectory {
        /// The dataset root.
        root: PathBuf,
        /// The requested id.
        id: String,
        /// How many trajectories the dataset has.
        count: usize,
    },
    /// The synthetic generator cannot make the clip.
    #[error("{what}: {message}")]
    Synth {
        /// The clip.
        what: String,
        /// What went wrong.
        message: String,
    },
    /// A frame could not be produced.
    #[error("{trajectory}, frame {index}: {message}")]
    Frame {
        /// The trajectory id.
        trajectory: String,
        /// The frame's index within the trajectory.
        index: usize,
        /// What went wrong (naming the file, if any).
        message: String,
    },
}

/// Where a clip came from.
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    /// The embedded default clip.
    Embedded {
        /// Generator seed.
        seed: u64,
        /// Patient index.
        patient: u32,
        /// Trajectory index.
        trajectory: u32,
    },
    /// A dataset's trajectory.
    Dataset {
        /// The dataset root.
        root: PathBuf,
    },
    /// A loose clip.
    Loose {
        /// The frames folder.
        frames: PathBuf,
        /// The labels file.
        labels: PathBuf,
    },
}

impl std::fmt::Display for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Origin::Embedded {
                seed,
                patient,
                trajectory,
            } => write!(
                f,
                "the embedded default clip (synthetic, seed {seed}, patient {patient}, trajectory {trajectory})"
            ),
            Origin::Dataset { root } => write!(f, "dataset {}", root.display()),
            Origin::Loose { frames, labels } => {
                write!(
                    f,
                    "frames {} with labels {}",
                    frames.display(),
                    labels.display()
                )
            }
        }
    }
}

enum Frames {
    /// Rendered by the generator.
    Synth(Box<Clip>),
    /// Image files named in the labels.
    Files,
}

/// A labelled clip with access to its frames.
pub struct Source {
    /// The labelled trajectory (labels in pixels of [`Trajectory::frame`]).
    pub trajectory: Trajectory,
    /// Where it came from.
    pub origin: Origin,
    frames: Frames,
}

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Source")
            .field("trajectory", &self.trajectory.id)
            .field("origin", &self.origin)
            .finish_non_exhaustive()
    }
}

fn synth_error(what: &str, e: impl std::fmt::Display) -> SourceError {
    SourceError::Synth {
        what: what.to_string(),
        message: e.to_string(),
    }
}

impl Source {
    /// A generated clip: trajectory `trajectory` of patient `patient` of the generator
    /// seeded `seed` (the front ends' embedded default clip, `sutureformer-assets`),
    /// labelled as `synth` labels its trajectories (densified keyframes plus the rendered
    /// truth); its origin is [`Origin::Embedded`].
    pub fn generated(
        clip: Clip,
        seed: u64,
        patient: u32,
        trajectory: u32,
    ) -> Result<Self, SourceError> {
        let what = "the embedded default clip";
        let [w, h] = clip.frame_size();
        let frame = FrameSize::new(w, h).map_err(|e| synth_error(what, e))?;
        let labels = synth::clip_labels(&clip, frame).map_err(|e| synth_error(what, e))?;
        let id = TrajectoryId {
            patient: synth::patient_id(patient),
            trajectory: synth::trajectory_id(trajectory),
        };
        Ok(Self {
            trajectory: Trajectory {
                id,
                dir: PathBuf::new(),
                frame,
                labels,
            },
            origin: Origin::Embedded {
                seed,
                patient,
                trajectory,
            },
            frames: Frames::Synth(Box::new(clip)),
        })
    }

    /// Trajectory `id` (`<patient>/<trajectory>`) of an opened dataset. A synthetic
    /// dataset's frames are re-rendered by its generator; any other dataset's PNG frames
    /// must all exist and have the trajectory's frame size.
    pub fn from_dataset(dataset: &Dataset, id: &str) -> Result<Self, SourceError> {
        let r = dataset
            .trajectories()
            .iter()
            .find(|t| t.id.to_string() == id)
            .ok_or_else(|| SourceError::NoTrajectory {
                root: dataset.root().to_path_buf(),
                id: id.to_string(),
                count: dataset.trajectories().len(),
            })?;
        Self::from_ref(dataset, r)
    }

    /// A trajectory of an opened dataset, as for [`from_dataset`](Self::from_dataset).
    pub fn from_ref(dataset: &Dataset, r: &TrajectoryRef) -> Result<Self, SourceError> {
        let what = format!("{}: trajectory {}", dataset.root().display(), r.id);
        let generator = match dataset.manifest().and_then(synth::generator_of) {
            Some(g) => Some(g.map_err(|e| synth_error(&what, e))?),
            None => None,
        };
        let trajectory = dataset.load(r, generator.is_none())?;
        let frames = match generator {
            Some(g) => {
                let (p, k) = synth::parse_id(&r.id)
                    .ok_or_else(|| synth_error(&what, "not a generator id (numbers)"))?;
                let clip = g.clip(p, k);
                let [w, h] = clip.frame_size();
                let f = trajectory.frame;
                if (w, h) != (f.width(), f.height()) {
                    return Err(synth_error(
                        &what,
                        format!(
                            "the generator renders {w}x{h}, the labels declare {}x{}",
                            f.width(),
                            f.height()
                        ),
                    ));
                }
                Frames::Synth(Box::new(clip))
            }
            None => Frames::Files,
        };
        Ok(Self {
            trajectory,
            origin: Origin::Dataset {
                root: dataset.root().to_path_buf(),
            },
            frames,
        })
    }

    /// A loose clip: `labels` in the reference format (optionally with `width`/`height`),
    /// its `frame_file`s relative to `frames` (PNG or JPEG). Every named frame must exist
    /// and have the clip's frame size.
    pub fn loose(frames: &Path, labels: &Path) -> Result<Self, SourceError> {
        let stem = labels
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("clip")
            .trim_end_matches("_labels")
            .to_string();
        let r = TrajectoryRef {
            id: TrajectoryId {
                patient: "clip".to_string(),
                trajectory: stem,
            },
            dir: frames.to_path_buf(),
            labels_path: labels.to_path_buf(),
        };
        let trajectory = Dataset::loose(frames).load(&r, true)?;
        Ok(Self {
            trajectory,
            origin: Origin::Loose {
                frames: frames.to_path_buf(),
                labels: labels.to_path_buf(),
            },
            frames: Frames::Files,
        })
    }

    /// The number of frames (labels).
    pub fn len(&self) -> usize {
        self.trajectory.labels.len()
    }

    /// Whether the clip has no frames.
    pub fn is_empty(&self) -> bool {
        self.trajectory.labels.is_empty()
    }

    /// The frame size.
    pub fn frame_size(&self) -> FrameSize {
        self.trajectory.frame
    }

    fn frame_error(&self, index: usize, message: String) -> SourceError {
        SourceError::Frame {
            trajectory: self.trajectory.id.to_string(),
            index,
            message,
        }
    }

    /// The video frame the generator renders for label `index`.
    fn video_frame(&self, index: usize) -> u32 {
        self.trajectory.labels[index]
            .frame_index
            .unwrap_or(index as u32)
    }

    fn check_index(&self, index: usize) -> Result<(), SourceError> {
        if index >= self.len() {
            return Err(self.frame_error(index, format!("the clip has {} frames", self.len())));
        }
        Ok(())
    }

    fn read_file(&self, index: usize) -> Result<RgbImage, SourceError> {
        let path = self
            .trajectory
            .dir
            .join(&self.trajectory.labels[index].frame_file);
        let img = image::ImageReader::open(&path)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| self.frame_error(index, format!("{}: {e}", path.display())))?
            .decode()
            .map_err(|e| self.frame_error(index, format!("{}: {e}", path.display())))?
            .into_rgb8();
        let f = self.trajectory.frame;
        if img.dimensions() != (f.width(), f.height()) {
            return Err(self.frame_error(
                index,
                format!(
                    "{} is {}x{}, the clip declares {}x{}",
                    path.display(),
                    img.width(),
                    img.height(),
                    f.width(),
                    f.height()
                ),
            ));
        }
        Ok(img)
    }

    /// The whole frame of label `index`.
    pub fn frame(&self, index: usize) -> Result<RgbImage, SourceError> {
        self.check_index(index)?;
        match &self.frames {
            Frames::Synth(clip) => synth::render_image(clip, self.video_frame(index))
                .map_err(|e| self.frame_error(index, e.to_string())),
            Frames::Files => self.read_file(index),
        }
    }

    /// The `3×S×S` CHW RGB crop of frame `index` centred on pixel `(cx, cy)` (method.md
    /// §4: no resampling, zeros outside the frame). `window` is reusable space.
    pub fn crop(
        &self,
        index: usize,
        (cx, cy): (i64, i64),
        crop: usize,
        window: &mut Vec<u8>,
        out: &mut [u8],
    ) -> Result<(), SourceError> {
        self.check_index(index)?;
        let err = |e: &dyn std::fmt::Display| self.frame_error(index, e.to_string());
        match &self.frames {
            Frames::Synth(clip) => {
                let half = (crop / 2) as i64;
                let side = u32::try_from(crop).map_err(|e| err(&e))?;
                window.resize(crop * crop * 3, 0);
                clip.render_window(
                    self.video_frame(index),
                    cx - half,
                    cy - half,
                    side,
                    side,
                    window,
                )
                .map_err(|e| err(&e))?;
                window_to_chw(window, crop, out).map_err(|e| err(&e))
            }
            Frames::Files => {
                let img = self.read_file(index)?;
                crop_rgb(img.as_raw(), self.trajectory.frame, cx, cy, crop, out)
                    .map_err(|e| err(&e))
            }
        }
    }
}
