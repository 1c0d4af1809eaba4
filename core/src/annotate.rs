//! Densifying sparse expert keyframes into per-frame labels (method.md §3).
//!
//! Two natural cubic splines `S_x(t)`, `S_y(t)` run through the keyframe coordinates as
//! functions of the frame index and are evaluated at every integer frame from the first to
//! the last keyframe (no extrapolation). Values are rounded half away from zero to integer
//! pixels and clamped into the frame. Keyframes get confidence 1.0; a frame `t` between
//! keyframes `t_a < t < t_b` gets `0.9 - 0.45 min(d/D, 1)` with `d = min(t - t_a, t_b - t)`
//! and `D = (t_b - t_a)/2`.
//!
//! [`densify`] works without `alloc`: the caller provides the scratch (see
//! [`scratch_len`]) and the output buffer (see [`dense_len`]).
//!
//! ```
//! use sutureformer_core::annotate::{densify, dense_len, scratch_len, Keyframe, Label};
//! use sutureformer_core::geometry::FrameSize;
//! let keys = [
//!     Keyframe { frame_index: 10, x: 100.0, y: 50.0 },
//!     Keyframe { frame_index: 14, x: 140.0, y: 90.0 },
//! ];
//! let mut scratch = [0.0; scratch_len(2)];
//! let mut out = [Label::default(); 5];
//! assert_eq!(dense_len(&keys)?, 5);
//! let n = densify(&keys, FrameSize::new(640, 480)?, &mut scratch, &mut out)?;
//! assert_eq!(n, 5);
//! assert_eq!((out[2].frame_index, out[2].x, out[2].y), (12, 120, 70));
//! assert_eq!(out[2].confidence, 0.45);
//! # Ok::<(), sutureformer_core::Error>(())
//! ```

use crate::geometry::FrameSize;
use crate::{Error, Result};

/// The most frames one densified trajectory may span (about 9.7 hours at 30 fps); longer
/// spans are reported as [`Error::CapacityExceeded`] instead of exhausting memory.
pub const MAX_DENSE_FRAMES: usize = 1 << 20;

/// Confidence of a keyframe.
pub const KEYFRAME_CONFIDENCE: f64 = 1.0;

/// An expert keyframe: a video frame index and the annotated tip pixel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Keyframe {
    /// Video frame number.
    pub frame_index: u32,
    /// Annotated column in pixels (may be fractional, e.g. a click).
    pub x: f64,
    /// Annotated row in pixels.
    pub y: f64,
}

/// One densified label: an integer tip pixel per video frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Label {
    /// Video frame number.
    pub frame_index: u32,
    /// Tip column, an integer pixel inside the frame.
    pub x: i64,
    /// Tip row, an integer pixel inside the frame.
    pub y: i64,
    /// Whether this frame is one of the keyframes.
    pub is_keyframe: bool,
    /// 1.0 on keyframes, 0.45..0.9 on interpolated frames.
    pub confidence: f64,
}

/// Length of the `f64` scratch [`densify`] needs for `n_keyframes` keyframes.
pub const fn scratch_len(n_keyframes: usize) -> usize {
    3 * n_keyframes
}

/// Validates keyframes (at least two, finite coordinates, strictly increasing frame
/// indices, a span of at most [`MAX_DENSE_FRAMES`]) and returns the number of dense labels
/// they produce: `last.frame_index - first.frame_index + 1`.
pub fn dense_len(keyframes: &[Keyframe]) -> Result<usize> {
    if keyframes.len() < 2 {
        return Err(Error::TooFew {
            what: "keyframes",
            needed: 2,
            found: keyframes.len(),
        });
    }
    for (i, k) in keyframes.iter().enumerate() {
        if !k.x.is_finite() || !k.y.is_finite() {
            return Err(Error::NonFinite {
                what: "keyframes",
                index: i,
            });
        }
        if i > 0 && k.frame_index <= keyframes[i - 1].frame_index {
            return Err(Error::NotIncreasing {
                what: "keyframes",
                index: i,
            });
        }
    }
    let span = (keyframes[keyframes.len() - 1].frame_index - keyframes[0].frame_index) as usize + 1;
    if span > MAX_DENSE_FRAMES {
        return Err(Error::CapacityExceeded {
            what: "dense frames",
            capacity: MAX_DENSE_FRAMES,
            requested: span,
        });
    }
    Ok(span)
}

