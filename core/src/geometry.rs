//! Frames, points, the 9-action table, discretisation and one rollout step
//! (method.md §1, §5 action table, §6 step 4, §8 expert action).
//!
//! Two coordinate systems meet here: pixels ([`PixelPoint`], `f64`, x right, y down, in
//! the clip's own frame size) and normalised coordinates ([`Point`], `f32`, the model's
//! space) with `u = x / (W-1)`, `v = y / (H-1)`.

use crate::{Error, Result};

/// Number of discrete actions (8 compass directions and idle).
pub const N_ACTIONS: usize = 9;

/// `1/√2`, the component of a diagonal unit action.
const A: f32 = core::f32::consts::FRAC_1_SQRT_2;

/// The action table in method.md's order: up, NE, right, SE, down, SW, left, NW, idle.
/// Unit vectors in normalised space with y pointing down; idle is the zero vector.
pub const ACTIONS: [Point; N_ACTIONS] = [
    Point::new(0.0, -1.0),
    Point::new(A, -A),
    Point::new(1.0, 0.0),
    Point::new(A, A),
    Point::new(0.0, 1.0),
    Point::new(-A, A),
    Point::new(-1.0, 0.0),
    Point::new(-A, -A),
    Point::new(0.0, 0.0),
];

/// Index of the idle action in [`ACTIONS`].
pub const IDLE: usize = 8;

/// Short names of the actions, index-aligned with [`ACTIONS`].
pub const ACTION_NAMES: [&str; N_ACTIONS] = [
    "up", "NE", "right", "SE", "down", "SW", "left", "NW", "idle",
];

/// Displacements shorter than this (normalised units) are idle.
pub const IDLE_THRESHOLD: f32 = 1e-6;

/// A point or displacement in normalised coordinates (`f32`, the model's space).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Point {
    /// Horizontal coordinate, 0 at the left edge and 1 at the right edge.
    pub x: f32,
    /// Vertical coordinate, 0 at the top edge and 1 at the bottom edge.
    pub y: f32,
}

impl Point {
    /// A point from its coordinates.
    pub const fn new(x: f32, y: f32) -> Self {
        Self { x, y }
    }

    /// Both coordinates clamped into `[0, 1]`. NaN stays NaN (callers validate first).
    pub fn clamp_unit(self) -> Self {
        Self::new(self.x.clamp(0.0, 1.0), self.y.clamp(0.0, 1.0))
    }

    /// Whether both coordinates are finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }

    /// Euclidean length, through libm.
    pub fn norm(self) -> f32 {
        libm::sqrtf(self.x * self.x + self.y * self.y)
    }
}

impl core::ops::Sub for Point {
    type Output = Point;

    /// The displacement `self - other`.
    fn sub(self, other: Self) -> Self {
        Self::new(self.x - other.x, self.y - other.y)
    }
}

/// A point in pixels (`f64`), x to the right, y down.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PixelPoint {
    /// Column, 0 at the left edge.
    pub x: f64,
    /// Row, 0 at the top edge.
    pub y: f64,
}

impl PixelPoint {
    /// A pixel point from its coordinates.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// Euclidean distance to `other`, through libm.
    pub fn distance(self, other: Self) -> f64 {
        let dx = self.x - other.x;
        let dy = self.y - other.y;
        libm::sqrt(dx * dx + dy * dy)
    }

    /// Whether both coordinates are finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

/// The size of a clip's frames in pixels. Every clip has its own; nothing assumes the
/// paper's 1264×902.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameSize {
    width: u32,
    height: u32,
}

impl FrameSize {
    /// A frame size; width and height must be at least 2 because coordinates divide by
    /// `W-1` and `H-1`.
    ///
    /// ```
    /// use sutureformer_core::geometry::FrameSize;
    /// assert!(FrameSize::new(1264, 902).is_ok());
    /// assert!(FrameSize::new(1, 902).is_err());
    /// ```
    pub const fn new(width: u32, height: u32) -> Result<Self> {
        if width < 2 || height < 2 {
            return Err(Error::InvalidFrameSize { width, height });
        }
        Ok(Self { width, height })
    }

