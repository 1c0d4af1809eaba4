//! Core's native runtime against the golden bundles of `tests/golden/` (PyTorch outputs of
//! seeded random-weight models), and a hash of every native output on the golden inputs
//! against `tests/golden/native-hash.txt`.
//!
//! ```
//! use sutureformer_golden::native::{BUNDLES, committed_hash};
//! assert!(BUNDLES.iter().all(|b| committed_hash(b.name).is_some()));
//! ```

use crate::{Result, fnv1a};
use core::fmt::Write as _;
use safetensors::{Dtype, SafeTensors};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::model::{Model, Runtime, Stream};
use sutureformer_core::observe::{self, GuidanceMode, Track};
use sutureformer_core::rollout::rollout;

/// One golden folder, compiled in.
pub struct Bundle {
    /// The folder's name.
    pub name: &'static str,
    manifest: &'static str,
    weights: &'static [u8],
    inputs: &'static [u8],
    outputs: &'static [u8],
}

macro_rules! bundle {
    ($name:literal) => {
        Bundle {
            name: $name,
            manifest: include_str!(concat!("../golden/", $name, "/model.json")),
            weights: include_bytes!(concat!("../golden/", $name, "/weights.safetensors")),
            inputs: include_bytes!(concat!("../golden/", $name, "/inputs.safetensors")),
            outputs: include_bytes!(concat!("../golden/", $name, "/outputs.safetensors")),
        }
    };
}

/// The golden folders (models/train/sutureformer_train/golden.py, `GOLDEN`).
pub const BUNDLES: [Bundle; 6] = [
    bundle!("teacher-window"),
    bundle!("teacher-causal"),
    bundle!("student-window"),
    bundle!("student-causal"),
    bundle!("student-causal-s3"),
    bundle!("student-window-circle"),
];

/// `tests/golden/native-hash.txt`: lines `<folder> <16 hex digits>`, `#` comments.
pub const HASHES: &str = include_str!("../golden/native-hash.txt");

/// The committed hash of folder `name` in [`HASHES`].
pub fn committed_hash(name: &str) -> Option<u64> {
    HASHES
        .lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| match l.split_whitespace().collect::<Vec<_>>()[..] {
            [n, h] if n == name => u64::from_str_radix(h, 16).ok(),
            _ => None,
        })
}

/// Sequences per golden input batch.
const B: usize = 2;
/// Frames per golden sequence (padded ones included).
const T: usize = 5;
/// Rows of the golden policy batch.
const P: usize = 3;

/// What the runtime needs from `model.json`.
struct Manifest {
    delta_max: f32,
    mode: GuidanceMode,
    extrapolator: Extrapolator,
    crop: usize,
    obs_stride: usize,
}

fn manifest(text: &str) -> Result<Manifest> {
    let v: serde_json::Value = serde_json::from_str(text)?;
    let num = |k: &str| {
        v[k].as_f64()
            .ok_or_else(|| format!("model.json: `{k}` is not a number"))
    };
    let text = |k: &str| {
        v[k].as_str()
            .ok_or_else(|| format!("model.json: `{k}` is not a string"))
    };
    Ok(Manifest {
        delta_max: num("delta_max")? as f32,
        mode: text("guidance_mode")?.parse()?,
        extrapolator: text("extrapolator")?.parse()?,
        crop: num("crop_size")? as usize,
        obs_stride: num("obs_stride")? as usize,
    })
}

/// The native model of a golden folder, configured from its manifest as a bundle loader
/// does (`δ_max`, crop, guidance mode, observation stride).
fn model<'a>(b: &'a Bundle, m: &Manifest) -> Result<Model<'a>> {
    Ok(Model::from_safetensors(b.weights, m.delta_max)?
        .with_crop(m.crop)?
        .with_guidance(m.mode)?
        .with_obs_stride(m.obs_stride)?)
}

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

fn points(v: &[f32]) -> Vec<Point> {
    v.chunks_exact(2).map(|p| Point::new(p[0], p[1])).collect()
}

fn flat(p: &[Point]) -> impl Iterator<Item = f32> + '_ {
    p.iter().flat_map(|p| [p.x, p.y])
}

/// The golden inputs of one folder.
struct Inputs {
    /// `[B, T, 4, S, S]` bytes.
    crops: Vec<u8>,
    /// `[B, T, 2]`.
    coords: Vec<f32>,
    /// `[B, T, 2]`.
    obs_px: Vec<i64>,
    /// `[B, T]`.
    obs_conf: Vec<f32>,
    /// `[B]`, each `1..=T`.
    n_obs: Vec<usize>,
    frame: FrameSize,
    n_pred: usize,
    /// `[P, D]`.
    policy_z: Vec<f32>,
    policy_pos: Vec<Point>,
    policy_goal: Vec<Point>,
    policy_ratio: Vec<f32>,
}

