//! What the generator draws once per patient: the surgeon's hand and style, the needle
//! and the tissue's look (a leaf module: the generator draws it, a clip reads it).

/// Which hand holds the needle driver; the driver enters from that side of the frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Handedness {
    /// Driver from the right edge.
    Right,
    /// Driver from the left edge.
    Left,
}

/// The needle's arc.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NeedleArc {
    /// A 3/8 circle (135°).
    ThreeEighths,
    /// A 1/2 circle (180°).
    Half,
}

impl NeedleArc {
    /// The arc's angle in radians.
    pub fn radians(self) -> f64 {
        match self {
            NeedleArc::ThreeEighths => 0.75 * core::f64::consts::PI,
            NeedleArc::Half => core::f64::consts::PI,
        }
    }
}

/// Everything drawn once per patient: the tissue's look, the needle, and the surgeon's
/// style. Every trajectory of the patient shares it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatientStyle {
    /// Side the driver enters from.
    pub handedness: Handedness,
    /// Needle type.
    pub needle_arc: NeedleArc,
    /// Needle radius in pixels at zoom 1.
    pub needle_radius_px: f64,
    /// Mean tilt of the needle's plane from the vertical, degrees (clips jitter it).
    pub needle_tilt_deg: f64,
    /// Fraction of the needle's arc under the tissue during a bite.
    pub bite_depth: f64,
    /// Grip position as a fraction of the arc from the tip.
    pub grip_position: f64,
    /// Speed modulation amplitude inside a phase (0 = minimum-jerk).
    pub speed_variation: f64,
    /// Mean pause at entry and at exit, as a fraction of the trajectory.
    pub pause_fraction: f64,
    /// Hand tremor amplitude in pixels.
    pub tremor_px: f64,
    /// Hand tremor frequency in Hz.
    pub tremor_hz: f64,
    /// 0 = this surgeon's trajectories tend to the shortest allowed, 1 = the longest.
    pub slowness: f64,
    /// Driver yaw away from the wound's direction, degrees (toward the bottom edge).
    pub driver_yaw_deg: f64,
    /// Driver shaft elevation above the tissue, degrees.
    pub driver_elevation_deg: f64,
    /// Light tissue colour (linear RGB, 0..1).
    pub tissue_light: [f32; 3],
    /// Dark tissue colour.
    pub tissue_dark: [f32; 3],
    /// Vessel colour.
    pub vessel_color: [f32; 3],
    /// Vessel strength, 0..1.
    pub vessel_strength: f32,
    /// Specular highlight strength.
    pub specular: f32,
    /// Light fall-off toward the corners.
    pub vignette: f32,
    /// Sensor noise in 8-bit levels.
    pub sensor_noise: f32,
    /// Suture thread colour.
    pub thread_color: [f32; 3],
    /// Wound half-width (gap) in pixels at zoom 1.
    pub wound_width_px: f64,
    /// Seed of the patient's tissue texture.
    pub tissue_seed: u32,
    /// Whether bites run in the mirrored direction across the wound.
    pub bite_mirrored: bool,
}
