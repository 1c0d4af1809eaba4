//! Test-time guidance: extrapolating the observed path into goal points `g_0..g_{P-1}`
//! (method.md §7). `g_k` lies `k+1` frames after the last observation.
//!
//! - [`Extrapolator::Quadratic`] (the reference behaviour and the default): the last
//!   `L = min(10, n)` points at local times `0..L-1`; a least-squares `a t² + b t + c` per
//!   axis when `L >= 5`, constant velocity `(last - first)/(L-1)` when `2 <= L <= 4`, the
//!   last point when `L < 2`.
//! - [`Extrapolator::Hold`]: the last point.
//! - [`Extrapolator::ConstantVelocity`]: the last displacement (last minus previous point)
//!   repeated every frame; the last point when only one is observed.
//! - [`Extrapolator::Circle`]: an algebraic (Kåsa) least-squares circle through the last
//!   `min(10, n)` points, fitted in pixel space (normalised space would squash circles
//!   into ellipses on non-square frames), continued from the last point's angle at the
//!   points' mean angular speed on the fitted radius. Falls back to the quadratic when
//!   fewer than 3 points are observed or the points are near-collinear: their largest
//!   deviation from the line through the first point and the point farthest from it is
//!   below `max(1 px, 2 % of that distance)`.
//!
//! Every goal is clamped into `[0, 1]²`. Least squares are solved by nalgebra's QR in
//! `f64` on fixed-size matrices (no allocation).
//!
//! ```
//! use sutureformer_core::extrapolate::Extrapolator;
//! use sutureformer_core::geometry::{FrameSize, Point};
//! let observed = [Point::new(0.1, 0.5), Point::new(0.2, 0.5)];
//! let mut goals = [Point::default(); 2];
//! Extrapolator::Quadratic.extrapolate(&observed, FrameSize::new(11, 11)?, &mut goals)?;
//! assert!((goals[1].x - 0.4).abs() < 1e-6);
//! # Ok::<(), sutureformer_core::Error>(())
//! ```

use core::fmt;
use core::str::FromStr;

use nalgebra::{SMatrix, Vector3};

use crate::geometry::{FrameSize, PixelPoint, Point};
use crate::{Error, Result};

/// How many of the last observed points the quadratic and circle fits use.
pub const HISTORY: usize = 10;
/// The fewest points for which the quadratic fit is used (below: linear or hold).
pub const QUADRATIC_MIN_POINTS: usize = 5;
/// The fewest points for which a circle is fitted (below: the quadratic).
pub const CIRCLE_MIN_POINTS: usize = 3;
/// Absolute collinearity tolerance of the circle fit, in pixels.
pub const CIRCLE_MIN_SAGITTA_PX: f64 = 1.0;
/// Relative collinearity tolerance of the circle fit (fraction of the points' extent).
pub const CIRCLE_MIN_SAGITTA_RATIO: f64 = 0.02;

/// A test-time guidance method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Extrapolator {
    /// Least-squares quadratic over the last 10 points (the reference behaviour).
    #[default]
    Quadratic,
    /// The last observed point, held.
    Hold,
    /// The last displacement, repeated.
    ConstantVelocity,
    /// A least-squares circle, continued at the mean angular speed.
    Circle,
}

impl Extrapolator {
    /// Every extrapolator, in the order tables list them.
    pub const ALL: [Extrapolator; 4] = [
        Extrapolator::Hold,
        Extrapolator::ConstantVelocity,
        Extrapolator::Quadratic,
        Extrapolator::Circle,
    ];

    /// The name used on the command line and in model manifests.
    pub const fn name(self) -> &'static str {
        match self {
            Extrapolator::Quadratic => "quadratic",
            Extrapolator::Hold => "hold",
            Extrapolator::ConstantVelocity => "constant-velocity",
            Extrapolator::Circle => "circle",
        }
    }

    /// Writes `out.len()` goal points extrapolated from `observed` (normalised, in time
    /// order, at least one). `frame` is the clip's frame size (the circle fit works in
    /// pixels).
    pub fn extrapolate(
        self,
        observed: &[Point],
        frame: FrameSize,
        out: &mut [Point],
    ) -> Result<()> {
        if observed.is_empty() {
            return Err(Error::TooFew {
                what: "observed points",
                needed: 1,
                found: 0,
            });
        }
        if let Some(index) = observed.iter().position(|p| !p.is_finite()) {
            return Err(Error::NonFinite {
                what: "observed points",
                index,
            });
        }
        match self {
            Extrapolator::Quadratic => quadratic(observed, out),
            Extrapolator::Hold => hold(observed, out),
            Extrapolator::ConstantVelocity => constant_velocity(observed, out),
            Extrapolator::Circle => {
                if !circle(observed, frame, out) {
                    quadratic(observed, out);
                }
            }
        }
        Ok(())
    }
}