    /// Width in pixels.
    pub const fn width(self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub const fn height(self) -> u32 {
        self.height
    }

    /// The largest pixel indices `(W-1, H-1)`, the divisors of normalisation.
    pub fn scale(self) -> (f64, f64) {
        (f64::from(self.width - 1), f64::from(self.height - 1))
    }

    /// Pixels to normalised coordinates: `u = x/(W-1)`, `v = y/(H-1)` (not clamped).
    pub fn to_normalized(self, p: PixelPoint) -> Point {
        let (sx, sy) = self.scale();
        Point::new((p.x / sx) as f32, (p.y / sy) as f32)
    }

    /// Normalised coordinates to pixels: `x = u (W-1)`, `y = v (H-1)` (not clamped).
    pub fn to_pixels(self, p: Point) -> PixelPoint {
        let (sx, sy) = self.scale();
        PixelPoint::new(f64::from(p.x) * sx, f64::from(p.y) * sy)
    }

    /// Whether a pixel point lies inside the frame, `0 <= x <= W-1`, `0 <= y <= H-1`.
    pub fn contains(self, p: PixelPoint) -> bool {
        let (sx, sy) = self.scale();
        (0.0..=sx).contains(&p.x) && (0.0..=sy).contains(&p.y)
    }

    /// A pixel point clamped into the frame. NaN stays NaN (callers validate first).
    pub fn clamp(self, p: PixelPoint) -> PixelPoint {
        let (sx, sy) = self.scale();
        PixelPoint::new(p.x.clamp(0.0, sx), p.y.clamp(0.0, sy))
    }

    /// Integer pixel coordinates clamped into the frame.
    pub fn clamp_int(self, x: i64, y: i64) -> (i64, i64) {
        (
            x.clamp(0, i64::from(self.width) - 1),
            y.clamp(0, i64::from(self.height) - 1),
        )
    }
}

/// A displacement expressed as an action and a magnitude (method.md §8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Discrete {
    /// Index into [`ACTIONS`].
    pub action: usize,
    /// Length of the displacement in normalised units.
    pub magnitude: f32,
}

/// Discretises a displacement: idle if `|Δ| < 1e-6`, otherwise the compass action with the
/// largest cosine similarity to `Δ` (ties go to the lowest index); the magnitude is `|Δ|`.
///
/// ```
/// use sutureformer_core::geometry::{discretize, Point};
/// let d = discretize(Point::new(0.01, 0.0))?;
/// assert_eq!(d.action, 2); // right
/// assert_eq!(d.magnitude, 0.01);
/// # Ok::<(), sutureformer_core::Error>(())
/// ```
pub fn discretize(delta: Point) -> Result<Discrete> {
    if !delta.is_finite() {
        return Err(Error::NonFinite {
            what: "displacement",
            index: 0,
        });
    }
    let magnitude = delta.norm();
    if magnitude < IDLE_THRESHOLD {
        return Ok(Discrete {
            action: IDLE,
            magnitude,
        });
    }
    let mut cos = [f32::NEG_INFINITY; IDLE];
    for (c, u) in cos.iter_mut().zip(&ACTIONS) {
        *c = (delta.x * u.x + delta.y * u.y) / (magnitude * u.norm());
    }
    let best = first_argmax(&cos);
    Ok(Discrete {
        action: best,
        magnitude,
    })
}

/// Index of the largest value; ties go to the lowest index (strictly larger values win).
fn first_argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate() {
        if v > values[best] {
            best = i;
        }
    }
    best
}

/// Numerically stable softmax of the 9 direction logits (exp through libm).
///
/// Every logit must be finite.
pub fn softmax(logits: &[f32; N_ACTIONS]) -> Result<[f32; N_ACTIONS]> {
    let mut out = *logits;
    crate::nn::softmax(&mut out).map_err(|e| match e {
        Error::NonFinite { index, .. } => Error::NonFinite {
            what: "logits",
            index,
        },
        other => other,
    })?;
    Ok(out)
}

/// The probability-weighted direction `d = Σ_a π_a u_a`, summed in action order.
pub fn expected_direction(probs: &[f32; N_ACTIONS]) -> Point {
    let mut d = Point::default();
    for (p, u) in probs.iter().zip(&ACTIONS) {
        d.x += p * u.x;
        d.y += p * u.y;
    }
    d
}

