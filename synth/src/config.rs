//! The scene distribution: a range for every parameter the generator draws.

use crate::Error;

/// A closed interval `[min, max]` of real values; the generator draws uniformly from it.
/// `min == max` fixes the value.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Interval {
    /// Lower bound (inclusive).
    pub min: f64,
    /// Upper bound (inclusive).
    pub max: f64,
}

impl Interval {
    /// The interval `[min, max]`.
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// Checks `min <= max`, finiteness, and that both bounds lie in `[lo, hi]`.
    fn check(&self, field: &'static str, lo: f64, hi: f64) -> Result<(), Error> {
        if !(self.min.is_finite() && self.max.is_finite()) || self.min > self.max {
            return Err(Error::InvalidRange { field });
        }
        if self.min < lo || self.max > hi {
            return Err(Error::OutOfDomain { field });
        }
        Ok(())
    }
}

/// A closed interval `[min, max]` of counts; the generator draws uniformly from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CountInterval {
    /// Lower bound (inclusive).
    pub min: u32,
    /// Upper bound (inclusive).
    pub max: u32,
}

impl CountInterval {
    /// The interval `[min, max]`.
    pub const fn new(min: u32, max: u32) -> Self {
        Self { min, max }
    }

    fn check(&self, field: &'static str, lo: u32, hi: u32) -> Result<(), Error> {
        if self.min > self.max {
            return Err(Error::InvalidRange { field });
        }
        if self.min < lo || self.max > hi {
            return Err(Error::OutOfDomain { field });
        }
        Ok(())
    }
}

/// Which curved needles the generator may draw for a patient.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum ArcChoice {
    /// Only 3/8-circle needles.
    ThreeEighths,
    /// Only 1/2-circle needles.
    Half,
    /// Either, with equal probability (the default).
    #[default]
    Either,
}