impl fmt::Display for Extrapolator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Extrapolator {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Extrapolator::ALL
            .into_iter()
            .find(|e| e.name() == s)
            .ok_or(Error::UnknownName {
                what: "extrapolator (expected quadratic, hold, constant-velocity or circle)",
            })
    }
}

/// The last `min(HISTORY, n)` points.
fn history(observed: &[Point]) -> &[Point] {
    &observed[observed.len().saturating_sub(HISTORY)..]
}

fn last(observed: &[Point]) -> Point {
    observed[observed.len() - 1]
}

fn hold(observed: &[Point], out: &mut [Point]) {
    let p = last(observed).clamp_unit();
    out.fill(p);
}

/// `last + v (k+1)` for every goal, clamped, computed in f64.
fn linear(from: Point, vx: f64, vy: f64, out: &mut [Point]) {
    for (k, g) in out.iter_mut().enumerate() {
        let dt = (k + 1) as f64;
        *g = Point::new(
            (f64::from(from.x) + vx * dt) as f32,
            (f64::from(from.y) + vy * dt) as f32,
        )
        .clamp_unit();
    }
}

fn constant_velocity(observed: &[Point], out: &mut [Point]) {
    let n = observed.len();
    if n < 2 {
        return hold(observed, out);
    }
    let (a, b) = (observed[n - 2], observed[n - 1]);
    linear(
        b,
        f64::from(b.x) - f64::from(a.x),
        f64::from(b.y) - f64::from(a.y),
        out,
    );
}

fn quadratic(observed: &[Point], out: &mut [Point]) {
    let pts = history(observed);
    let l = pts.len();
    if l < 2 {
        return hold(observed, out);
    }
    let (first, end) = (pts[0], pts[l - 1]);
    let span = (l - 1) as f64;
    let vx = (f64::from(end.x) - f64::from(first.x)) / span;
    let vy = (f64::from(end.y) - f64::from(first.y)) / span;
    if l < QUADRATIC_MIN_POINTS {
        return linear(end, vx, vy, out);
    }
    let mut a = SMatrix::<f64, HISTORY, 3>::zeros();
    let mut b = SMatrix::<f64, HISTORY, 2>::zeros();
    for (i, p) in pts.iter().enumerate() {
        let t = i as f64;
        a[(i, 0)] = t * t;
        a[(i, 1)] = t;
        a[(i, 2)] = 1.0;
        b[(i, 0)] = f64::from(p.x);
        b[(i, 1)] = f64::from(p.y);
    }
    // Zero rows leave a least-squares solution unchanged, so one fixed-size QR serves
    // every L in 5..=10. With L >= 5 distinct times the system has full rank.
    let qr = a.qr();
    let Some(coef) = qr.r().solve_upper_triangular(&(qr.q().transpose() * b)) else {
        return linear(end, vx, vy, out);
    };
    for (k, g) in out.iter_mut().enumerate() {
        let t = span + (k + 1) as f64;
        let eval = |c: usize| coef[(0, c)] * t * t + coef[(1, c)] * t + coef[(2, c)];
        *g = Point::new(eval(0) as f32, eval(1) as f32).clamp_unit();
    }
}

