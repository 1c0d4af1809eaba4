//! The generator: configuration + seed, and the per-patient style it draws.

use crate::Error;
use crate::clip::Clip;
use crate::config::{ArcChoice, Interval, SceneConfig};
use crate::patient::{Handedness, NeedleArc, PatientStyle};
use crate::rng::{Rng, key};

/// A deterministic scene generator: configuration plus seed.
///
/// ```
/// use sutureformer_synth::{Generator, SceneConfig};
/// let cfg = SceneConfig { width: 160, height: 120, ..SceneConfig::default() };
/// let generator = Generator::new(cfg, 42).unwrap();
/// let clip = generator.clip(3, 7);
/// let mut rgb = vec![0u8; 160 * 120 * 3];
/// clip.render(0, &mut rgb).unwrap();
/// assert_eq!(clip.keyframes()[0].frame, 0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Generator {
    config: SceneConfig,
    seed: u64,
}

pub(crate) const TAG_PATIENT: u64 = 1;
pub(crate) const TAG_CLIP: u64 = 2;

fn color(rng: &mut Rng, c: &[Interval; 3]) -> [f32; 3] {
    [
        rng.draw(c[0]) as f32,
        rng.draw(c[1]) as f32,
        rng.draw(c[2]) as f32,
    ]
}

impl Generator {
    /// A generator for `config` (validated) and `seed`.
    pub fn new(config: SceneConfig, seed: u64) -> Result<Self, Error> {
        config.validate()?;
        Ok(Self { config, seed })
    }

    /// The configuration.
    pub fn config(&self) -> &SceneConfig {
        &self.config
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The style of `patient` (pure function of configuration, seed and patient).
    pub fn patient_style(&self, patient: u32) -> PatientStyle {
        let cfg = &self.config;
        let mut rng = Rng::new(key(&[self.seed, TAG_PATIENT, u64::from(patient)]));
        let unit = f64::from(cfg.width.min(cfg.height));
        let handedness = if rng.coin(cfg.left_handed_fraction) {
            Handedness::Left
        } else {
            Handedness::Right
        };
        let needle_arc = match cfg.needle_arcs {
            ArcChoice::ThreeEighths => NeedleArc::ThreeEighths,
            ArcChoice::Half => NeedleArc::Half,
            ArcChoice::Either => {
                if rng.coin(0.5) {
                    NeedleArc::ThreeEighths
                } else {
                    NeedleArc::Half
                }
            }
        };
        let needle_radius_px = rng.draw(cfg.needle_radius) * unit;
        let needle_tilt_deg = rng.draw(cfg.needle_tilt_deg);
        let bite_depth = rng.draw(cfg.bite_depth);
        let grip_position = rng.draw(cfg.grip_position);
        let speed_variation = rng.draw(cfg.speed_variation);
        let pause_fraction = rng.draw(cfg.pause_fraction);
        let tremor_px = rng.draw(cfg.tremor_px);
        let tremor_hz = rng.draw(cfg.tremor_hz);
        let slowness = rng.unit();
        let driver_yaw_deg = rng.uniform(10.0, 40.0);
        let driver_elevation_deg = rng.uniform(20.0, 40.0);
        let tissue_light = color(&mut rng, &cfg.tissue_light);
        let tissue_dark = color(&mut rng, &cfg.tissue_dark);
        let vessel_color = [
            tissue_dark[0] * rng.uniform(0.55, 0.8) as f32,
            tissue_dark[1] * rng.uniform(0.3, 0.6) as f32,
            tissue_dark[2] * rng.uniform(0.5, 0.9) as f32,
        ];
        let vessel_strength = rng.draw(cfg.vessel_strength) as f32;
        let specular = rng.draw(cfg.specular) as f32;
        let vignette = rng.draw(cfg.vignette) as f32;
        let sensor_noise = rng.draw(cfg.sensor_noise) as f32;
        const THREADS: [[f32; 3]; 4] = [
            [0.42, 0.22, 0.62], // violet (braided absorbable)
            [0.14, 0.22, 0.55], // blue (monofilament)
            [0.16, 0.38, 0.26], // green
            [0.80, 0.78, 0.70], // undyed
        ];
        let thread_color = THREADS[(rng.next_u64() % 4) as usize];
        let wound_width_px = rng.draw(cfg.wound_width) * unit;
        let tissue_seed = rng.next_u64() as u32;
        let bite_mirrored = rng.coin(0.5);
        PatientStyle {
            handedness,
            needle_arc,
            needle_radius_px,
            needle_tilt_deg,
            bite_depth,
            grip_position,
            speed_variation,
            pause_fraction,
            tremor_px,
            tremor_hz,
            slowness,
            driver_yaw_deg,
            driver_elevation_deg,
            tissue_light,
            tissue_dark,
            vessel_color,
            vessel_strength,
            specular,
            vignette,
            sensor_noise,
            thread_color,
            wound_width_px,
            tissue_seed,
            bite_mirrored,
        }
    }

    /// Trajectory `trajectory` of `patient`: one stitch, with its precomputed tissue
    /// texture, motion and annotations. Building it costs a few tens of milliseconds (the
    /// texture); rendering frames or crops from it is then cheap.
    pub fn clip(&self, patient: u32, trajectory: u32) -> Clip {
        let style = self.patient_style(patient);
        let clip_key = key(&[
            self.seed,
            TAG_CLIP,
            u64::from(patient),
            u64::from(trajectory),
        ]);
        Clip::build(&self.config, style, clip_key)
    }
}