/// Confidence of an interpolated frame `t` strictly between keyframes `t_a < t < t_b`:
/// `0.9 - 0.45 min(d/D, 1)`, `d = min(t - t_a, t_b - t)`, `D = (t_b - t_a)/2`.
pub fn interpolated_confidence(t: u32, t_a: u32, t_b: u32) -> f64 {
    let d = f64::from((t - t_a).min(t_b - t));
    let half = f64::from(t_b - t_a) / 2.0;
    0.9 - 0.45 * (d / half).min(1.0)
}

/// Densifies `keyframes` into `out[..n]` and returns `n` ([`dense_len`]).
///
/// `scratch` must hold at least [`scratch_len`]`(keyframes.len())` values and `out` at
/// least `n` labels. Keyframe coordinates outside the frame are allowed; every output
/// pixel is clamped into it.
pub fn densify(
    keyframes: &[Keyframe],
    frame: FrameSize,
    scratch: &mut [f64],
    out: &mut [Label],
) -> Result<usize> {
    let n_out = dense_len(keyframes)?;
    let n = keyframes.len();
    if scratch.len() < scratch_len(n) {
        return Err(Error::BufferTooSmall {
            what: "spline scratch",
            needed: scratch_len(n),
            available: scratch.len(),
        });
    }
    if out.len() < n_out {
        return Err(Error::BufferTooSmall {
            what: "dense labels",
            needed: n_out,
            available: out.len(),
        });
    }
    let (c, rest) = scratch.split_at_mut(n);
    let (mx, rest) = rest.split_at_mut(n);
    let my = &mut rest[..n];
    second_derivatives(keyframes, c, mx, my);

    let t0 = keyframes[0].frame_index;
    let mut seg = 0;
    for (offset, label) in out[..n_out].iter_mut().enumerate() {
        let t = t0 + offset as u32;
        while keyframes[seg + 1].frame_index < t {
            seg += 1;
        }
        let (a, b) = (&keyframes[seg], &keyframes[seg + 1]);
        let (is_keyframe, confidence, x, y) = if t == a.frame_index {
            (true, KEYFRAME_CONFIDENCE, a.x, a.y)
        } else if t == b.frame_index {
            (true, KEYFRAME_CONFIDENCE, b.x, b.y)
        } else {
            let x = eval_segment(
                a.frame_index,
                b.frame_index,
                a.x,
                b.x,
                mx[seg],
                mx[seg + 1],
                t,
            );
            let y = eval_segment(
                a.frame_index,
                b.frame_index,
                a.y,
                b.y,
                my[seg],
                my[seg + 1],
                t,
            );
            (
                false,
                interpolated_confidence(t, a.frame_index, b.frame_index),
                x,
                y,
            )
        };
        let (x, y) = frame.clamp_int(round_to_pixel(x), round_to_pixel(y));
        *label = Label {
            frame_index: t,
            x,
            y,
            is_keyframe,
            confidence,
        };
    }
    Ok(n_out)
}

/// [`densify`] into a new vector.
#[cfg(feature = "alloc")]
pub fn densify_vec(keyframes: &[Keyframe], frame: FrameSize) -> Result<alloc::vec::Vec<Label>> {
    let n_out = dense_len(keyframes)?;
    let mut scratch = alloc::vec![0.0; scratch_len(keyframes.len())];
    let mut out = alloc::vec![Label::default(); n_out];
    densify(keyframes, frame, &mut scratch, &mut out)?;
    Ok(out)
}

/// Rounds half away from zero (libm's `round`) and converts to an integer, saturating.
fn round_to_pixel(v: f64) -> i64 {
    libm::round(v) as i64
}

/// Second derivatives of the natural cubic splines through the keyframes (x and y share
/// the tridiagonal matrix): `M_0 = M_{n-1} = 0` and, for interior knots,
/// `h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1})` with
/// `s_i = (y_{i+1} - y_i) / h_i`, solved by the Thomas algorithm. `c` is working space.
fn second_derivatives(k: &[Keyframe], c: &mut [f64], mx: &mut [f64], my: &mut [f64]) {
    let n = k.len();
    let h = |i: usize| f64::from(k[i + 1].frame_index - k[i].frame_index);
    c[0] = 0.0;
    mx[0] = 0.0;
    my[0] = 0.0;
    for i in 1..n - 1 {
        let (h0, h1) = (h(i - 1), h(i));
        let rx = 6.0 * ((k[i + 1].x - k[i].x) / h1 - (k[i].x - k[i - 1].x) / h0);
        let ry = 6.0 * ((k[i + 1].y - k[i].y) / h1 - (k[i].y - k[i - 1].y) / h0);
        // Forward sweep; the sub-diagonal entry of row i is h0, the previous row's
        // normalised super-diagonal is c[i-1] (0 for the fixed M_0).
        let denom = 2.0 * (h0 + h1) - h0 * c[i - 1];
        c[i] = h1 / denom;
        mx[i] = (rx - h0 * mx[i - 1]) / denom;
        my[i] = (ry - h0 * my[i - 1]) / denom;
    }
    mx[n - 1] = 0.0;
    my[n - 1] = 0.0;
    for i in (1..n - 1).rev() {
        mx[i] -= c[i] * mx[i + 1];
        my[i] -= c[i] * my[i + 1];
    }
}

