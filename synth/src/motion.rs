//! Needle geometry and the phased motion of one stitch.

use crate::math::{V3, add, lerp3, min_jerk, scale, sub};
use core::f64::consts::TAU;

/// A curved needle: an arc of the circle `c + R (cos θ e1 + sin θ e2)` (world pixels,
/// third coordinate = height above the tissue). The needle spans `[θ_tip - arc, θ_tip]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Needle {
    pub c: V3,
    pub e1: V3,
    pub e2: V3,
    pub radius: f64,
    pub arc: f64,
    /// Tip angle at which the tip touches the entry point.
    pub theta_entry: f64,
    /// Tip angle at which the tip reaches the exit point.
    pub theta_exit: f64,
    /// Grip position, fraction of the arc from the tip.
    pub grip: f64,
    /// Wire radius in world pixels.
    pub wire: f64,
}

impl Needle {
    /// The needle point at angle `theta` when the needle is displaced by `delta`.
    pub(crate) fn point(&self, delta: V3, theta: f64) -> V3 {
        let (s, c) = (libm::sin(theta), libm::cos(theta));
        add(
            add(self.c, delta),
            add(
                scale(self.e1, self.radius * c),
                scale(self.e2, self.radius * s),
            ),
        )
    }
}

/// Hand tremor: two sinusoids per axis (x, y, needle angle).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tremor {
    pub amp: [f64; 3],
    /// Cycles per frame.
    pub freq: [f64; 2],
    pub phase: [[f64; 2]; 3],
}

impl Tremor {
    fn at(&self, t: f64) -> [f64; 3] {
        let mut out = [0.0; 3];
        for (k, o) in out.iter_mut().enumerate() {
            let a = libm::sin(TAU * self.freq[0] * t + self.phase[k][0]);
            let b = libm::sin(TAU * self.freq[1] * t + self.phase[k][1]);
            *o = self.amp[k] * (0.7 * a + 0.3 * b);
        }
        out
    }
}

/// The phases of one stitch, in frame time.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Motion {
    /// End of the approach: the tip touches the entry point.
    pub t_entry: f64,
    /// Start of the rotation (after the entry pause).
    pub t_rot0: f64,
    /// End of the rotation.
    pub t_rot1: f64,
    /// Start of the pull-through (after the exit pause).
    pub t_pull0: f64,
    /// Last frame.
    pub t_end: f64,
    /// Needle displacement at frame 0, and the approach curve's control point.
    pub delta0: V3,
    pub ctrl: V3,
    /// Tip angle at frame 0 is `theta_entry - gamma0`.
    pub gamma0: f64,
    /// Tip angle at the end of the rotation.
    pub theta_end: f64,
    /// Extra rotation of the needle during the pull-through, and the tip's displacement
    /// over it (along the grasper's axis, and up).
    pub beta: f64,
    pub pull: V3,
    /// The tremor-free tip at the end of the rotation, where the pull starts.
    pub tip0: V3,
    /// Speed modulation of the approach, rotation and pull profiles.
    pub warp: [f64; 3],
    pub tremor: Tremor,
}

/// Monotone easing: minimum jerk of a warped clock (`|warp| < 1` keeps it monotone).
pub(crate) fn profile(tau: f64, warp: f64) -> f64 {
    let tau = tau.clamp(0.0, 1.0);
    min_jerk(tau + warp * libm::sin(TAU * tau) / TAU)
}

/// The `tau` in `[0, 1]` where `profile(tau, warp) = target` (bisection).
pub(crate) fn invert_profile(target: f64, warp: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if profile(mid, warp) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

impl Motion {
    /// Needle displacement and tip angle at frame time `t`.
    pub(crate) fn pose(&self, t: f64, needle: &Needle) -> (V3, f64) {
        let (delta, theta) = if t < self.t_entry {
            let s = profile(t / self.t_entry, self.warp[0]);
            let a = lerp3(self.delta0, self.ctrl, s);
            let b = lerp3(self.ctrl, [0.0; 3], s);
            (lerp3(a, b, s), needle.theta_entry - self.gamma0 * (1.0 - s))
        } else if t < self.t_rot0 {
            ([0.0; 3], needle.theta_entry)
        } else if t < self.t_rot1 {
            let s = profile(
                (t - self.t_rot0) / (self.t_rot1 - self.t_rot0),
                self.warp[1],
            );
            (
                [0.0; 3],
                needle.theta_entry + (self.theta_end - needle.theta_entry) * s,
            )
        } else if t < self.t_pull0 {
            ([0.0; 3], self.theta_end)
        } else {
            let d = self.t_end - self.t_pull0;
            let s = if d > 0.0 {
                profile((t - self.t_pull0) / d, self.warp[2])
            } else {
                1.0
            };
            // the grasper holds the tip and pulls it along its axis; the needle's body
            // turns by `beta` behind it
            let theta = self.theta_end + self.beta * s;
            let target = add(self.tip0, scale(self.pull, s));
            (sub(target, needle.point([0.0; 3], theta)), theta)
        };
        let tr = self.tremor.at(t);
        let mut theta = theta + tr[2];
        if t < self.t_rot0 {
            // before the bite the tip rests on the tissue at most: it cannot dip in
            theta = theta.min(needle.theta_entry);
        }
        (add(delta, [tr[0], tr[1], 0.0]), theta)
    }

    /// Frame time at which the (tremor-free) rotation brings the tip to angle `theta`.
    pub(crate) fn rotation_time(&self, needle: &Needle, theta: f64) -> f64 {
        let span = self.theta_end - needle.theta_entry;
        let target = if span > 0.0 {
            ((theta - needle.theta_entry) / span).clamp(0.0, 1.0)
        } else {
            1.0
        };
        self.t_rot0 + (self.t_rot1 - self.t_rot0) * invert_profile(target, self.warp[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_is_monotone_and_invertible() {
        for &w in &[-0.9, -0.3, 0.0, 0.5, 0.9] {
            let mut prev = -1.0;
            for i in 0..=200 {
                let p = profile(i as f64 / 200.0, w);
                assert!(p >= prev);
                prev = p;
            }
            for &target in &[0.1, 0.5, 0.77] {
                let tau = invert_profile(target, w);
                assert!((profile(tau, w) - target).abs() < 1e-9);
            }
        }
    }
}
