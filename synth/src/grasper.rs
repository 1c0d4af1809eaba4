//! The assistant's grasper (the surgeon's other hand): it steadies the tissue beside the
//! entry point, moves over the wound to wait at the exit point with open jaws, takes the
//! tip as it emerges and pulls the needle out along its own axis.
//!
//! Its axis is drawn per clip, independently of the needle's path, so where the needle
//! goes after the exit is shown by the grasper (visible next to the tip while the tip
//! approaches the entry and while it is under the tissue), not by the path so far.

use crate::math::{V3, lerp3, min_jerk};

/// The grasper of one clip (world pixels; third coordinate = height above the tissue).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Grasper {
    /// Ground-plane unit direction of the axis, toward the port: it retracts (and pulls
    /// the needle) along it.
    pub axis: [f64; 2],
    /// 3-D unit direction of the shaft from the jaws toward the port.
    pub dir: V3,
    /// Jaw tips while steadying the tissue beside the entry point.
    pub steady: V3,
    /// Jaw tips while waiting at the exit point.
    pub wait: V3,
    /// The move from `steady` to `wait` (frame times).
    pub t_move0: f64,
    pub t_move1: f64,
    /// Start of the reach from `wait` to the tip; the jaws close on it at the pull's start.
    pub t_reach: f64,
    /// Start of the pull (the grasper holds the tip from here on).
    pub t_pull: f64,
    /// Where the jaws take the tip (the tremor-free tip at the pull's start).
    pub grasp: V3,
    /// Height of the arc over the wound during the move.
    pub hop: f64,
    /// Jaw length, jaw radii at the tip and at the joint, shaft radius.
    pub jaw_len: f64,
    pub jaw_r0: f64,
    pub jaw_r1: f64,
    pub shaft_r: f64,
}

/// Half-opening of open jaws, as the sine of the angle each jaw makes with the axis.
const OPEN: f64 = 0.2;

impl Grasper {
    /// Jaw tips (the point between them) and the opening (0 closed .. 1 open) at frame
    /// time `t`, given the needle tip `tip` at `t` (used once the grasper holds it).
    pub(crate) fn at(&self, t: f64, tip: V3) -> (V3, f64) {
        if t < self.t_move0 {
            (self.steady, 0.0)
        } else if t < self.t_move1 {
            let s = min_jerk((t - self.t_move0) / (self.t_move1 - self.t_move0));
            let mut p = lerp3(self.steady, self.wait, s);
            p[2] += self.hop * 4.0 * s * (1.0 - s);
            (p, (4.0 * s).min(1.0))
        } else if t < self.t_reach {
            (self.wait, 1.0)
        } else if t < self.t_pull {
            let s = min_jerk((t - self.t_reach) / (self.t_pull - self.t_reach));
            (lerp3(self.wait, self.grasp, s), 1.0 - s)
        } else {
            (tip, 0.0)
        }
    }

    /// The two jaws (tip, joint) for jaw tips `p` and opening `open`: each jaw leaves the
    /// joint on the axis and ends beside `p`, across the axis on the ground.
    pub(crate) fn jaws(&self, p: V3, open: f64) -> [(V3, V3); 2] {
        let joint = [
            p[0] + self.dir[0] * self.jaw_len,
            p[1] + self.dir[1] * self.jaw_len,
            p[2] + self.dir[2] * self.jaw_len,
        ];
        let w = OPEN * open * self.jaw_len + 0.35 * self.jaw_r0;
        let across = [-self.axis[1] * w, self.axis[0] * w];
        [
            ([p[0] + across[0], p[1] + across[1], p[2]], joint),
            ([p[0] - across[0], p[1] - across[1], p[2]], joint),
        ]
    }

    /// A point `d` along the shaft from the jaw tips `p`.
    pub(crate) fn along(&self, p: V3, d: f64) -> V3 {
        [
            p[0] + self.dir[0] * d,
            p[1] + self.dir[1] * d,
            p[2] + self.dir[2] * d,
        ]
    }
}
