//! Where a trajectory's RGB crops come from: the frame files its labels name (PNG or
//! JPEG), or the generator of a synthetic dataset, which renders only the crop's window
//! (the same bytes as the PNG frames `synth --frames png` writes). Used by the shard
//! writer and the evaluation.

use sutureformer_core::observe::{crop_rgb, window_to_chw};
use sutureformer_synth::{Clip, Generator};

use crate::dataset::{Dataset, Trajectory};
use crate::synthetic as synth;

/// A frame that could not be produced.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("trajectory {trajectory}, frame {index}: {message}")]
pub struct FrameError {
    /// The trajectory id.
    pub trajectory: String,
    /// Index of the frame within the trajectory.
    pub index: usize,
    /// What went wrong (naming the file, if any).
    pub message: String,
}

/// Label `index` of `t`, or the error naming the frame past the end.
fn label(t: &Trajectory, index: usize) -> Result<&crate::labels::Label, FrameError> {
    t.labels.get(index).ok_or_else(|| FrameError {
        trajectory: t.id.to_string(),
        index,
        message: format!("the trajectory has {} frames", t.labels.len()),
    })
}

/// Where the RGB crops come from.
pub trait FrameSource: Sync {
    /// Opens the frames of one trajectory.
    fn open<'a>(&'a self, t: &'a Trajectory) -> Result<Box<dyn TrajectoryFrames + 'a>, FrameError>;
}

/// The frames of one trajectory.
pub trait TrajectoryFrames {
    /// Writes the `3×S×S` CHW RGB crop of frame `index`, centred on `(cx, cy)`.
    fn rgb_crop(
        &mut self,
        index: usize,
        cx: i64,
        cy: i64,
        crop: usize,
        out: &mut [u8],
    ) -> Result<(), FrameError>;
}

/// Reads frames from the PNG files the labels name.
#[derive(Debug, Clone, Copy, Default)]
pub struct PngFrames;

struct PngTrajectory<'a>(&'a Trajectory);

impl FrameSource for PngFrames {
    fn open<'a>(&'a self, t: &'a Trajectory) -> Result<Box<dyn TrajectoryFrames + 'a>, FrameError> {
        Ok(Box::new(PngTrajectory(t)))
    }
}

impl TrajectoryFrames for PngTrajectory<'_> {
    fn rgb_crop(
        &mut self,
        index: usize,
        cx: i64,
        cy: i64,
        crop: usize,
        out: &mut [u8],
    ) -> Result<(), FrameError> {
        let t = self.0;
        let err = |message: String| FrameError {
            trajectory: t.id.to_string(),
            index,
            message,
        };
        let path = t.dir.join(&label(t, index)?.frame_file);
        let img = image::open(&path)
            .map_err(|e| err(format!("{}: {e}", path.display())))?
            .into_rgb8();
        if img.dimensions() != (t.frame.width(), t.frame.height()) {
            return Err(err(format!(
                "{} is {}x{}, the trajectory declares {}x{}",
                path.display(),
                img.width(),
                img.height(),
                t.frame.width(),
                t.frame.height()
            )));
        }
        crop_rgb(img.as_raw(), t.frame, cx, cy, crop, out).map_err(|e| err(e.to_string()))
    }
}

/// Renders crops of a synthetic dataset on demand with its generator, without rendering
/// whole frames; the bytes equal those of the PNG frames `synth --frames png` writes.
pub struct SynthFrames {
    generator: Generator,
}

impl SynthFrames {
    /// A source for the dataset the generator made.
    pub fn new(generator: Generator) -> Self {
        Self { generator }
    }
}

struct SynthTrajectory<'a> {
    t: &'a Trajectory,
    clip: Clip,
    window: Vec<u8>,
}