/// Evaluates one spline segment between knots `(ta, ya)` and `(tb, yb)` with second
/// derivatives `ma`, `mb` at frame `t`.
fn eval_segment(ta: u32, tb: u32, ya: f64, yb: f64, ma: f64, mb: f64, t: u32) -> f64 {
    let h = f64::from(tb - ta);
    let a = f64::from(tb - t) / h;
    let b = f64::from(t - ta) / h;
    a * ya + b * yb + ((a * a * a - a) * ma + (b * b * b - b) * mb) * (h * h) / 6.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kf(frame_index: u32, x: f64, y: f64) -> Keyframe {
        Keyframe { frame_index, x, y }
    }

    fn run(keys: &[Keyframe], w: u32, h: u32) -> ([Label; 64], usize) {
        let mut scratch = [0.0; 64];
        let mut out = [Label::default(); 64];
        let n = densify(keys, FrameSize::new(w, h).unwrap(), &mut scratch, &mut out).unwrap();
        (out, n)
    }

    #[test]
    fn hand_computed_three_knot_spline() {
        // Knots (0,0), (2,100), (4,0) with h = 2: 2 M0 + 8 M1 + 2 M2 = 6 (-50 - 50), so
        // M1 = -75. At t = 1: A = B = 1/2, S = 50 + (-3/8)(-75)(4)/6 = 68.75 -> 69.
        // At t = 3: symmetric, 69. The x spline is linear: 10, 15, 20, 25, 30.
        let keys = [kf(0, 10.0, 0.0), kf(2, 20.0, 100.0), kf(4, 30.0, 0.0)];
        let (out, n) = run(&keys, 200, 200);
        assert_eq!(n, 5);
        let xs: [i64; 5] = core::array::from_fn(|i| out[i].x);
        let ys: [i64; 5] = core::array::from_fn(|i| out[i].y);
        assert_eq!(xs, [10, 15, 20, 25, 30]);
        assert_eq!(ys, [0, 69, 100, 69, 0]);
        let kfs: [bool; 5] = core::array::from_fn(|i| out[i].is_keyframe);
        assert_eq!(kfs, [true, false, true, false, true]);
    }

    #[test]
    fn spline_through_samples_of_a_known_cubic() {
        // Samples of f(t) = 3 (t^3 - 6 t^2 + 9 t + 20) at t = 0, 2, 4, 6, 8. The natural
        // spline's second derivatives are solved here by Cramer's rule on the 3x3 system
        //   8 M1 + 2 M2 = r1,  2 M1 + 8 M2 + 2 M3 = r2,  2 M2 + 8 M3 = r3
        // (independent of the Thomas sweep in `densify`) and every frame is compared.
        let f = |t: f64| 3.0 * (t * t * t - 6.0 * t * t + 9.0 * t + 20.0);
        let keys: [Keyframe; 5] = core::array::from_fn(|i| {
            let t = (2 * i) as f64;
            kf(2 * i as u32, t, f(t))
        });
        let (out, n) = run(&keys, 1000, 1000);
        assert_eq!(n, 9);
        // Solve the same system by Cramer's rule (independent of the Thomas sweep).
        let y: [f64; 5] = core::array::from_fn(|i| f((2 * i) as f64));
        let s: [f64; 4] = core::array::from_fn(|i| (y[i + 1] - y[i]) / 2.0);
        let r = [
            6.0 * (s[1] - s[0]),
            6.0 * (s[2] - s[1]),
            6.0 * (s[3] - s[2]),
        ];
        let det3 = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let a = [[8.0, 2.0, 0.0], [2.0, 8.0, 2.0], [0.0, 2.0, 8.0]];
        let d = det3(a);
        let m: [f64; 3] = core::array::from_fn(|j| {
            let mut aj = a;
            for (row, rv) in aj.iter_mut().zip(r) {
                row[j] = rv;
            }
            det3(aj) / d
        });
        let m = [0.0, m[0], m[1], m[2], 0.0];
        for (i, label) in out[..n].iter().enumerate() {
            let t = i as f64;
            let seg = (i / 2).min(3);
            let (ta, tb) = (2.0 * seg as f64, 2.0 * seg as f64 + 2.0);
            let (aa, bb) = ((tb - t) / 2.0, (t - ta) / 2.0);
            let want = aa * y[seg]
                + bb * y[seg + 1]
                + ((aa * aa * aa - aa) * m[seg] + (bb * bb * bb - bb) * m[seg + 1]) * 4.0 / 6.0;
            assert_eq!(label.y, libm::round(want) as i64, "frame {i}");
            assert_eq!(label.x, i as i64);
            if i % 2 == 0 {
                assert_eq!(label.y as f64, f(t), "passes through keyframe {i}");
            }
        }
        // Where the cubic's second derivative is small the spline tracks it closely.
        assert!((out[3].y as f64 - f(3.0)).abs() <= 3.0);
    }

    #[test]
    fn confidence_formula() {
        // Keyframes at 0 and 10: D = 5.
        assert!((interpolated_confidence(1, 0, 10) - (0.9 - 0.45 * 0.2)).abs() < 1e-12);
        assert_eq!(interpolated_confidence(5, 0, 10), 0.45);
        assert!((interpolated_confidence(9, 0, 10) - 0.81).abs() < 1e-12);
        let keys = [kf(0, 0.0, 0.0), kf(10, 10.0, 10.0)];
        let (out, n) = run(&keys, 20, 20);
        assert_eq!(n, 11);
        assert_eq!(out[0].confidence, 1.0);
        assert_eq!(out[10].confidence, 1.0);
        assert_eq!(out[5].confidence, 0.45);
        for l in &out[1..10] {
            assert!((0.45..=0.9).contains(&l.confidence));
        }
    }

    #[test]
    fn rounding_is_half_away_from_zero_and_clamped() {
        // Linear from x = 0.5 (frame 0) to x = 2.5 (frame 2): 0.5 -> 1, 1.5 -> 2, 2.5 -> 3.
        let keys = [kf(0, 0.5, -4.0), kf(2, 2.5, 40.0)];
        let (out, _) = run(&keys, 10, 10);
        assert_eq!([out[0].x, out[1].x, out[2].x], [1, 2, 3]);
        // y is clamped into 0..=9.
        assert_eq!([out[0].y, out[1].y, out[2].y], [0, 9, 9]);
    }

    #[test]
    fn frame_indices_start_at_the_first_keyframe() {
        let keys = [kf(100, 1.0, 1.0), kf(103, 4.0, 1.0)];
        let (out, n) = run(&keys, 10, 10);
        assert_eq!(n, 4);
        let idx: [u32; 4] = core::array::from_fn(|i| out[i].frame_index);
        assert_eq!(idx, [100, 101, 102, 103]);
    }

    #[test]
    fn invalid_inputs_are_errors() {
        let f = FrameSize::new(10, 10).unwrap();
        let mut scratch = [0.0; 64];
        let mut out = [Label::default(); 64];
        let one = [kf(0, 1.0, 1.0)];
        assert!(matches!(
            densify(&one, f, &mut scratch, &mut out),
            Err(Error::TooFew { .. })
        ));
        let same = [kf(3, 1.0, 1.0), kf(3, 2.0, 2.0)];
        assert_eq!(
            densify(&same, f, &mut scratch, &mut out),
            Err(Error::NotIncreasing {
                what: "keyframes",
                index: 1
            })
        );
        let nan = [kf(0, 1.0, 1.0), kf(3, f64::NAN, 2.0)];
        assert!(matches!(
            densify(&nan, f, &mut scratch, &mut out),
            Err(Error::NonFinite { index: 1, .. })
        ));
        let long = [kf(0, 1.0, 1.0), kf(100, 2.0, 2.0)];
        assert!(matches!(
            densify(&long, f, &mut scratch, &mut out),
            Err(Error::BufferTooSmall { needed: 101, .. })
        ));
        assert!(matches!(
            densify(&long, f, &mut scratch[..2], &mut out),
            Err(Error::BufferTooSmall { needed: 6, .. })
        ));
        let huge = [kf(0, 1.0, 1.0), kf(u32::MAX, 2.0, 2.0)];
        assert!(matches!(
            dense_len(&huge),
            Err(Error::CapacityExceeded { .. })
        ));
    }
}