/// Fits and continues a circle; returns false (leaving `out` untouched) when the points
/// do not determine one well.
fn circle(observed: &[Point], frame: FrameSize, out: &mut [Point]) -> bool {
    let norm_pts = history(observed);
    let l = norm_pts.len();
    if l < CIRCLE_MIN_POINTS {
        return false;
    }
    let mut px = [PixelPoint::default(); HISTORY];
    for (d, p) in px.iter_mut().zip(norm_pts) {
        *d = frame.to_pixels(*p);
    }
    let px = &px[..l];
    if is_near_collinear(px) {
        return false;
    }
    // Centre the points for conditioning, then solve x² + y² + D x + E y + F = 0.
    let (mut mx, mut my) = (0.0, 0.0);
    for p in px {
        mx += p.x;
        my += p.y;
    }
    mx /= l as f64;
    my /= l as f64;
    let mut a = SMatrix::<f64, HISTORY, 3>::zeros();
    let mut b = SMatrix::<f64, HISTORY, 1>::zeros();
    for (i, p) in px.iter().enumerate() {
        let (x, y) = (p.x - mx, p.y - my);
        a[(i, 0)] = x;
        a[(i, 1)] = y;
        a[(i, 2)] = 1.0;
        b[i] = -(x * x + y * y);
    }
    let qr = a.qr();
    let Some(coef): Option<Vector3<f64>> = qr.r().solve_upper_triangular(&(qr.q().transpose() * b))
    else {
        return false;
    };
    let (cx, cy) = (-coef[0] / 2.0, -coef[1] / 2.0);
    let r2 = cx * cx + cy * cy - coef[2];
    if !r2.is_finite() || r2 <= 0.0 {
        return false;
    }
    let r = libm::sqrt(r2);
    let angle = |p: &PixelPoint| libm::atan2(p.y - my - cy, p.x - mx - cx);
    let mut total = 0.0;
    for w in px.windows(2) {
        total += wrap_angle(angle(&w[1]) - angle(&w[0]));
    }
    let omega = total / (l - 1) as f64;
    let theta = angle(&px[l - 1]);
    for (k, g) in out.iter_mut().enumerate() {
        let th = theta + omega * (k + 1) as f64;
        let p = PixelPoint::new(mx + cx + r * libm::cos(th), my + cy + r * libm::sin(th));
        *g = frame.to_normalized(p).clamp_unit();
    }
    true
}

/// Whether the points lie within the collinearity tolerance of one line (see the module
/// documentation), including the case of points that barely move.
fn is_near_collinear(px: &[PixelPoint]) -> bool {
    let p0 = px[0];
    let mut far = p0;
    let mut extent = 0.0;
    for &p in px {
        let d = p.distance(p0);
        if d > extent {
            extent = d;
            far = p;
        }
    }
    // NaN extents (impossible for finite input) count as collinear too.
    if extent.is_nan() || extent <= 1e-9 {
        return true;
    }
    let (ux, uy) = ((far.x - p0.x) / extent, (far.y - p0.y) / extent);
    let mut dev: f64 = 0.0;
    for p in px {
        dev = dev.max(((p.x - p0.x) * uy - (p.y - p0.y) * ux).abs());
    }
    dev < CIRCLE_MIN_SAGITTA_PX.max(CIRCLE_MIN_SAGITTA_RATIO * extent)
}

