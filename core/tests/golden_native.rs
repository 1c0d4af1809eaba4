//! The native runtime against the golden bundles of `tests/golden/` (PyTorch outputs of
//! seeded random-weight models), and a hash of every native output on the golden inputs
//! against `tests/golden/native-hash.txt`.
//!
//! Everything is read with `include_bytes!`, nothing with `std::fs`, so this file also
//! builds for wasm32: running it there (and on any other target) proves that the native
//! outputs are bit-identical across targets.

use safetensors::SafeTensors;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::model::{Model, Runtime, Stream};
use sutureformer_core::observe::{self, GuidanceMode, Track};
use sutureformer_core::rollout::rollout;

/// One golden folder.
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
            manifest: include_str!(concat!("../../tests/golden/", $name, "/model.json")),
            weights: include_bytes!(concat!(
                "../../tests/golden/",
                $name,
                "/weights.safetensors"
            )),
            inputs: include_bytes!(concat!("../../tests/golden/", $name, "/inputs.safetensors")),
            outputs: include_bytes!(concat!(
                "../../tests/golden/",
                $name,
                "/outputs.safetensors"
            )),
        }
    };
}

/// The four golden folders.
pub const BUNDLES: [Bundle; 4] = [
    bundle!("teacher-window"),
    bundle!("teacher-causal"),
    bundle!("student-window"),
    bundle!("student-causal"),
];

/// The committed hashes: lines `<folder> <16 hex digits>`.
const HASHES: &str = include_str!("../../tests/golden/native-hash.txt");

/// What the runtime needs from `model.json`.
struct Manifest {
    delta_max: f32,
    mode: GuidanceMode,
    extrapolator: Extrapolator,
    crop: usize,
}

fn manifest(text: &str) -> Manifest {
    let v: serde_json::Value = serde_json::from_str(text).unwrap();
    Manifest {
        delta_max: v["delta_max"].as_f64().unwrap() as f32,
        mode: v["guidance_mode"].as_str().unwrap().parse().unwrap(),
        extrapolator: v["extrapolator"].as_str().unwrap().parse().unwrap(),
        crop: v["crop_size"].as_u64().unwrap() as usize,
    }
}

fn f32s(st: &SafeTensors<'_>, name: &str) -> Vec<f32> {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), safetensors::Dtype::F32, "{name}");
    t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn i64s(st: &SafeTensors<'_>, name: &str) -> Vec<i64> {
    let t = st.tensor(name).unwrap();
    match t.dtype() {
        safetensors::Dtype::I64 => t
            .data()
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
            .collect(),
        safetensors::Dtype::I32 => t
            .data()
            .chunks_exact(4)
            .map(|b| i64::from(i32::from_le_bytes(b.try_into().unwrap())))
            .collect(),
        d => panic!("{name}: unexpected dtype {d:?}"),
    }
}

fn points(v: &[f32]) -> Vec<Point> {
    v.chunks_exact(2).map(|p| Point::new(p[0], p[1])).collect()
}

fn flat(p: &[Point]) -> Vec<f32> {
    p.iter().flat_map(|p| [p.x, p.y]).collect()
}

/// The golden inputs of one folder.
struct Inputs {
    /// `[2, 5, 4, S, S]` bytes.
    crops: Vec<u8>,
    coords: Vec<f32>,
    obs_px: Vec<i64>,
    obs_conf: Vec<f32>,
    n_obs: Vec<usize>,
    frame: FrameSize,
    n_pred: usize,
    policy_z: Vec<f32>,
    policy_pos: Vec<Point>,
    policy_goal: Vec<Point>,
    policy_ratio: Vec<f32>,
}

const B: usize = 2;
const T: usize = 5;

fn inputs(bytes: &[u8]) -> Inputs {
    let st = SafeTensors::deserialize(bytes).unwrap();
    let fs = i64s(&st, "frame_size");
    Inputs {
        crops: st.tensor("crops").unwrap().data().to_vec(),
        coords: f32s(&st, "coords"),
        obs_px: i64s(&st, "obs_px"),
        obs_conf: f32s(&st, "obs_conf"),
        n_obs: i64s(&st, "n_obs").iter().map(|&n| n as usize).collect(),
        frame: FrameSize::new(fs[0] as u32, fs[1] as u32).unwrap(),
        n_pred: i64s(&st, "n_pred")[0] as usize,
        policy_z: f32s(&st, "policy_z_ctx"),
        policy_pos: points(&f32s(&st, "policy_pos")),
        policy_goal: points(&f32s(&st, "policy_goal")),
        policy_ratio: f32s(&st, "policy_step_ratio"),
    }
}

/// Every native output on one folder's inputs.
#[derive(Default)]
struct Native {
    /// `[2, 5, F]`: every frame, padded ones included.
    cnn_features: Vec<f32>,
    /// `[2, 5, D]`, valid frames only (padded rows stay 0).
    z_frames: Vec<f32>,
    /// `[2, D]`.
    z_ctx: Vec<f32>,
    /// `[3, 9]` and `[3]`: the policy batch.
    logits: Vec<f32>,
    magnitude: Vec<f32>,
    /// `[2, P, 2]` each.
    rollout_guidance: Vec<f32>,
    rollout_positions: Vec<f32>,
}

impl Native {
    /// FNV-1a 64 over the bit patterns (little-endian) of every output, in field order.
    fn hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for part in [
            &self.cnn_features,
            &self.z_frames,
            &self.z_ctx,
            &self.logits,
            &self.magnitude,
            &self.rollout_guidance,
            &self.rollout_positions,
        ] {
            for v in part.iter() {
                for byte in v.to_bits().to_le_bytes() {
                    h ^= u64::from(byte);
                    h = h.wrapping_mul(0x0000_0100_0000_01b3);
                }
            }
        }
        h
    }
}

