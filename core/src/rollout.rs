//! The prediction loop (method.md §6), generic over a backend.
//!
//! A backend provides two operations, one trait each: [`Encode`] (observation → `z_ctx`)
//! and [`Policy`] (one state → direction logits and magnitude). The native runtime
//! ([`crate::model::Runtime`]) implements both; so can any other runtime (the tract
//! backend). The loop itself is the same code for all:
//!
//! 1. `z_ctx` from the encoder;
//! 2. goals `g_0..g_{P-1}` from the model's test-time guidance source, a [`Guide`] (an
//!    extrapolator or a fitted kinematic predictor; the model's manifest names it);
//! 3. `p_0` = the last observed coordinate;
//! 4. for `k = 0..P-1`: `(logits, m_k) = policy(z_ctx, p_k, g_k, step k of P)` (the step
//!    input `k / P`, or with the horizon `[k / P, (k + 1) / P, P / ν]`: [`crate::step_input`]),
//!    `π = softmax(logits)`, `p_{k+1} = clamp(p_k + m_k Σ_a π_a u_a, 0, 1)`; the
//!    prediction for frame `s+1+k` is `p_{k+1}`.
//!
//! ```
//! use sutureformer_core::extrapolate::Extrapolator;
//! use sutureformer_core::geometry::{FrameSize, Point};
//! use sutureformer_core::guide::Guide;
//! use sutureformer_core::rollout::{Policy, PolicyOutput, rollout};
//! use sutureformer_core::step_input::StepIndex;
//!
//! /// A policy that always moves right by 0.01.
//! struct Right;
//! impl Policy for Right {
//!     type Error = sutureformer_core::Error;
//!     fn step(&mut self, _: &[f32], _: Point, _: Point, _: StepIndex) -> Result<PolicyOutput, Self::Error> {
//!         let mut logits = [-100.0; 9];
//!         logits[2] = 100.0;
//!         Ok(PolicyOutput { logits, magnitude: 0.01 })
//!     }
//! }
//! let observed = [Point::new(0.5, 0.5)];
//! let (mut goals, mut path) = ([Point::default(); 3], [Point::default(); 3]);
//! let frame = FrameSize::new(101, 101)?;
//! let hold = Guide::Extrapolator(Extrapolator::Hold);
//! rollout(&mut Right, &[], &observed, &[true], frame, &hold, &mut goals, &mut path)?;
//! assert!((path[2].x - 0.53).abs() < 1e-6);
//! # Ok::<(), sutureformer_core::Error>(())
//! ```

use crate::Error;
use crate::geometry::{self, FrameSize, N_ACTIONS, Point};
use crate::guide::Guide;
use crate::step_input::StepIndex;

/// What one policy step returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyOutput {
    /// Direction logits in the action order of [`crate::geometry::ACTIONS`].
    pub logits: [f32; N_ACTIONS],
    /// Step length in normalised units (`sigmoid(·) δ_max`).
    pub magnitude: f32,
}

/// A backend's observation encoder.
pub trait Encode {
    /// The backend's error; core errors (bad inputs) convert into it.
    type Error: From<Error>;

    /// Length of `z_ctx`.
    fn z_len(&self) -> usize;

    /// `z_ctx` of `T = coords.len()` observed frames `images` (`[T, 4, S, S]` CHW `f32`)
    /// at normalised coordinates `coords`, written to `z_ctx` ([`z_len`](Self::z_len)
    /// values).
    fn encode(
        &mut self,
        images: &[f32],
        coords: &[Point],
        z_ctx: &mut [f32],
    ) -> core::result::Result<(), Self::Error>;
}

/// A backend's policy: one step of the heads.
pub trait Policy {
    /// The backend's error; core errors (bad inputs) convert into it.
    type Error: From<Error>;

    /// Logits and magnitude for state `(z_ctx, pos, goal, step)`: the backend turns
    /// `step` into its model's step input ([`StepIndex::input`] of its width).
    fn step(
        &mut self,
        z_ctx: &[f32],
        pos: Point,
        goal: Point,
        step: StepIndex,
    ) -> core::result::Result<PolicyOutput, Self::Error>;
}

/// Rolls `policy` out from `z_ctx` (method.md §6 steps 2–4): `goals` receives the
/// guidance of `guide` and `positions` the predictions `p_1..p_P`, `P = positions.len()`
/// (= `goals.len()`). `observed` are the observation's normalised coordinates in time
/// order, `is_keyframe` their keyframe flags (read by kinematic guidance); `frame` is the
/// clip's frame size (for the circle extrapolator).
#[allow(clippy::too_many_arguments)]
pub fn rollout<P: Policy + ?Sized>(
    policy: &mut P,
    z_ctx: &[f32],
    observed: &[Point],
    is_keyframe: &[bool],
    frame: FrameSize,
    guide: &Guide<'_>,
    goals: &mut [Point],
    positions: &mut [Point],
) -> core::result::Result<(), P::Error> {
    guide.goals(observed, is_keyframe, frame, goals)?;
    // `goals` has checked that `observed` is non-empty and finite;
    // `rollout_with_goals` checks that `goals` and `positions` have one length.
    rollout_with_goals(
        policy,
        z_ctx,
        observed[observed.len() - 1],
        goals,
        positions,
    )
}

/// The rollout loop of method.md §6 with the guidance points given: from `start` (the
/// last observed coordinate), step `k` goes toward `goals[k]` with step ratio
/// `k / n_pred`; `positions[k]` is `p_{k+1}`. [`rollout`] calls it with an
/// extrapolator's goals; a caller evaluating another guidance (the true future points, a
/// learned extrapolator) passes its own.
pub fn rollout_with_goals<P: Policy + ?Sized>(
    policy: &mut P,
    z_ctx: &[f32],
    start: Point,
    goals: &[Point],
    positions: &mut [Point],
) -> core::result::Result<(), P::Error> {
    let n = positions.len();
    if goals.len() != n {
        return Err(Error::LengthMismatch {
            what: "goals vs positions",
            expected: n,
            found: goals.len(),
        }
        .into());
    }
    if !start.is_finite() {
        return Err(Error::NonFinite {
            what: "rollout start",
            index: 0,
        }
        .into());
    }
    if let Some(index) = goals.iter().position(|g| !g.is_finite()) {
        return Err(Error::NonFinite {
            what: "guidance point",
            index,
        }
        .into());
    }
    let mut p = start;
    for (k, (out, &goal)) in positions.iter_mut().zip(goals.iter()).enumerate() {
        let step = policy.step(z_ctx, p, goal, StepIndex::new(k, n)?)?;
        let probs = geometry::softmax(&step.logits)?;
        p = geometry::step(p, &probs, step.magnitude)?;
        *out = p;
    }
    Ok(())
}

/// The whole prediction (method.md §6): encodes the observation (`images`, `observed`
/// as for [`Encode::encode`]) into `z_ctx` ([`Encode::z_len`] values), then
/// [`rollout`]s.
#[allow(clippy::too_many_arguments)]
pub fn predict<B>(
    backend: &mut B,
    images: &[f32],
    observed: &[Point],
    is_keyframe: &[bool],
    frame: FrameSize,
    guide: &Guide<'_>,
    z_ctx: &mut [f32],
    goals: &mut [Point],
    positions: &mut [Point],
) -> core::result::Result<(), <B as Policy>::Error>
where
    B: Encode<Error = <B as Policy>::Error> + Policy + ?Sized,
{
    backend.encode(images, observed, z_ctx)?;
    rollout(
        backend,
        z_ctx,
        observed,
        is_keyframe,
        frame,
        guide,
        goals,
        positions,
    )
}
