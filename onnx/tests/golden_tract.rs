//! tract vs PyTorch on the golden bundles (tests/golden/; crop, guidance and
//! observation stride from each `model.json`): encoder output, policy logits and
//! magnitude within 1e-4 relative, and a full rollout through core's loop (goals within
//! 1e-6, positions within 0.01 px). A bundle guided by `kinematic` is rolled out with its
//! `kinematic.safetensors` and the golden inputs' keyframe flags (`is_keyframe`).

use std::path::{Path, PathBuf};

use safetensors::SafeTensors;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::guide::{Guide, KINEMATIC};
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::rollout::{Encode, rollout};
use sutureformer_onnx::OnnxBackend;

/// Every folder of tests/golden that holds a bundle.
fn bundles() -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden");
    let mut names: Vec<String> = std::fs::read_dir(&root)
        .unwrap()
        .filter_map(|e| {
            let e = e.unwrap();
            e.path()
                .join("model.json")
                .exists()
                .then(|| e.file_name().to_string_lossy().into_owned())
        })
        .collect();
    names.sort();
    assert!(names.len() >= 7, "golden bundles missing: {names:?}");
    names
}

/// What the backend needs from a golden folder's `model.json`.
struct Manifest {
    crop: usize,
    /// `None`: kinematic guidance (`kinematic.safetensors`).
    extrapolator: Option<Extrapolator>,
    obs_stride: usize,
}

fn manifest(dir: &Path) -> Manifest {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("model.json")).unwrap()).unwrap();
    let name = v["extrapolator"].as_str().unwrap();
    Manifest {
        crop: v["crop_size"].as_u64().unwrap() as usize,
        extrapolator: (name != KINEMATIC).then(|| name.parse().unwrap()),
        obs_stride: v["obs_stride"].as_u64().unwrap() as usize,
    }
}

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/golden")
        .join(name)
}

