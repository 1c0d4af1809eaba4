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

#[cfg(test)]
mod tests {
    use sutureformer_synth::{CountInterval, Generator, SceneConfig};

    use super::*;
    use crate::frames::{FrameSource, PngFrames, SynthFrames};
    use crate::synthetic::{Frames as Written, Options, generate};

    fn tiny() -> SceneConfig {
        SceneConfig {
            width: 160,
            height: 120,
            frames: CountInterval::new(20, 24),
            ..SceneConfig::default()
        }
    }

    /// A synthetic dataset of 1 patient × 2 trajectories (seed 4) under `out`.
    fn synth_dataset(out: &Path, frames: Written) -> Dataset {
        let options = Options {
            out: out.to_path_buf(),
            patients: 1,
            trajectories_per_patient: 2,
            seed: 4,
            config: tiny(),
            frames,
        };
        generate(&options, &|| {}).unwrap();
        Dataset::open(out, None).unwrap()
    }

    fn crop_of(s: &Source, index: usize, at: (i64, i64), crop: usize) -> Vec<u8> {
        let mut out = vec![0u8; 3 * crop * crop];
        s.crop(index, at, crop, &mut Vec::new(), &mut out).unwrap();
        out
    }

    #[test]
    fn a_dataset_crop_equals_the_synth_frames_and_png_frames_crops() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let labels_only = synth_dataset(a.path(), Written::None);
        let with_png = synth_dataset(b.path(), Written::Png);
        let rendered = Source::from_dataset(&labels_only, "000/001").unwrap();
        assert_eq!(
            rendered.origin,
            Origin::Dataset {
                root: a.path().to_path_buf()
            }
        );
        assert_eq!(rendered.frame_size(), FrameSize::new(160, 120).unwrap());
        assert_eq!(rendered.trajectory.id.to_string(), "000/001");
        // The same trajectory's PNG files as a loose clip.
        let r = &with_png.trajectories()[1];
        let loose = Source::loose(&r.dir, &r.labels_path).unwrap();
        assert_eq!(loose.trajectory.labels, rendered.trajectory.labels);
        assert_eq!(loose.trajectory.id.to_string(), "clip/000_001");
        assert_eq!(loose.len(), rendered.len());
        assert!(!loose.is_empty());
        // The frame sources of the shards and the evaluation.
        let generator = Generator::new(tiny(), 4).unwrap();
        let synth_frames = SynthFrames::new(generator);
        let t_png = with_png.load(r, true).unwrap();
        let mut by_synth = synth_frames.open(&rendered.trajectory).unwrap();
        let mut by_png = PngFrames.open(&t_png).unwrap();
        let crop = 48;
        let mut x = vec![0u8; 3 * crop * crop];
        let n = rendered.len();
        for (i, at) in [
            (
                0,
                (
                    rendered.trajectory.labels[0].x,
                    rendered.trajectory.labels[0].y,
                ),
            ),
            (n - 1, (80, 60)),
            (2, (0, 119)),
            (n / 2, (170, -5)),
        ] {
            let want = crop_of(&rendered, i, at, crop);
            assert!(crop_of(&loose, i, at, crop) == want, "loose, frame {i}");
            by_synth.rgb_crop(i, at.0, at.1, crop, &mut x).unwrap();
            assert!(x == want, "SynthFrames, frame {i}");
            by_png.rgb_crop(i, at.0, at.1, crop, &mut x).unwrap();
            assert!(x == want, "PngFrames, frame {i}");
        }
        // Whole frames too.
        assert_eq!(rendered.frame(n - 1).unwrap(), loose.frame(n - 1).unwrap());
        // A synthetic dataset's PNG frames are re-rendered, not read.
        let from_png_dataset = Source::from_dataset(&with_png, "000/001").unwrap();
        std::fs::remove_file(r.dir.join(&t_png.labels[2].frame_file)).unwrap();
        assert_eq!(
            crop_of(&from_png_dataset, 2, (0, 119), crop),
            crop_of(&rendered, 2, (0, 119), crop)
        );
        let e = loose.frame(2).unwrap_err();
        assert!(
            matches!(&e, SourceError::Frame { index: 2, message, .. } if message.contains(&t_png.labels[2].frame_file)),
            "{e}"
        );
    }

    #[test]
    fn unknown_trajectories_and_indices_are_refused() {
        let a = tempfile::tempdir().unwrap();
        let data = synth_dataset(a.path(), Written::None);
        let e = Source::from_dataset(&data, "000/002").unwrap_err();
        assert!(
            matches!(&e, SourceError::NoTrajectory { id, count: 2, root } if id == "000/002" && root == a.path()),
            "{e}"
        );
        let s = Source::from_dataset(&data, "000/000").unwrap();
        let n = s.len();
        let e = s.frame(n).unwrap_err();
        assert!(
            matches!(&e, SourceError::Frame { trajectory, index, message }
                if trajectory == "000/000" && *index == n && message == &format!("the clip has {n} frames")),
            "{e}"
        );
        let e = s
            .crop(n, (0, 0), 8, &mut Vec::new(), &mut [0; 192])
            .unwrap_err();
        assert!(matches!(e, SourceError::Frame { .. }), "{e}");
        // A crop buffer too small is the core's refusal, as a frame error.
        let e = s
            .crop(0, (0, 0), 8, &mut Vec::new(), &mut [0; 10])
            .unwrap_err();
        assert!(matches!(e, SourceError::Frame { index: 0, .. }), "{e}");
        // A generator that renders another size than the labels say.
        let mut m = data.manifest().unwrap().clone();
        m.extra.get_mut("generator").unwrap()["config"]["width"] = 200.into();
        crate::dataset::write_json(&a.path().join(crate::dataset::MANIFEST), &m).unwrap();
        let data = Dataset::open(a.path(), None).unwrap();
        let e = Source::from_dataset(&data, "000/000").unwrap_err();
        assert!(
            matches!(&e, SourceError::Synth { message, .. } if message.contains("renders 200x120")),
            "{e}"
        );
    }

    #[test]
    fn a_generated_clip_is_labelled_as_synth_labels_it() {
        let generator = Generator::new(tiny(), 4).unwrap();
        let s = Source::generated(generator.clip(0, 1), 4, 0, 1).unwrap();
        assert_eq!(
            s.origin.to_string(),
            "the embedded default clip (synthetic, seed 4, patient 0, trajectory 1)"
        );
        assert_eq!(s.trajectory.id.to_string(), "000/001");
        let d = tempfile::tempdir().unwrap();
        let data = synth_dataset(d.path(), Written::None);
        let from_data = Source::from_dataset(&data, "000/001").unwrap();
        assert_eq!(s.trajectory.labels, from_data.trajectory.labels);
        assert_eq!(s.trajectory.frame, from_data.trajectory.frame);
        let last = s.len() - 1;
        assert_eq!(s.frame(last).unwrap(), from_data.frame(last).unwrap());
        assert_eq!(
            crop_of(&s, 1, (50, 50), 16),
            crop_of(&from_data, 1, (50, 50), 16)
        );
        assert!(format!("{s:?}").contains(r#"trajectory: "001""#), "{s:?}");
    }

    #[test]
    fn loose_clips_need_every_frame() {
        let d = tempfile::tempdir().unwrap();
        let frame = FrameSize::new(8, 6).unwrap();
        let labels: Vec<crate::dataset::Label> = (0..3)
            .map(|i| crate::dataset::Label {
                frame_file: format!("{i}.png"),
                x: i,
                y: 1,
                is_keyframe: true,
                confidence: 1.0,
                frame_index: None,
                truth: None,
                tip_visible: None,
            })
            .collect();
        let path = d.path().join("run_labels.json");
        crate::dataset::write_labels(&path, frame, &labels).unwrap();
        for i in 0..2 {
            image::RgbImage::new(8, 6)
                .save(d.path().join(format!("{i}.png")))
                .unwrap();
        }
        let e = Source::loose(d.path(), &path).unwrap_err();
        assert!(
            matches!(
                &e,
                SourceError::Dataset(DatasetError::MissingFrame { index: 2, .. })
            ),
            "{e}"
        );
        image::RgbImage::new(8, 6)
            .save(d.path().join("2.png"))
            .unwrap();
        let s = Source::loose(d.path(), &path).unwrap();
        assert_eq!(s.trajectory.id.to_string(), "clip/run");
        assert_eq!(
            s.origin,
            Origin::Loose {
                frames: d.path().to_path_buf(),
                labels: path.clone()
            }
        );
        assert!(s.origin.to_string().starts_with("frames "));
        assert_eq!(s.frame(2).unwrap().dimensions(), (8, 6));
    }
}