/// Runs the native runtime on one folder: per-frame features, the streamed per-frame
/// outputs, `encode` (checked bit-equal to the stream), the policy batch and the rollout.
fn run(b: &Bundle) -> Native {
    let m = manifest(b.manifest);
    let model = Model::from_safetensors(b.weights, m.delta_max)
        .unwrap()
        .with_crop(m.crop)
        .unwrap();
    let inp = inputs(b.inputs);
    let (d, f) = (model.d_model(), model.architecture().cnn_feat);
    let fl = model.frame_len();
    let mut scratch = vec![0.0f32; model.scratch_len(T)];
    let mut memory = vec![0.0f32; model.stream_len(T)];
    let mut out = Native {
        cnn_features: vec![0.0; B * T * f],
        z_frames: vec![0.0; B * T * d],
        z_ctx: vec![0.0; B * d],
        ..Native::default()
    };
    let images: Vec<f32> = inp.crops.iter().map(|&v| f32::from(v) / 255.0).collect();
    for s in 0..B {
        let n = inp.n_obs[s];
        let frames = &images[s * T * fl..][..T * fl];
        let coords = points(&inp.coords[s * T * 2..][..n * 2]);
        // Both modes use the causal attention mask, so the per-frame outputs of a full
        // sequence are those of its prefixes: the stream's outputs.
        let mut stream = Stream::new(&model, GuidanceMode::Causal, T, &mut memory).unwrap();
        for t in 0..n {
            stream.push(&frames[t * fl..][..fl], coords[t]).unwrap();
            out.cnn_features[(s * T + t) * f..][..f].copy_from_slice(stream.features(t).unwrap());
            out.z_frames[(s * T + t) * d..][..d].copy_from_slice(stream.output(t).unwrap());
        }
        for t in n..T {
            let dst = &mut out.cnn_features[(s * T + t) * f..][..f];
            model
                .frame_features(&frames[t * fl..][..fl], &mut scratch, dst)
                .unwrap();
        }
        let z = &mut out.z_ctx[s * d..][..d];
        model
            .encode(&frames[..n * fl], &coords, &mut scratch, z)
            .unwrap();
        let streamed = stream.z_ctx().unwrap();
        assert!(
            z.iter()
                .zip(streamed)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{}: streamed z_ctx differs from the full recompute",
            b.name
        );
    }
    for i in 0..inp.policy_pos.len() {
        let r = model
            .step(
                &inp.policy_z[i * d..][..d],
                inp.policy_pos[i],
                inp.policy_goal[i],
                inp.policy_ratio[i],
                &mut scratch,
            )
            .unwrap();
        out.logits.extend_from_slice(&r.logits);
        out.magnitude.push(r.magnitude);
    }
    let mut rt = Runtime::new(&model, &mut scratch);
    for s in 0..B {
        let n = inp.n_obs[s];
        let observed = points(&inp.coords[s * T * 2..][..n * 2]);
        let mut goals = vec![Point::default(); inp.n_pred];
        let mut positions = vec![Point::default(); inp.n_pred];
        let z = &out.z_ctx[s * d..][..d];
        rollout(
            &mut rt,
            z,
            &observed,
            inp.frame,
            m.extrapolator,
            &mut goals,
            &mut positions,
        )
        .unwrap();
        out.rollout_guidance.extend(flat(&goals));
        out.rollout_positions.extend(flat(&positions));
    }
    out
}

