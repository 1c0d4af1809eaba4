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
        let path = t.dir.join(&t.labels[index].frame_file);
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
        let frame = self.t.labels[index].frame_index.unwrap_or(index as u32);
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

impl FrameInput {
    /// Every value's name, as the command line spells it.
    pub const NAMES: &[&str] = &["auto", "png", "render"];

    /// Its name.
    pub const fn name(self) -> &'static str {
        match self {
            FrameInput::Auto => "auto",
            FrameInput::Png => "png",
            FrameInput::Render => "render",
        }
    }
}

impl std::str::FromStr for FrameInput {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        [FrameInput::Auto, FrameInput::Png, FrameInput::Render]
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("{s:?}: expected one of {}", Self::NAMES.join(", ")))
    }
}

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