/// The distribution of suturing scenes.
///
/// Lengths marked "unit" are fractions of the frame's shorter side (`min(width, height)`),
/// so a configuration keeps its look when only the frame size changes. The defaults
/// (listed per field) describe the paper's profile: 1264×902 frames at 30 fps,
/// 40–160 frames per trajectory. With the `serde` feature the struct deserialises from
/// partial documents: missing fields take their defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default))]
pub struct SceneConfig {
    /// Frame width in pixels, 64..=4096. Default 1264.
    pub width: u32,
    /// Frame height in pixels, 64..=4096. Default 902.
    pub height: u32,
    /// Frame rate in frames per second (sets the tremor's frequency), 1..=1000. Default 30.
    pub fps: f64,
    /// Frames per trajectory, `min >= 20`. Default 40..=160.
    pub frames: CountInterval,
    /// Needle radius (unit). Default 0.1..0.15.
    pub needle_radius: Interval,
    /// Needle arc lengths to choose from. Default [`ArcChoice::Either`].
    pub needle_arcs: ArcChoice,
    /// Tilt of the needle's plane from the vertical, degrees, 5..=80; its circle projects
    /// to an ellipse with minor/major axis ratio `sin(tilt)`. Default 25..60.
    pub needle_tilt_deg: Interval,
    /// Fraction of the needle's arc that passes under the tissue in a bite, 0.3..=0.62.
    /// Default 0.45..0.6.
    pub bite_depth: Interval,
    /// Where the driver grips the needle, as a fraction of the arc from the tip,
    /// 0.5..=0.92. Default 0.7..0.85.
    pub grip_position: Interval,
    /// Distance (unit) the needle travels in the approach. Default 0.14..0.28.
    pub approach_distance: Interval,
    /// Rotation (degrees) the needle makes during the approach. Default 10..40.
    pub approach_rotation_deg: Interval,
    /// Distance (unit) the grasper pulls the tip along its axis. Default 0.08..0.18.
    pub pull_distance: Interval,
    /// Rotation (degrees) of the needle's body behind the pulled tip. Default 10..30.
    pub pull_rotation_deg: Interval,
    /// Surgeon style: amplitude of the speed modulation inside a phase, 0..=0.9
    /// (0 = minimum-jerk profiles). Default 0..0.6.
    pub speed_variation: Interval,
    /// Surgeon style: each of the two pauses (at entry, at exit) as a fraction of the
    /// trajectory, 0..=0.1. Default 0..0.08.
    pub pause_fraction: Interval,
    /// Surgeon style: hand tremor amplitude in pixels. Default 0.2..1.2.
    pub tremor_px: Interval,
    /// Surgeon style: hand tremor frequency in Hz. Default 5..10.
    pub tremor_hz: Interval,
    /// Camera zoom per clip, 0.3..=3 (the clip may zoom out further to keep the needle
    /// path in view). Default 0.9..1.2.
    pub zoom: Interval,
    /// Camera drift over a clip, in pixels. Default 4..30.
    pub drift_px: Interval,
    /// Light tissue colour, RGB in 0..=1 per channel. Default pink.
    pub tissue_light: [Interval; 3],
    /// Dark tissue colour, RGB in 0..=1 per channel. Default dark red.
    pub tissue_dark: [Interval; 3],
    /// Strength of the vessel-like ridges, 0..=1. Default 0.3..0.8.
    pub vessel_strength: Interval,
    /// Strength of the moist specular highlights, 0..=2. Default 0.3..1.0.
    pub specular: Interval,
    /// Endoscope light fall-off toward the corners, 0..=0.9. Default 0.35..0.6.
    pub vignette: Interval,
    /// Sensor noise amplitude in 8-bit levels, 0..=32. Default 1.5..4.
    pub sensor_noise: Interval,
    /// Tissue texture resolution: one texel per this many pixels, 1..=8; larger is
    /// blurrier and faster to prepare. Default 2.
    pub texel_px: f64,
    /// Half-width of the wound's gap (unit). Default 0.012..0.022.
    pub wound_width: Interval,
    /// Earlier stitches of the running suture visible along the wound, 0..=12.
    /// Default 1..=4.
    pub previous_stitches: CountInterval,
    /// Spacing of the stitches along the wound (unit). Default 0.06..0.09.
    pub stitch_spacing: Interval,
    /// Fraction of patients whose surgeon drives from the left, 0..=1. Default 0.2.
    pub left_handed_fraction: f64,
    /// Distance in pixels between an annotated keyframe and the true tip, 0..=10.
    /// Default 1..2.
    pub annotation_noise_px: Interval,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            width: 1264,
            height: 902,
            fps: 30.0,
            frames: CountInterval::new(40, 160),
            needle_radius: Interval::new(0.1, 0.15),
            needle_arcs: ArcChoice::Either,
            needle_tilt_deg: Interval::new(25.0, 60.0),
            bite_depth: Interval::new(0.45, 0.6),
            grip_position: Interval::new(0.7, 0.85),
            approach_distance: Interval::new(0.14, 0.28),
            approach_rotation_deg: Interval::new(10.0, 40.0),
            pull_distance: Interval::new(0.08, 0.18),
            pull_rotation_deg: Interval::new(10.0, 30.0),
            speed_variation: Interval::new(0.0, 0.6),
            pause_fraction: Interval::new(0.0, 0.08),
            tremor_px: Interval::new(0.2, 1.2),
            tremor_hz: Interval::new(5.0, 10.0),
            zoom: Interval::new(0.9, 1.2),
            drift_px: Interval::new(4.0, 30.0),
            tissue_light: [
                Interval::new(0.78, 0.95),
                Interval::new(0.42, 0.6),
                Interval::new(0.42, 0.58),
            ],
            tissue_dark: [
                Interval::new(0.42, 0.6),
                Interval::new(0.08, 0.18),
                Interval::new(0.09, 0.18),
            ],
            vessel_strength: Interval::new(0.3, 0.8),
            specular: Interval::new(0.3, 1.0),
            vignette: Interval::new(0.35, 0.6),
            sensor_noise: Interval::new(1.5, 4.0),
            texel_px: 2.0,
            wound_width: Interval::new(0.012, 0.022),
            previous_stitches: CountInterval::new(1, 4),
            stitch_spacing: Interval::new(0.06, 0.09),
            left_handed_fraction: 0.2,
            annotation_noise_px: Interval::new(1.0, 2.0),
        }
    }
}