fn inputs(bytes: &[u8], crop: usize, d: usize) -> Result<Inputs> {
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
        coords: f32s(&st, "coords", B * T * 2)?,
        obs_px: i64s(&st, "obs_px", Dtype::I32, B * T * 2)?,
        obs_conf: f32s(&st, "obs_conf", B * T)?,
        n_obs,
        frame: FrameSize::new(u32::try_from(fs[0])?, u32::try_from(fs[1])?)?,
        n_pred: usize::try_from(n_pred)?,
        policy_z: f32s(&st, "policy_z_ctx", P * d)?,
        policy_pos: points(&f32s(&st, "policy_pos", P * 2)?),
        policy_goal: points(&f32s(&st, "policy_goal", P * 2)?),
        policy_ratio: f32s(&st, "policy_step_ratio", P)?,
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
    /// FNV-1a 64 over the bit patterns (little-endian) of every output, in field order.
    pub fn hash(&self) -> u64 {
        let parts = [
            &self.cnn_features,
            &self.z_frames,
            &self.z_ctx,
            &self.logits,
            &self.magnitude,
            &self.rollout_guidance,
            &self.rollout_positions,
        ];
        fnv1a(
            parts
                .into_iter()
                .flatten()
                .flat_map(|v| v.to_bits().to_le_bytes()),
        )
    }
}

/// Runs the native runtime on one folder: per-frame features, the per-frame outputs (the
/// `z_ctx` of the observation ending at each frame: streamed for `causal` models, checked
/// bit-equal to `encode` of that prefix; `encode` of each prefix for `window` models, which
/// do not stream), `encode` of the whole observation, the policy batch and the rollout.
pub fn run_bundle(b: &Bundle) -> Result<Native> {
    let m = manifest(b.manifest)?;
    let model = model(b, &m)?;
    let (d, f) = (model.d_model(), model.architecture().cnn_feat);
    let fl = model.frame_len();
    let inp = inputs(b.inputs, m.crop, d)?;
    let mut scratch = vec![0.0f32; model.scratch_len(T)];
    let mut memory = vec![0.0f32; model.stream_len(T)];
    let mut out = Native {
        cnn_features: vec![0.0; B * T * f],
        z_frames: vec![0.0; B * T * d],
        z_ctx: vec![0.0; B * d],
        ..Native::default()
    };
    let images: Vec<f32> = inp.crops.iter().map(|&v| f32::from(v) / 255.0).collect();
    if images.len() != B * T * fl {
        return Err(format!(
            "crops: {} values, the model needs {}",
            images.len(),
            B * T * fl
        )
        .into());
    }
    let causal = m.mode == GuidanceMode::Causal;
    for s in 0..B {
        let n = inp.n_obs[s];
        let frames = &images[s * T * fl..][..T * fl];
        let coords = points(&inp.coords[s * T * 2..][..n * 2]);
        for t in 0..T {
            let dst = &mut out.cnn_features[(s * T + t) * f..][..f];
            model.frame_features(&frames[t * fl..][..fl], &mut scratch, dst)?;
        }
        let mut stream = if causal {
            Some(Stream::new(&model, T, &mut memory)?)
        } else {
            None
        };
        let mut z = vec![0.0f32; d];
        for t in 0..n {
            model.encode(&frames[..(t + 1) * fl], &coords[..=t], &mut scratch, &mut z)?;
            if let Some(stream) = stream.as_mut() {
                stream.push(&frames[t * fl..][..fl], coords[t])?;
                let lost = || format!("{}: stream lost frame {t}", b.name);
                let same = |a: &[f32], b: &[f32]| {
                    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
                };
                if !same(stream.z_ctx().ok_or_else(lost)?, &z) {
                    return Err(format!(
                        "{} sample {s} frame {t}: streamed z_ctx differs from encode",
                        b.name
                    )
                    .into());
                }
                let feat = &out.cnn_features[(s * T + t) * f..][..f];
                if !same(stream.features(t).ok_or_else(lost)?, feat) {
                    return Err(format!(
                        "{} sample {s} frame {t}: streamed CNN feature differs",
                        b.name
                    )
                    .into());
                }
            }
            out.z_frames[(s * T + t) * d..][..d].copy_from_slice(&z);
        }
        out.z_ctx[s * d..][..d].copy_from_slice(&z);
    }
    for i in 0..P {
        let r = model.step(
            &inp.policy_z[i * d..][..d],
            inp.policy_pos[i],
            inp.policy_goal[i],
            inp.policy_ratio[i],
            &mut scratch,
        )?;
        out.logits.extend_from_slice(&r.logits);
        out.magnitude.push(r.magnitude);
    }
    let mut rt = Runtime::new(&model, &mut scratch);
    let mut goals = vec![Point::default(); inp.n_pred];
    let mut positions = vec![Point::default(); inp.n_pred];
    for s in 0..B {
        let n = inp.n_obs[s];
        let observed = points(&inp.coords[s * T * 2..][..n * 2]);
        let z = &out.z_ctx[s * d..][..d];
        rollout(
            &mut rt,
            z,
            &observed,
            inp.frame,
            m.extrapolator,
            &mut goals,
            &mut positions,
        )?;
        out.rollout_guidance.extend(flat(&goals));
        out.rollout_positions.extend(flat(&positions));
    }
    Ok(out)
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
    let m = manifest(b.manifest)?;
    let (d, f) = (got.z_ctx.len() / B, got.cnn_features.len() / (B * T));
    let inp = inputs(b.inputs, m.crop, d)?;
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
    let m = manifest(b.manifest)?;
    let d = model(b, &m)?.d_model();
    let inp = inputs(b.inputs, m.crop, d)?;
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
