//! The embedded synthetic clip: one stitch from `sutureformer-synth`, rendered frame by
//! frame on demand, with the labels a dataset would carry for it (its nine expert
//! keyframes densified by core's spline) and the rendered truth. Its identity (seed,
//! patient, trajectory) is `sutureformer-assets`', the CLI's default clip: the page and
//! `sutureformer predict` play the same pixels.

use sutureformer_core::annotate;
use sutureformer_core::geometry::{FrameSize, PixelPoint};
use sutureformer_core::split::{self, Setting, Split};
use sutureformer_synth::{Clip, Generator, SceneConfig};

use crate::Error;
use crate::error::During;

/// The generator seed of the embedded clip (`sutureformer-assets`' default clip).
pub const SEED: u64 = sutureformer_assets::CLIP_SEED;
/// Its patient and trajectory in that generator's dataset.
pub const PATIENT: u32 = sutureformer_assets::CLIP_PATIENT;
/// See [`PATIENT`].
pub const TRAJECTORY: u32 = sutureformer_assets::CLIP_TRAJECTORY;

/// A synthetic clip with its labels.
#[derive(Debug, Clone)]
pub struct SynthClip {
    clip: Clip,
    frame: FrameSize,
    fps: f64,
    labels: Vec<annotate::Label>,
    rgb: Vec<u8>,
}

impl SynthClip {
    /// The embedded clip: [`SEED`], [`PATIENT`], [`TRAJECTORY`] under the default scene
    /// distribution (docs/scene-default.toml), so its frames are the ones `synth` writes.
    pub fn embedded() -> Result<Self, Error> {
        Self::new(SceneConfig::default(), SEED, PATIENT, TRAJECTORY)
    }

    /// Trajectory `trajectory` of patient `patient` of the generator `(config, seed)`.
    pub fn new(
        config: SceneConfig,
        seed: u64,
        patient: u32,
        trajectory: u32,
    ) -> Result<Self, Error> {
        let generator = Generator::new(config, seed)?;
        let clip = generator.clip(patient, trajectory);
        let [w, h] = clip.frame_size();
        let frame = FrameSize::new(w, h).during("clip frame size")?;
        let keyframes = sutureformer_data::keyframes::clip_keyframes(&clip);
        let labels = annotate::densify_vec(&keyframes, frame).during("densifying the keyframes")?;
        let rgb = vec![0; w as usize * h as usize * 3];
        Ok(Self {
            clip,
            frame,
            fps: config.fps,
            labels,
            rgb,
        })
    }

    /// The frame size.
    pub fn frame_size(&self) -> FrameSize {
        self.frame
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Number of frames.
    pub fn n_frames(&self) -> u32 {
        self.clip.n_frames()
    }

    /// The labels: one per frame, the keyframes densified by core's natural spline.
    pub fn labels(&self) -> &[annotate::Label] {
        &self.labels
    }

    /// The rendered (true) tip of every frame.
    pub fn truth(&self) -> Vec<PixelPoint> {
        (0..self.n_frames())
            .filter_map(|t| self.clip.tip(t))
            .map(|[x, y]| PixelPoint::new(x, y))
            .collect()
    }

    /// Where a setting splits this clip.
    pub fn split(&self, setting: Setting) -> Result<Split, Error> {
        split::split(self.labels.iter().map(|l| l.is_keyframe), setting).map_err(|skip| {
            Error::Argument {
                what: "setting",
                message: format!("{setting}: {skip}"),
            }
        })
    }

    /// Renders the `crop × crop` window of frame `frame` centred on pixel `(cx, cy)` (as
    /// core's crop: top-left `(cx - crop/2, cy - crop/2)`) as HWC RGB into `out`: the same
    /// bytes as cutting it out of [`render_rgba`](Self::render_rgba), computing only the
    /// window.
    pub fn render_window(
        &self,
        frame: u32,
        cx: i64,
        cy: i64,
        crop: u32,
        out: &mut [u8],
    ) -> Result<(), Error> {
        let half = i64::from(crop / 2);
        self.clip.render_window(
            frame,
            cx.saturating_sub(half),
            cy.saturating_sub(half),
            crop,
            crop,
            out,
        )?;
        Ok(())
    }

    /// Renders frame `frame` as RGBA (`W×H×4`, alpha 255) into `out`.
    pub fn render_rgba(&mut self, frame: u32, out: &mut [u8]) -> Result<(), Error> {
        let n = self.rgb.len() / 3 * 4;
        if out.len() != n {
            return Err(Error::argument(
                "RGBA buffer",
                format!("{} bytes, W*H*4 = {n} expected", out.len()),
            ));
        }
        self.clip.render(frame, &mut self.rgb)?;
        for (d, s) in out.chunks_exact_mut(4).zip(self.rgb.chunks_exact(3)) {
            d[..3].copy_from_slice(s);
            d[3] = 255;
        }
        Ok(())
    }
}
