//! Expert transitions and rewards for offline training (method.md §8), computed here so
//! that the training-tensor writer and the runtime share one implementation.
//!
//! For transition `k` from the current point `p_k` to the target `p*_k`: the expert action
//! and magnitude come from [`discretize`]; the quantised expert position is
//! `p~ = clamp(p_k + m* u_a)` and `d = |p~ - p*_k|`; the reward is
//! `r = r_time + w r_prox + r_term` with `r_prox = r_max (1 - d/d_th)` when `d < d_th`,
//! else `r_neg min(d/d_cap, 1)`; `w = 1` on keyframes, else `0.5 + 0.5 c`;
//! `r_term = R_T exp(-d/σ_T)` on the last step only, which is also the only `done` step.

use crate::geometry::{ACTIONS, Point, discretize};
use crate::split::Setting;
use crate::{Error, Result};

/// The reward constants of one setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardParams {
    /// Per-step time penalty, `r_time`.
    pub time: f32,
    /// Proximity threshold `d_th` (normalised units).
    pub d_th: f32,
    /// Distance at which the negative proximity reward saturates, `d_cap`.
    pub d_cap: f32,
    /// Proximity reward at zero distance, `r_max`.
    pub r_max: f32,
    /// Saturated negative proximity reward, `r_neg`.
    pub r_neg: f32,
    /// Terminal reward scale, `R_T`.
    pub terminal: f32,
    /// Terminal reward length scale, `σ_T`.
    pub sigma_terminal: f32,
}

impl RewardParams {
    /// The constants of a setting: kf6 `d_th 0.02, R_T 1.0, σ_T 0.03`; kf3 `d_th 0.04,
    /// R_T 3.0, σ_T 0.02`; both `r_time -0.01, d_cap 0.1, r_max 0.5, r_neg -0.25`.
    pub const fn for_setting(setting: Setting) -> Self {
        let (d_th, terminal, sigma_terminal) = match setting {
            Setting::Kf6 => (0.02, 1.0, 0.03),
            Setting::Kf3 => (0.04, 3.0, 0.02),
        };
        Self {
            time: -0.01,
            d_th,
            d_cap: 0.1,
            r_max: 0.5,
            r_neg: -0.25,
            terminal,
            sigma_terminal,
        }
    }
}

/// One expert transition with its reward.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Transition {
    /// Expert action, an index into [`ACTIONS`].
    pub action: u8,
    /// Expert magnitude `m* = |p*_k - p_k|`.
    pub magnitude: f32,
    /// Quantised expert position `p~`.
    pub quantized: Point,
    /// `d = |p~ - p*_k|`.
    pub distance: f32,
    /// The reward `r`.
    pub reward: f32,
    /// Whether this is the last (terminal) step.
    pub done: bool,
}

/// The transition from `current` to `target`; `is_keyframe` and `confidence` describe the
/// target frame, `last` marks the final step of the trajectory.
pub fn transition(
    current: Point,
    target: Point,
    is_keyframe: bool,
    confidence: f32,
    last: bool,
    params: &RewardParams,
) -> Result<Transition> {
    if !current.is_finite() || !target.is_finite() {
        return Err(Error::NonFinite {
            what: "transition points",
            index: 0,
        });
    }
    if !(0.0..=1.0).contains(&confidence) {
        return Err(Error::OutOfRange {
            what: "confidence",
            index: 0,
            value: f64::from(confidence),
        });
    }
    let expert = discretize(target - current)?;
    let u = ACTIONS[expert.action];
    let quantized = Point::new(
        current.x + expert.magnitude * u.x,
        current.y + expert.magnitude * u.y,
    )
    .clamp_unit();
    let distance = (quantized - target).norm();
    let proximity = if distance < params.d_th {
        params.r_max * (1.0 - distance / params.d_th)
    } else {
        params.r_neg * (distance / params.d_cap).min(1.0)
    };
    let weight = if is_keyframe {
        1.0
    } else {
        0.5 + 0.5 * confidence
    };
    let terminal = if last {
        params.terminal * libm::expf(-distance / params.sigma_terminal)
    } else {
        0.0
    };
    Ok(Transition {
        action: expert.action as u8,
        magnitude: expert.magnitude,
        quantized,
        distance,
        reward: params.time + weight * proximity + terminal,
        done: last,
    })
}