impl SceneConfig {
    /// Checks every range for `min <= max`, finite bounds and the supported domain
    /// (given in each field's documentation).
    ///
    /// ```
    /// use sutureformer_synth::{Error, Interval, SceneConfig};
    /// let mut cfg = SceneConfig::default();
    /// assert!(cfg.validate().is_ok());
    /// cfg.zoom = Interval::new(1.2, 0.9);
    /// assert_eq!(cfg.validate(), Err(Error::InvalidRange { field: "zoom" }));
    /// ```
    pub fn validate(&self) -> Result<(), Error> {
        if !(64..=4096).contains(&self.width) {
            return Err(Error::OutOfDomain { field: "width" });
        }
        if !(64..=4096).contains(&self.height) {
            return Err(Error::OutOfDomain { field: "height" });
        }
        if !(self.fps.is_finite() && (1.0..=1000.0).contains(&self.fps)) {
            return Err(Error::OutOfDomain { field: "fps" });
        }
        self.frames.check("frames", 20, 100_000)?;
        self.needle_radius.check("needle_radius", 0.02, 0.25)?;
        self.needle_tilt_deg.check("needle_tilt_deg", 5.0, 80.0)?;
        self.bite_depth.check("bite_depth", 0.3, 0.62)?;
        self.grip_position.check("grip_position", 0.5, 0.92)?;
        self.approach_distance
            .check("approach_distance", 0.0, 0.5)?;
        self.approach_rotation_deg
            .check("approach_rotation_deg", 0.0, 60.0)?;
        self.pull_distance.check("pull_distance", 0.0, 0.4)?;
        self.pull_rotation_deg
            .check("pull_rotation_deg", 0.0, 45.0)?;
        self.speed_variation.check("speed_variation", 0.0, 0.9)?;
        self.pause_fraction.check("pause_fraction", 0.0, 0.1)?;
        self.tremor_px.check("tremor_px", 0.0, 10.0)?;
        self.tremor_hz.check("tremor_hz", 0.0, 30.0)?;
        self.zoom.check("zoom", 0.3, 3.0)?;
        self.drift_px.check("drift_px", 0.0, 200.0)?;
        for c in &self.tissue_light {
            c.check("tissue_light", 0.0, 1.0)?;
        }
        for c in &self.tissue_dark {
            c.check("tissue_dark", 0.0, 1.0)?;
        }
        self.vessel_strength.check("vessel_strength", 0.0, 1.0)?;
        self.specular.check("specular", 0.0, 2.0)?;
        self.vignette.check("vignette", 0.0, 0.9)?;
        self.sensor_noise.check("sensor_noise", 0.0, 32.0)?;
        if !(self.texel_px.is_finite() && (1.0..=8.0).contains(&self.texel_px)) {
            return Err(Error::OutOfDomain { field: "texel_px" });
        }
        self.wound_width.check("wound_width", 0.002, 0.05)?;
        self.previous_stitches.check("previous_stitches", 0, 12)?;
        self.stitch_spacing.check("stitch_spacing", 0.02, 0.3)?;
        if !(self.left_handed_fraction.is_finite()
            && (0.0..=1.0).contains(&self.left_handed_fraction))
        {
            return Err(Error::OutOfDomain {
                field: "left_handed_fraction",
            });
        }
        self.annotation_noise_px
            .check("annotation_noise_px", 0.0, 10.0)?;
        Ok(())
    }
}

#[cfg(all(test, feature = "serde"))]
mod serde_tests {
    use super::*;
    use serde::Deserialize;
    use serde::de::value::{Error as DeError, MapDeserializer};

    #[test]
    fn partial_configs_take_defaults() {
        let fields = [("width", 640u32), ("height", 480u32)];
        let de = MapDeserializer::<_, DeError>::new(fields.into_iter());
        let cfg = SceneConfig::deserialize(de).unwrap();
        assert_eq!(cfg.width, 640);
        assert_eq!(cfg.height, 480);
        assert_eq!(cfg.frames, SceneConfig::default().frames);
        assert!(cfg.validate().is_ok());
    }
}