impl FrameSource for SynthFrames {
    fn open<'a>(&'a self, t: &'a Trajectory) -> Result<Box<dyn TrajectoryFrames + 'a>, FrameError> {
        let (p, k) = synth::parse_id(&t.id).ok_or_else(|| FrameError {
            trajectory: t.id.to_string(),
            index: 0,
            message: "not a generator id (<patient>/<trajectory> numbers)".to_string(),
        })?;
        let clip = self.generator.clip(p, k);
        let [w, h] = clip.frame_size();
        if (w, h) != (t.frame.width(), t.frame.height()) {
            return Err(FrameError {
                trajectory: t.id.to_string(),
                index: 0,
                message: format!(
                    "the generator renders {w}x{h}, the labels declare {}x{}",
                    t.frame.width(),
                    t.frame.height()
                ),
            });
        }
        Ok(Box::new(SynthTrajectory {
            t,
            clip,
            window: Vec::new(),
        }))
    }
}

impl TrajectoryFrames for SynthTrajectory<'_> {
    fn rgb_crop(
        &mut self,
        index: usize,
        cx: i64,
        cy: i64,
        crop: usize,
        out: &mut [u8],
    ) -> Result<(), FrameError> {
        let err = |message: String| FrameError {
            trajectory: self.t.id.to_string(),
            index,
            message,
        };
        let frame = label(self.t, index)?.frame_index.unwrap_or(index as u32);
        let half = (crop / 2) as i64;
        self.window.resize(crop * crop * 3, 0);
        let side = u32::try_from(crop).map_err(|e| err(e.to_string()))?;
        self.clip
            .render_window(frame, cx - half, cy - half, side, side, &mut self.window)
            .map_err(|e| err(e.to_string()))?;
        window_to_chw(&self.window, crop, out).map_err(|e| err(e.to_string()))
    }
}

/// Which frames a dataset's crops come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FrameInput {
    /// Rendered for synthetic datasets, read from the PNG files otherwise.
    #[default]
    Auto,
    /// The PNG files named in the labels.
    Png,
    /// Rendered with the generator recorded in `dataset.json`.
    Render,
}

crate::choices!(FrameInput { Auto => "auto", Png => "png", Render => "render" });