/// An angle difference wrapped into `(-π, π]`.
fn wrap_angle(mut a: f64) -> f64 {
    use core::f64::consts::PI;
    while a > PI {
        a -= 2.0 * PI;
    }
    while a <= -PI {
        a += 2.0 * PI;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> FrameSize {
        FrameSize::new(1001, 1001).unwrap()
    }

    fn run(e: Extrapolator, obs: &[Point], p: usize) -> [Point; 16] {
        let mut out = [Point::default(); 16];
        e.extrapolate(obs, frame(), &mut out[..p]).unwrap();
        out
    }

    #[test]
    fn quadratic_on_an_exact_parabola() {
        // x(t) = 0.1 + 0.01 t, y(t) = 0.2 + 0.001 t², 12 points; the fit uses the last 10
        // (t = 2..11, local time 0..9) and continues t = 12, 13, 14.
        let obs: [Point; 12] = core::array::from_fn(|t| {
            let t = t as f32;
            Point::new(0.1 + 0.01 * t, 0.2 + 0.001 * t * t)
        });
        let out = run(Extrapolator::Quadratic, &obs, 3);
        for (k, g) in out[..3].iter().enumerate() {
            let t = (12 + k) as f32;
            assert!((g.x - (0.1 + 0.01 * t)).abs() < 1e-5, "x at {t}: {}", g.x);
            assert!(
                (g.y - (0.2 + 0.001 * t * t)).abs() < 1e-5,
                "y at {t}: {}",
                g.y
            );
        }
    }

    #[test]
    fn quadratic_short_histories() {
        // L in 2..=4: velocity (last - first)/(L-1).
        let obs = [
            Point::new(0.1, 0.1),
            Point::new(0.2, 0.1),
            Point::new(0.5, 0.1),
        ];
        let out = run(Extrapolator::Quadratic, &obs, 2);
        assert!((out[0].x - 0.7).abs() < 1e-6);
        assert!((out[1].x - 0.9).abs() < 1e-6);
        // L = 1: hold.
        let out = run(Extrapolator::Quadratic, &obs[..1], 3);
        assert!(out[..3].iter().all(|g| *g == obs[0]));
        // Clamped into [0, 1].
        let out = run(Extrapolator::Quadratic, &obs, 5);
        assert_eq!(out[4].x, 1.0);
    }

    #[test]
    fn hold_and_constant_velocity() {
        let obs = [
            Point::new(0.1, 0.9),
            Point::new(0.3, 0.8),
            Point::new(0.35, 0.7),
        ];
        let out = run(Extrapolator::Hold, &obs, 4);
        assert!(out[..4].iter().all(|g| *g == obs[2]));
        let out = run(Extrapolator::ConstantVelocity, &obs, 2);
        assert!((out[0].x - 0.4).abs() < 1e-6 && (out[0].y - 0.6).abs() < 1e-6);
        assert!((out[1].x - 0.45).abs() < 1e-6 && (out[1].y - 0.5).abs() < 1e-6);
        let out = run(Extrapolator::ConstantVelocity, &obs[..1], 1);
        assert_eq!(out[0], obs[0]);
    }

    #[test]
    fn circle_on_an_exact_arc() {
        // Radius 200 px around (500, 500), 8 points 3° apart from 0°; continues at 3° per
        // frame. The frame is 1001x1001, so normalised = pixel / 1000.
        let f = frame();
        let at = |deg: f64| {
            let th = deg.to_radians();
            f.to_normalized(PixelPoint::new(
                500.0 + 200.0 * libm::cos(th),
                500.0 + 200.0 * libm::sin(th),
            ))
        };
        let obs: [Point; 8] = core::array::from_fn(|i| at(3.0 * i as f64));
        let out = run(Extrapolator::Circle, &obs, 5);
        for (k, g) in out[..5].iter().enumerate() {
            let want = at(3.0 * (8 + k) as f64);
            let err = f.to_pixels(*g).distance(f.to_pixels(want));
            assert!(err < 0.01, "goal {k}: {err} px off the arc");
        }
        // The quadratic on the same points drifts off the arc.
        let quad = run(Extrapolator::Quadratic, &obs, 5);
        let q_err = f.to_pixels(quad[4]).distance(f.to_pixels(at(36.0)));
        assert!(q_err > 0.01);
    }

    #[test]
    fn circle_falls_back_on_collinear_points() {
        let obs: [Point; 6] = core::array::from_fn(|i| Point::new(0.1 + 0.02 * i as f32, 0.3));
        let circ = run(Extrapolator::Circle, &obs, 4);
        let quad = run(Extrapolator::Quadratic, &obs, 4);
        assert_eq!(circ, quad);
        // A stationary tip also falls back.
        let still = [Point::new(0.4, 0.4); 5];
        assert!(
            run(Extrapolator::Circle, &still, 3)[..3]
                .iter()
                .all(|g| *g == still[0])
        );
        // Fewer than 3 points.
        let two = &obs[..2];
        assert_eq!(
            run(Extrapolator::Circle, two, 2),
            run(Extrapolator::Quadratic, two, 2)
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut out = [Point::default(); 2];
        assert!(
            Extrapolator::Quadratic
                .extrapolate(&[], frame(), &mut out)
                .is_err()
        );
        let nan = [Point::new(0.1, 0.1), Point::new(f32::NAN, 0.2)];
        assert_eq!(
            Extrapolator::Circle.extrapolate(&nan, frame(), &mut out),
            Err(Error::NonFinite {
                what: "observed points",
                index: 1
            })
        );
        // P = 0 is fine.
        assert!(
            Extrapolator::Quadratic
                .extrapolate(&nan[..1], frame(), &mut [])
                .is_ok()
        );
    }

    #[test]
    fn names_round_trip() {
        for e in Extrapolator::ALL {
            assert_eq!(e.name().parse::<Extrapolator>(), Ok(e));
        }
        assert!("spline".parse::<Extrapolator>().is_err());
    }

    #[test]
    fn wrap_angle_range() {
        use core::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
    }
}