/// The expert transitions of one trajectory under teacher forcing: step `k` goes from
/// `p_k` (the last observed point for `k = 0`, else target `k-1`) to `targets[k]`.
///
/// `targets`, `confidence`, `is_keyframe` and `out` are aligned per predicted frame and
/// must all have the same, non-zero length.
pub fn expert_transitions(
    last_observed: Point,
    targets: &[Point],
    confidence: &[f32],
    is_keyframe: &[bool],
    setting: Setting,
    out: &mut [Transition],
) -> Result<()> {
    let n = targets.len();
    if n == 0 {
        return Err(Error::TooFew {
            what: "predicted frames",
            needed: 1,
            found: 0,
        });
    }
    for (what, len) in [
        ("confidence vs targets", confidence.len()),
        ("keyframe flags vs targets", is_keyframe.len()),
        ("transitions vs targets", out.len()),
    ] {
        if len != n {
            return Err(Error::LengthMismatch {
                what,
                expected: n,
                found: len,
            });
        }
    }
    let params = RewardParams::for_setting(setting);
    let mut current = last_observed;
    for k in 0..n {
        out[k] = transition(
            current,
            targets[k],
            is_keyframe[k],
            confidence[k],
            k + 1 == n,
            &params,
        )
        .map_err(|e| match e {
            Error::NonFinite { what, .. } => Error::NonFinite { what, index: k },
            Error::OutOfRange { what, value, .. } => Error::OutOfRange {
                what,
                index: k,
                value,
            },
            other => other,
        })?;
        current = targets[k];
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 5e-6
    }

    #[test]
    fn exact_step_on_a_keyframe() {
        // Δ = (2^-6, 0): right, m = 2^-6, p~ = target, d = 0, r_prox = r_max.
        let p6 = RewardParams::for_setting(Setting::Kf6);
        let (c, t) = (Point::new(0.5, 0.5), Point::new(0.515625, 0.5));
        let tr = transition(c, t, true, 1.0, false, &p6).unwrap();
        assert_eq!((tr.action, tr.magnitude, tr.distance), (2, 0.015625, 0.0));
        assert!(close(tr.reward, -0.01 + 0.5));
        assert!(!tr.done);
        let last = transition(c, t, true, 1.0, true, &p6).unwrap();
        assert!(close(last.reward, -0.01 + 0.5 + 1.0));
        let p3 = RewardParams::for_setting(Setting::Kf3);
        let last3 = transition(c, t, true, 1.0, true, &p3).unwrap();
        assert!(close(last3.reward, -0.01 + 0.5 + 3.0));
    }

    #[test]
    fn quantisation_error_on_an_interpolated_frame() {
        // Δ = (0.03, 0.04): SE (cos 0.98995 beats down 0.8), m = 0.05,
        // p~ = 0.5 + 0.05/√2 = 0.5353553 per axis, d = |(0.0053553, -0.0046447)| = 0.0070889.
        // Confidence 0.7 -> w = 0.85.
        let (c, t) = (Point::new(0.5, 0.5), Point::new(0.53, 0.54));
        let p6 = RewardParams::for_setting(Setting::Kf6);
        let tr = transition(c, t, false, 0.7, false, &p6).unwrap();
        assert_eq!(tr.action, 3);
        assert!(close(tr.magnitude, 0.05));
        assert!(close(tr.quantized.x, 0.535_355_3) && close(tr.quantized.y, 0.535_355_3));
        assert!(close(tr.distance, 0.007_088_9));
        // kf6: r_prox = 0.5 (1 - 0.0070889/0.02) = 0.3227775; r = -0.01 + 0.85 r_prox.
        assert!(close(tr.reward, 0.264_361), "{}", tr.reward);
        // Last step: + exp(-0.0070889/0.03) = 0.789546.
        let last = transition(c, t, false, 0.7, true, &p6).unwrap();
        assert!(close(last.reward, 1.053_907), "{}", last.reward);
        // kf3: r_prox = 0.5 (1 - 0.0070889/0.04) = 0.4113888; last adds 3 exp(-0.35445).
        let p3 = RewardParams::for_setting(Setting::Kf3);
        let tr3 = transition(c, t, false, 0.7, true, &p3).unwrap();
        assert!(
            close(tr3.reward, -0.01 + 0.85 * 0.411_388_8 + 2.104_688),
            "{}",
            tr3.reward
        );
    }

    #[test]
    fn far_from_the_target_saturates_negative() {
        // Δ = (0.3, 0.1): right, m = 0.3162278, p~ = (0.5162278, 0.2),
        // d = |(0.0162278, -0.1)| = 0.1013082 >= d_cap -> r_prox = r_neg.
        let (c, t) = (Point::new(0.2, 0.2), Point::new(0.5, 0.3));
        let p6 = RewardParams::for_setting(Setting::Kf6);
        let tr = transition(c, t, true, 1.0, false, &p6).unwrap();
        assert_eq!(tr.action, 2);
        assert!(close(tr.distance, 0.101_308_2));
        assert!(close(tr.reward, -0.01 - 0.25));
        // Between d_th and d_cap the penalty is linear in d: a step 20° off "right"
        // (Δ = (0.1, 0.0364)) quantises with d ≈ 2 m sin(10°) ≈ 0.037.
        let params = p6;
        let c = Point::new(0.5, 0.5);
        let t = Point::new(0.6, 0.536_397);
        let tr = transition(c, t, true, 1.0, false, &params).unwrap();
        assert_eq!(tr.action, 2);
        let want = -0.01 - 0.25 * (tr.distance / 0.1).min(1.0);
        assert!(tr.distance > 0.02 && tr.distance < 0.1);
        assert!(close(tr.reward, want));
    }

    #[test]
    fn idle_step() {
        let p = Point::new(0.3, 0.3);
        let tr = transition(
            p,
            p,
            false,
            0.45,
            false,
            &RewardParams::for_setting(Setting::Kf6),
        )
        .unwrap();
        assert_eq!(tr.action, 8);
        assert_eq!(tr.distance, 0.0);
        // w = 0.5 + 0.5 * 0.45 = 0.725.
        assert!(close(tr.reward, -0.01 + 0.725 * 0.5));
    }

    #[test]
    fn trajectory_teacher_forcing_and_done() {
        let targets = [
            Point::new(0.515625, 0.5),
            Point::new(0.53125, 0.5),
            Point::new(0.53125, 0.515625),
        ];
        let mut out = [Transition::default(); 3];
        expert_transitions(
            Point::new(0.5, 0.5),
            &targets,
            &[1.0, 0.9, 1.0],
            &[true, false, true],
            Setting::Kf6,
            &mut out,
        )
        .unwrap();
        let actions: [u8; 3] = core::array::from_fn(|i| out[i].action);
        assert_eq!(actions, [2, 2, 4]);
        let done: [bool; 3] = core::array::from_fn(|i| out[i].done);
        assert_eq!(done, [false, false, true]);
        assert!(close(out[2].reward, -0.01 + 0.5 + 1.0));
        let bad = expert_transitions(
            Point::new(0.5, 0.5),
            &targets,
            &[1.0, 1.5, 1.0],
            &[true, false, true],
            Setting::Kf6,
            &mut out,
        );
        assert!(matches!(bad, Err(Error::OutOfRange { index: 1, .. })));
        let short = expert_transitions(
            Point::new(0.5, 0.5),
            &targets,
            &[1.0],
            &[true; 3],
            Setting::Kf6,
            &mut out,
        );
        assert!(matches!(short, Err(Error::LengthMismatch { .. })));
    }
}