fn f32s(st: &SafeTensors, name: &str) -> Vec<f32> {
    st.tensor(name)
        .unwrap()
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn i64s(st: &SafeTensors, name: &str) -> Vec<i64> {
    st.tensor(name)
        .unwrap()
        .data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// `max|got - want| / max|want|`.
fn rel(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    let err = got
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    let scale = want.iter().map(|b| b.abs()).fold(0.0, f32::max);
    err / scale
}

#[test]
fn tract_matches_pytorch_on_every_golden_bundle() {
    for name in bundles() {
        let dir = golden(&name);
        let m = manifest(&dir);
        let mut backend =
            OnnxBackend::from_files(&dir.join("encoder.onnx"), &dir.join("policy.onnx"), m.crop)
                .unwrap()
                .with_obs_stride(m.obs_stride)
                .unwrap();
        let ib = std::fs::read(dir.join("inputs.safetensors")).unwrap();
        let ob = std::fs::read(dir.join("outputs.safetensors")).unwrap();
        let (inputs, outputs) = (
            SafeTensors::deserialize(&ib).unwrap(),
            SafeTensors::deserialize(&ob).unwrap(),
        );
        let crops = inputs.tensor("crops").unwrap();
        let (b, t) = (crops.shape()[0], crops.shape()[1]);
        let images: Vec<f32> = crops.data().iter().map(|&v| f32::from(v) / 255.0).collect();
        let coords = f32s(&inputs, "coords");
        let n_obs = i64s(&inputs, "n_obs");
        let fl = 4 * m.crop * m.crop;
        let d = backend.z_len();

        // Each sample's observed frames through the backend (which masks the frames its
        // observation stride drops).
        let mut z = vec![0.0f32; b * d];
        for s in 0..b {
            let n = n_obs[s] as usize;
            let observed: Vec<Point> = (0..n)
                .map(|i| Point::new(coords[(s * t + i) * 2], coords[(s * t + i) * 2 + 1]))
                .collect();
            let frames = &images[s * t * fl..][..n * fl];
            backend
                .encode(frames, &observed, &mut z[s * d..][..d])
                .unwrap();
        }
        let want_z = f32s(&outputs, "z_ctx");
        let r = rel(&z, &want_z);
        assert!(r < 1e-4, "{name}: z_ctx rel {r}");

        let (logits, magnitude) = backend
            .policy_batch(
                &f32s(&inputs, "policy_z_ctx"),
                &f32s(&inputs, "policy_pos"),
                &f32s(&inputs, "policy_goal"),
                &f32s(&inputs, "policy_step_ratio"),
            )
            .unwrap();
        let (rl, rm) = (
            rel(&logits, &f32s(&outputs, "logits")),
            rel(&magnitude, &f32s(&outputs, "magnitude")),
        );
        assert!(
            rl < 1e-4 && rm < 1e-4,
            "{name}: logits rel {rl}, magnitude rel {rm}"
        );

        // Full rollout through core's loop, per sample, on tract's own z_ctx.
        let fs = i64s(&inputs, "frame_size");
        let frame = FrameSize::new(fs[0] as u32, fs[1] as u32).unwrap();
        let n_pred = i64s(&inputs, "n_pred")[0] as usize;
        let want_pos = f32s(&outputs, "rollout_positions");
        let want_goal = f32s(&outputs, "rollout_guidance");
        let kinematic = std::fs::read(dir.join("kinematic.safetensors"));
        let guide = match m.extrapolator {
            Some(e) => Guide::Extrapolator(e),
            None => {
                Guide::Kinematic(Kinematic::from_safetensors(kinematic.as_ref().unwrap()).unwrap())
            }
        };
        // Keyframe flags [B, T] (u8), in the inputs of the folders that need them.
        let is_keyframe: Vec<bool> = match inputs.tensor("is_keyframe") {
            Ok(v) => v.data().iter().map(|&k| k == 1).collect(),
            Err(_) => {
                assert!(m.extrapolator.is_some(), "{name}: no is_keyframe input");
                vec![false; b * t]
            }
        };
        for s in 0..b {
            let observed: Vec<Point> = (0..n_obs[s] as usize)
                .map(|i| Point::new(coords[(s * t + i) * 2], coords[(s * t + i) * 2 + 1]))
                .collect();
            let (mut goals, mut path) = (
                vec![Point::default(); n_pred],
                vec![Point::default(); n_pred],
            );
            rollout(
                &mut backend,
                &z[s * d..(s + 1) * d],
                &observed,
                &is_keyframe[s * t..][..observed.len()],
                frame,
                &guide,
                &mut goals,
                &mut path,
            )
            .unwrap();
            let (sx, sy) = frame.scale();
            for k in 0..n_pred {
                let w = (s * n_pred + k) * 2;
                let (gx, gy) = (want_goal[w], want_goal[w + 1]);
                assert!(
                    (goals[k].x - gx).abs() <= 1e-6 && (goals[k].y - gy).abs() <= 1e-6,
                    "{name}: goal {s}/{k}"
                );
                let dx = f64::from(path[k].x - want_pos[w]) * sx;
                let dy = f64::from(path[k].y - want_pos[w + 1]) * sy;
                assert!(
                    dx.hypot(dy) < 0.01,
                    "{name}: sample {s} step {k} off by {} px",
                    dx.hypot(dy)
                );
            }
        }
    }
}

#[test]
fn wrong_shapes_are_errors() {
    let dir = golden("student-causal");
    let crop = manifest(&dir).crop;
    let backend =
        OnnxBackend::from_files(&dir.join("encoder.onnx"), &dir.join("policy.onnx"), crop).unwrap();
    assert!(
        backend
            .encode_batch(1, 2, &[0.0; 10], &[0.0; 4], &[1.0; 2])
            .is_err()
    );
    assert!(
        backend
            .policy_batch(&[0.0; 3], &[0.0; 2], &[0.0; 2], &[0.0])
            .is_err()
    );
    assert!(OnnxBackend::from_bytes(b"not onnx", b"", crop).is_err());
    assert!(backend.clone().with_obs_stride(0).is_err());
}