/// The hash of every native output on `b`'s golden inputs (needs no file system: the
/// wasm32 run of the cross-target check calls this).
pub fn native_hash(b: &Bundle) -> u64 {
    run(b).hash()
}

/// `max|got - want| / max|want|` over the selected elements.
fn max_rel(got: &[f32], want: &[f32], keep: impl Fn(usize) -> bool) -> f64 {
    assert_eq!(got.len(), want.len());
    let (mut abs, mut scale) = (0.0f64, 0.0f64);
    for i in (0..got.len()).filter(|&i| keep(i)) {
        abs = abs.max((f64::from(got[i]) - f64::from(want[i])).abs());
        scale = scale.max(f64::from(want[i]).abs());
    }
    abs / scale
}

#[test]
fn native_matches_pytorch_on_every_golden_bundle() {
    for b in &BUNDLES {
        let got = run(b);
        let st = SafeTensors::deserialize(b.outputs).unwrap();
        let inp = inputs(b.inputs);
        let arch_d = got.z_ctx.len() / B;
        let arch_f = got.cnn_features.len() / (B * T);
        let valid = |i: usize, w: usize| (i / w) % T < inp.n_obs[i / w / T];
        let checks = [
            (
                "cnn_features",
                max_rel(&got.cnn_features, &f32s(&st, "cnn_features"), |_| true),
            ),
            (
                "z_frames",
                max_rel(&got.z_frames, &f32s(&st, "z_frames"), |i| valid(i, arch_d)),
            ),
            ("z_ctx", max_rel(&got.z_ctx, &f32s(&st, "z_ctx"), |_| true)),
            (
                "logits",
                max_rel(&got.logits, &f32s(&st, "logits"), |_| true),
            ),
            (
                "magnitude",
                max_rel(&got.magnitude, &f32s(&st, "magnitude"), |_| true),
            ),
        ];
        let _ = arch_f;
        for (what, rel) in checks {
            println!("{}: {what} max_rel {rel:.3e}", b.name);
            assert!(rel < 1e-4, "{}: {what} max_rel {rel:e}", b.name);
        }
        // The extrapolated goals (f64 least squares here and in numpy, then f32).
        let want_g = f32s(&st, "rollout_guidance");
        let g_err = got
            .rollout_guidance
            .iter()
            .zip(&want_g)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        println!("{}: rollout_guidance max_abs {g_err:.3e}", b.name);
        assert!(g_err < 1e-6, "{}: guidance off by {g_err}", b.name);
        // The rollout within 0.01 px.
        let want_p = f32s(&st, "rollout_positions");
        let (sx, sy) = inp.frame.scale();
        let mut px_err = 0.0f64;
        for (i, (a, w)) in got.rollout_positions.iter().zip(&want_p).enumerate() {
            let s = if i % 2 == 0 { sx } else { sy };
            px_err = px_err.max(f64::from(a - w).abs() * s);
        }
        println!("{}: rollout_positions max {px_err:.3e} px", b.name);
        assert!(px_err < 0.01, "{}: rollout off by {px_err} px", b.name);
    }
}

#[test]
fn guidance_channel_is_rebuilt_exactly() {
    for b in &BUNDLES {
        let m = manifest(b.manifest);
        let inp = inputs(b.inputs);
        let s = m.crop;
        let plane = s * s;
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
            let mut g8 = vec![0u8; plane];
            let mut g = vec![0.0f32; plane];
            for t in 0..n {
                let want = &inp.crops[((smp * T + t) * 4 + 3) * plane..][..plane];
                observe::guidance_u8(track, t, m.mode, s, &mut g8).unwrap();
                assert_eq!(g8, want, "{} sample {smp} frame {t}", b.name);
                observe::guidance(track, t, m.mode, s, &mut g).unwrap();
                for (a, &w) in g.iter().zip(want) {
                    assert_eq!(a.to_bits(), (f32::from(w) / 255.0).to_bits());
                }
            }
        }
    }
}

#[test]
fn native_outputs_hash_to_the_committed_values() {
    let mut report = String::new();
    let mut ok = true;
    for b in &BUNDLES {
        let h = native_hash(b);
        let line = format!("{} {h:016x}", b.name);
        ok &= HASHES.lines().any(|l| l.trim() == line);
        report.push_str(&line);
        report.push('\n');
    }
    assert!(
        ok,
        "native output hashes differ from tests/golden/native-hash.txt:\n{report}"
    );
}
