//! Core's native runtime against the golden bundles of `tests/golden/` (PyTorch outputs of
//! seeded random-weight models), and a hash of every native output on the golden inputs
//! against `tests/golden/native-hash.txt`.
//!
//! ```
//! use sutureformer_golden::native::{BUNDLES, committed_hash};
//! assert!(BUNDLES.iter().all(|b| committed_hash(b.name).is_some()));
//! ```

use crate::Result;
use core::fmt::Write as _;
use safetensors::{Dtype, SafeTensors};
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::observe::{self, Track};

use crate::run::{self, manifest};
pub use crate::run::{B, BUNDLES, Bundle, HASHES, P, T, committed_hash};

/// The data of tensor `name`, checked to be `dtype` with `len` elements.
fn tensor<'a>(st: &SafeTensors<'a>, name: &str, dtype: Dtype, len: usize) -> Result<&'a [u8]> {
    let t = st.tensor(name)?;
    if t.dtype() != dtype || t.shape().iter().product::<usize>() != len {
        return Err(format!(
            "{name}: {:?} {:?}, expected {dtype:?} with {len} elements",
            t.dtype(),
            t.shape()
        )
        .into());
    }
    Ok(t.data())
}

fn f32s(st: &SafeTensors<'_>, name: &str, len: usize) -> Result<Vec<f32>> {
    let data = tensor(st, name, Dtype::F32, len)?;
    Ok(data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

fn i64s(st: &SafeTensors<'_>, name: &str, dtype: Dtype, len: usize) -> Result<Vec<i64>> {
    let data = tensor(st, name, dtype, len)?;
    Ok(match dtype {
        Dtype::I32 => data
            .chunks_exact(4)
            .map(|b| i64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            .collect(),
        _ => data
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect(),
    })
}

/// The golden inputs of one folder that the checks below use ([`run`] reads the rest).
struct Inputs {
    /// `[B, T, 4, S, S]` bytes.
    crops: Vec<u8>,
    /// `[B, T, 2]`.
    obs_px: Vec<i64>,
    /// `[B, T]`.
    obs_conf: Vec<f32>,
    /// `[B]`, each `1..=T`.
    n_obs: Vec<usize>,
    frame: FrameSize,
    n_pred: usize,
}

fn inputs(bytes: &[u8], crop: usize) -> Result<Inputs> {
    let st = SafeTensors::deserialize(bytes)?;
    let fs = i64s(&st, "frame_size", Dtype::I64, 2)?;
    let n_obs = i64s(&st, "n_obs", Dtype::I64, B)?
        .into_iter()
        .map(|n| {
            usize::try_from(n)
                .ok()
                .filter(|n| (1..=T).contains(n))
                .ok_or_else(|| format!("n_obs {n} is not in 1..={T}"))
        })
        .collect::<core::result::Result<_, _>>()?;
    let n_pred = i64s(&st, "n_pred", Dtype::I64, 1)?[0];
    Ok(Inputs {
        crops: tensor(&st, "crops", Dtype::U8, B * T * 4 * crop * crop)?.to_vec(),
        obs_px: i64s(&st, "obs_px", Dtype::I32, B * T * 2)?,
        obs_conf: f32s(&st, "obs_conf", B * T)?,
        n_obs,
        frame: FrameSize::new(u32::try_from(fs[0])?, u32::try_from(fs[1])?)?,
        n_pred: usize::try_from(n_pred)?,
    })
}

/// Every native output on one folder's golden inputs, laid out like PyTorch's.
#[derive(Debug, Default)]
pub struct Native {
    /// `[B, T, F]`: every frame, padded ones included.
    pub cnn_features: Vec<f32>,
    /// `[B, T, D]`, valid frames only (padded rows stay 0).
    pub z_frames: Vec<f32>,
    /// `[B, D]`.
    pub z_ctx: Vec<f32>,
    /// `[P, 9]`: the policy batch.
    pub logits: Vec<f32>,
    /// `[P]`.
    pub magnitude: Vec<f32>,
    /// `[B, n_pred, 2]`.
    pub rollout_guidance: Vec<f32>,
    /// `[B, n_pred, 2]`.
    pub rollout_positions: Vec<f32>,
}

impl Native {
    /// FNV-1a 64 over the bit patterns (little-endian) of every output, in field order
    /// ([`run::hash`]).
    pub fn hash(&self) -> u64 {
        run::hash([
            &self.cnn_features,
            &self.z_frames,
            &self.z_ctx,
            &self.logits,
            &self.magnitude,
            &self.rollout_guidance,
            &self.rollout_positions,
        ])
    }
}

/// Runs the native runtime on one folder ([`run::run`]): per-frame features, the per-frame
/// outputs (the `z_ctx` of the observation ending at each frame: streamed for `causal`
/// models, checked bit-equal to `encode` of that prefix; `encode` of each prefix for
/// `window` models, which do not stream), `encode` of the whole observation, the policy
/// batch and the rollout.
pub fn run_bundle(b: &Bundle) -> Result<Native> {
    let mut work = vec![0.0f32; run::work_len(b)?];
    let (o, _) = run::run(b, &mut work, &mut || 0)?;
    Ok(Native {
        cnn_features: o.cnn_features.to_vec(),
        z_frames: o.z_frames.to_vec(),
        z_ctx: o.z_ctx.to_vec(),
        logits: o.logits.to_vec(),
        magnitude: o.magnitude.to_vec(),
        rollout_guidance: o.rollout_guidance.to_vec(),
        rollout_positions: o.rollout_positions.to_vec(),
    })
}

/// The hash of every native output on `b`'s golden inputs ([`Native::hash`] of
/// [`run_bundle`]).
pub fn native_hash(b: &Bundle) -> Result<u64> {
    Ok(run_bundle(b)?.hash())
}

/// `max|got - want| / max|want|` over the elements that `keep` selects.
fn max_rel(got: &[f32], want: &[f32], keep: impl Fn(usize) -> bool) -> f64 {
    let (mut abs, mut scale) = (0.0f64, 0.0f64);
    for i in (0..got.len()).filter(|&i| keep(i)) {
        abs = abs.max((f64::from(got[i]) - f64::from(want[i])).abs());
        scale = scale.max(f64::from(want[i]).abs());
    }
    abs / scale
}

/// `max |got - want| · scale(i)` over all elements.
fn max_abs(got: &[f32], want: &[f32], scale: impl Fn(usize) -> f64) -> f64 {
    let mut err = 0.0f64;
    for (i, (a, w)) in got.iter().zip(want).enumerate() {
        err = err.max((f64::from(*a) - f64::from(*w)).abs() * scale(i));
    }
    err
}

/// Checks `got` (from [`run_bundle`]) against PyTorch's outputs for `b`: the encoder and
/// policy outputs within `max_rel < 1e-4`, the extrapolated goals within 1e-6 and the
/// rollout within 0.01 px. Returns one report line per quantity.
pub fn check_parity(b: &Bundle, got: &Native) -> Result<String> {
    let m = manifest(b)?;
    let (d, f) = (got.z_ctx.len() / B, got.cnn_features.len() / (B * T));
    let inp = inputs(b.inputs, m.crop)?;
    let st = SafeTensors::deserialize(b.outputs)?;
    let np = inp.n_pred;
    let (sx, sy) = inp.frame.scale();
    let want = |what: &str, got: &[f32], len: usize| -> Result<Vec<f32>> {
        if got.len() != len {
            return Err(format!("{}: {what} has {} values, want {len}", b.name, got.len()).into());
        }
        f32s(&st, what, len)
    };
    // Padded frames have no Transformer output: `z_frames` is compared on valid ones.
    let valid = |i: usize| (i / d) % T < inp.n_obs[i / d / T];
    let encoder_and_policy = [
        ("cnn_features", &got.cnn_features, B * T * f, false),
        ("z_frames", &got.z_frames, B * T * d, true),
        ("z_ctx", &got.z_ctx, B * d, false),
        ("logits", &got.logits, P * 9, false),
        ("magnitude", &got.magnitude, P, false),
    ];
    // (quantity, measure, error, tolerance)
    let mut measured = Vec::new();
    for (what, got, len, valid_only) in encoder_and_policy {
        let err = max_rel(got, &want(what, got, len)?, |i| !valid_only || valid(i));
        measured.push((what, "max_rel", err, 1e-4));
    }
    // The extrapolated goals: f64 least squares here and in numpy, then f32.
    let goals = &got.rollout_guidance;
    let want_g = want("rollout_guidance", goals, B * np * 2)?;
    let err = max_abs(goals, &want_g, |_| 1.0);
    measured.push(("rollout_guidance", "max_abs", err, 1e-6));
    let positions = &got.rollout_positions;
    let want_p = want("rollout_positions", positions, B * np * 2)?;
    let err = max_abs(positions, &want_p, |i| if i % 2 == 0 { sx } else { sy });
    measured.push(("rollout_positions", "max px", err, 0.01));
    let mut report = String::new();
    let mut failed = Vec::new();
    for (what, measure, err, tol) in measured {
        writeln!(report, "{}: {what} {measure} {err:.3e}", b.name)?;
        if err.is_nan() || err >= tol {
            failed.push(format!("{what} {measure} {err:e} (tolerance {tol:e})"));
        }
    }
    if failed.is_empty() {
        Ok(report)
    } else {
        Err(format!("{}: {}\n{report}", b.name, failed.join(", ")).into())
    }
}

/// Rebuilds the guidance channel of every observed golden frame of `b` from its tip
/// pixels and confidences, in the folder's guidance mode, and checks it equals the
/// committed bytes exactly (both [`observe::guidance_u8`] and, bit for bit,
/// [`observe::guidance`]).
pub fn check_guidance(b: &Bundle) -> Result<()> {
    let m = manifest(b)?;
    let inp = inputs(b.inputs, m.crop)?;
    let s = m.crop;
    let plane = s * s;
    let mut g8 = vec![0u8; plane];
    let mut g = vec![0.0f32; plane];
    for smp in 0..B {
        let n = inp.n_obs[smp];
        let pts: Vec<(i64, i64)> = inp.obs_px[smp * T * 2..][..n * 2]
            .chunks_exact(2)
            .map(|p| (p[0], p[1]))
            .collect();
        let track = Track {
            points: &pts,
            confidence: &inp.obs_conf[smp * T..][..n],
        };
        for t in 0..n {
            let want = &inp.crops[((smp * T + t) * 4 + 3) * plane..][..plane];
            observe::guidance_u8(track, t, m.mode, s, &mut g8)?;
            if g8 != want {
                return Err(
                    format!("{} sample {smp} frame {t}: guidance bytes differ", b.name).into(),
                );
            }
            observe::guidance(track, t, m.mode, s, &mut g)?;
            if g.iter()
                .zip(want)
                .any(|(a, &w)| a.to_bits() != (f32::from(w) / 255.0).to_bits())
            {
                return Err(
                    format!("{} sample {smp} frame {t}: f32 guidance differs", b.name).into(),
                );
            }
        }
    }
    Ok(())
}