/// One rollout step (method.md §6): `clamp(p + m · Σ_a π_a u_a, 0, 1)`.
///
/// `probs` are the direction probabilities (e.g. from [`softmax`]); they must be finite
/// and non-negative, as must the position and the magnitude.
///
/// ```
/// use sutureformer_core::geometry::{step, Point};
/// let mut probs = [0.0; 9];
/// probs[2] = 1.0; // all mass on "right"
/// let p = step(Point::new(0.5, 0.5), &probs, 0.1)?;
/// assert_eq!(p, Point::new(0.6, 0.5));
/// # Ok::<(), sutureformer_core::Error>(())
/// ```
pub fn step(position: Point, probs: &[f32; N_ACTIONS], magnitude: f32) -> Result<Point> {
    if !position.is_finite() {
        return Err(Error::NonFinite {
            what: "position",
            index: 0,
        });
    }
    if !magnitude.is_finite() {
        return Err(Error::NonFinite {
            what: "magnitude",
            index: 0,
        });
    }
    for (i, &p) in probs.iter().enumerate() {
        if !p.is_finite() {
            return Err(Error::NonFinite {
                what: "probabilities",
                index: i,
            });
        }
        if p < 0.0 {
            return Err(Error::OutOfRange {
                what: "probabilities",
                index: i,
                value: f64::from(p),
            });
        }
    }
    let d = expected_direction(probs);
    Ok(Point::new(position.x + magnitude * d.x, position.y + magnitude * d.y).clamp_unit())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_size_rejects_degenerate() {
        assert_eq!(
            FrameSize::new(1, 5),
            Err(Error::InvalidFrameSize {
                width: 1,
                height: 5
            })
        );
        assert!(FrameSize::new(5, 0).is_err());
        assert!(FrameSize::new(2, 2).is_ok());
    }

    #[test]
    fn normalisation_divides_by_largest_index() {
        let f = FrameSize::new(1264, 902).unwrap();
        let p = f.to_normalized(PixelPoint::new(631.5, 450.5));
        assert_eq!(p, Point::new(0.5, 0.5));
        let back = f.to_pixels(Point::new(1.0, 0.25));
        assert_eq!(back, PixelPoint::new(1263.0, 225.25));
        assert_eq!(
            f.clamp(PixelPoint::new(-3.0, 1000.0)),
            PixelPoint::new(0.0, 901.0)
        );
        assert_eq!(f.clamp_int(1300, -1), (1263, 0));
        assert!(f.contains(PixelPoint::new(1263.0, 0.0)));
        assert!(!f.contains(PixelPoint::new(1263.5, 0.0)));
    }

    #[test]
    fn each_compass_direction_and_idle() {
        let cases = [
            ((0.0, -1.0), 0),
            ((1.0, -1.0), 1),
            ((1.0, 0.0), 2),
            ((1.0, 1.0), 3),
            ((0.0, 1.0), 4),
            ((-1.0, 1.0), 5),
            ((-1.0, 0.0), 6),
            ((-1.0, -1.0), 7),
        ];
        for ((x, y), want) in cases {
            let d = discretize(Point::new(0.02 * x, 0.02 * y)).unwrap();
            assert_eq!(d.action, want, "direction ({x}, {y})");
        }
        // Slightly off-axis still picks the nearest direction.
        assert_eq!(discretize(Point::new(0.1, -0.03)).unwrap().action, 2);
        assert_eq!(discretize(Point::new(-0.03, -0.1)).unwrap().action, 0);
        let idle = discretize(Point::new(5e-7, -5e-7)).unwrap();
        assert_eq!(idle.action, IDLE);
        assert_eq!(discretize(Point::new(0.0, 0.0)).unwrap().action, IDLE);
        // 3-4-5 triangle: magnitude is the Euclidean length.
        let d = discretize(Point::new(0.03, 0.04)).unwrap();
        assert!((d.magnitude - 0.05).abs() < 1e-8);
        assert_eq!(d.action, 3);
    }

    #[test]
    fn ties_go_to_the_lowest_index() {
        assert_eq!(first_argmax(&[0.5, 0.7, 0.7, 0.1]), 1);
        assert_eq!(first_argmax(&[0.2, 0.2, 0.2]), 0);
        assert_eq!(first_argmax(&[0.1, 0.2, 0.3]), 2);
    }

    #[test]
    fn discretize_rejects_non_finite() {
        assert!(discretize(Point::new(f32::NAN, 0.0)).is_err());
        assert!(discretize(Point::new(0.0, f32::INFINITY)).is_err());
    }

    #[test]
    fn softmax_and_step() {
        let probs = softmax(&[0.0; 9]).unwrap();
        for p in probs {
            assert!((p - 1.0 / 9.0).abs() < 1e-7);
        }
        // Uniform probabilities cancel every direction: the step stays put.
        let p = step(Point::new(0.3, 0.7), &probs, 0.05).unwrap();
        assert!((p.x - 0.3).abs() < 1e-7 && (p.y - 0.7).abs() < 1e-7);
        // Half on up, half on right: direction (0.5, -0.5).
        let mut half = [0.0; 9];
        half[0] = 0.5;
        half[2] = 0.5;
        let p = step(Point::new(0.5, 0.5), &half, 0.2).unwrap();
        assert_eq!(p, Point::new(0.6, 0.4));
        // Clamped at the border.
        let mut down = [0.0; 9];
        down[4] = 1.0;
        assert_eq!(
            step(Point::new(0.5, 0.99), &down, 0.05).unwrap(),
            Point::new(0.5, 1.0)
        );
        assert!(softmax(&[f32::NAN; 9]).is_err());
        assert!(step(Point::new(0.5, 0.5), &half, f32::NAN).is_err());
        let mut neg = [0.0; 9];
        neg[0] = -0.1;
        assert!(step(Point::new(0.5, 0.5), &neg, 0.1).is_err());
        // Large logits do not overflow.
        let mut big = [0.0; 9];
        big[3] = 1e30;
        let probs = softmax(&big).unwrap();
        assert_eq!(probs[3], 1.0);
    }
}