/// The crop source `input` asks for on `dataset`, and whether it reads frame files (so
/// trajectories must be loaded with their frames checked).
pub fn frame_source(
    dataset: &Dataset,
    input: FrameInput,
) -> Result<(Box<dyn FrameSource>, bool), String> {
    let generator = dataset.manifest().and_then(synth::generator_of);
    Ok(match (input, generator) {
        (FrameInput::Png, _) | (FrameInput::Auto, None) => (Box::new(PngFrames), true),
        (_, Some(g)) => (
            Box::new(SynthFrames::new(g.map_err(|e| e.to_string())?)),
            false,
        ),
        (FrameInput::Render, None) => {
            return Err(format!(
                "{}: not a synthetic dataset (no generator in dataset.json); use --frames png",
                dataset.root().display()
            ));
        }
    })
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use sutureformer_core::geometry::FrameSize;
    use sutureformer_synth::{CountInterval, SceneConfig};

    use super::*;
    use crate::dataset::{Label, TrajectoryId};
    use crate::synthetic::{Frames, Options, generate};

    fn tiny() -> SceneConfig {
        SceneConfig {
            width: 160,
            height: 120,
            frames: CountInterval::new(20, 24),
            ..SceneConfig::default()
        }
    }

    /// A one-trajectory synthetic dataset (seed 8) under `out`.
    fn synth_dataset(out: &Path, frames: Frames) -> Dataset {
        let options = Options {
            out: out.to_path_buf(),
            patients: 1,
            trajectories_per_patient: 1,
            seed: 8,
            config: tiny(),
            frames,
        };
        generate(&options, &|| {}).unwrap();
        Dataset::open(out, None).unwrap()
    }

    /// A 4x3 trajectory whose one frame file holds pixel (x, y) = (10x, 20y + 1, 7).
    fn hand_made(dir: &Path) -> Trajectory {
        let img =
            image::RgbImage::from_fn(4, 3, |x, y| image::Rgb([10 * x as u8, 20 * y as u8 + 1, 7]));
        img.save(dir.join("f.png")).unwrap();
        let label = |x| Label {
            frame_file: "f.png".into(),
            x,
            y: 1,
            is_keyframe: true,
            confidence: 1.0,
            frame_index: None,
            truth: None,
            tip_visible: None,
        };
        Trajectory {
            id: TrajectoryId {
                patient: "p".into(),
                trajectory: "t".into(),
            },
            dir: dir.to_path_buf(),
            frame: FrameSize::new(4, 3).unwrap(),
            labels: vec![label(0), label(3)],
        }
    }

    #[test]
    fn frame_input_names() {
        for v in [FrameInput::Auto, FrameInput::Png, FrameInput::Render] {
            assert_eq!(v.name().parse::<FrameInput>(), Ok(v));
        }
        assert_eq!(FrameInput::default(), FrameInput::Auto);
        assert_eq!(
            "jpeg".parse::<FrameInput>().unwrap_err(),
            "\"jpeg\": expected one of auto, png, render"
        );
    }

    #[test]
    fn png_crops_are_chw_with_zeros_outside_the_frame() {
        let d = tempfile::tempdir().unwrap();
        let t = hand_made(d.path());
        let mut frames = PngFrames.open(&t).unwrap();
        // Crop 2 centred on (0, 1): columns -1..=0, rows 0..=1.
        let mut out = [0xAAu8; 12];
        frames.rgb_crop(0, 0, 1, 2, &mut out).unwrap();
        #[rustfmt::skip]
        let want = [
            0, 0, 0, 0,   // R: (-1,0) (0,0) / (-1,1) (0,1)
            0, 1, 0, 21,  // G
            0, 7, 0, 7,   // B
        ];
        assert_eq!(out, want);
        // Crop 2 centred on (3, 1): columns 2..=3, rows 0..=1.
        frames.rgb_crop(1, 3, 1, 2, &mut out).unwrap();
        assert_eq!(out, [20, 30, 20, 30, 1, 1, 21, 21, 7, 7, 7, 7]);
        // Far outside: all zeros.
        frames.rgb_crop(1, 100, -100, 2, &mut out).unwrap();
        assert_eq!(out, [0; 12]);
        // An odd crop size is the core's refusal, naming the trajectory and frame.
        let e = frames.rgb_crop(1, 1, 1, 3, &mut [0; 27]).unwrap_err();
        assert_eq!((e.trajectory.as_str(), e.index), ("p/t", 1));
    }

    #[test]
    fn png_frames_name_missing_and_wrongly_sized_files() {
        let d = tempfile::tempdir().unwrap();
        let mut t = hand_made(d.path());
        t.frame = FrameSize::new(5, 3).unwrap();
        let mut out = [0u8; 12];
        let e = PngFrames
            .open(&t)
            .unwrap()
            .rgb_crop(1, 1, 1, 2, &mut out)
            .unwrap_err();
        assert_eq!((e.trajectory.as_str(), e.index), ("p/t", 1));
        assert!(
            e.message.contains("is 4x3, the trajectory declares 5x3"),
            "{e}"
        );
        t.labels[0].frame_file = "gone.png".into();
        let e = PngFrames
            .open(&t)
            .unwrap()
            .rgb_crop(0, 1, 1, 2, &mut out)
            .unwrap_err();
        assert_eq!(e.index, 0);
        assert!(e.message.contains("gone.png"), "{e}");
    }

    #[test]
    fn rendered_crops_equal_the_png_frames_crops() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let labels_only = synth_dataset(a.path(), Frames::None);
        let with_png = synth_dataset(b.path(), Frames::Png);
        let t = labels_only
            .load(&labels_only.trajectories()[0], false)
            .unwrap();
        let tp = with_png.load(&with_png.trajectories()[0], true).unwrap();
        assert_eq!(t.labels, tp.labels);
        let generator = synth::generator_of(labels_only.manifest().unwrap())
            .unwrap()
            .unwrap();
        let rendered = SynthFrames::new(generator);
        let mut synth = rendered.open(&t).unwrap();
        let mut png = PngFrames.open(&tp).unwrap();
        let crop = 32;
        let (mut x, mut y) = (vec![0u8; 3 * crop * crop], vec![1u8; 3 * crop * crop]);
        let last = t.labels.len() - 1;
        for (i, cx, cy) in [
            (0, t.labels[0].x, t.labels[0].y),
            (last, t.labels[last].x, t.labels[last].y),
            (3, 0, 0),
            (5, 159, 119),
            (7, -20, 60),
        ] {
            synth.rgb_crop(i, cx, cy, crop, &mut x).unwrap();
            png.rgb_crop(i, cx, cy, crop, &mut y).unwrap();
            assert!(x == y, "frame {i} at ({cx}, {cy})");
        }
        // A crop at the corner has its zeros.
        synth.rgb_crop(3, 0, 0, crop, &mut x).unwrap();
        assert_eq!(x[0], 0);
        assert!(x.iter().any(|&v| v != 0));
    }

    #[test]
    fn frame_source_follows_the_input_and_the_dataset() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let synthetic = synth_dataset(a.path(), Frames::None);
        for (input, reads_files) in [
            (FrameInput::Auto, false),
            (FrameInput::Render, false),
            (FrameInput::Png, true),
        ] {
            let (_, files) = frame_source(&synthetic, input).unwrap();
            assert_eq!(files, reads_files, "{input:?}");
        }
        // A dataset without a generator.
        let plain = Dataset::loose(b.path());
        assert!(frame_source(&plain, FrameInput::Auto).unwrap().1);
        assert!(frame_source(&plain, FrameInput::Png).unwrap().1);
        let e = frame_source(&plain, FrameInput::Render).err().unwrap();
        assert!(
            e.contains(&b.path().display().to_string()) && e.contains("--frames png"),
            "{e}"
        );
    }

    #[test]
    fn synth_frames_refuse_other_ids_and_sizes() {
        let a = tempfile::tempdir().unwrap();
        let data = synth_dataset(a.path(), Frames::None);
        let generator = synth::generator_of(data.manifest().unwrap())
            .unwrap()
            .unwrap();
        let source = SynthFrames::new(generator);
        let mut t = data.load(&data.trajectories()[0], false).unwrap();
        t.frame = FrameSize::new(161, 120).unwrap();
        let e = source.open(&t).err().unwrap();
        assert!(
            e.message
                .contains("renders 160x120, the labels declare 161x120"),
            "{e}"
        );
        t.id.patient = "clip".into();
        let e = source.open(&t).err().unwrap();
        assert_eq!(e.trajectory, "clip/000");
        assert!(e.message.contains("not a generator id"), "{e}");
    }

    #[test]
    fn a_frame_past_the_end_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let t = Trajectory {
            id: crate::dataset::TrajectoryId {
                patient: "000".into(),
                trajectory: "000".into(),
            },
            dir: dir.path().to_path_buf(),
            frame: sutureformer_core::geometry::FrameSize::new(160, 120).unwrap(),
            labels: Vec::new(),
        };
        let mut out = vec![0u8; 3 * 8 * 8];
        let e = PngFrames
            .open(&t)
            .unwrap()
            .rgb_crop(0, 1, 1, 8, &mut out)
            .unwrap_err();
        assert_eq!(e.message, "the trajectory has 0 frames");
        let g = Generator::new(
            sutureformer_synth::SceneConfig {
                width: 160,
                height: 120,
                ..sutureformer_synth::SceneConfig::default()
            },
            1,
        )
        .unwrap();
        let synth = SynthFrames::new(g);
        let e = synth
            .open(&t)
            .unwrap()
            .rgb_crop(3, 1, 1, 8, &mut out)
            .unwrap_err();
        assert_eq!(
            (e.index, e.message.as_str()),
            (3, "the trajectory has 0 frames")
        );
    }
}
