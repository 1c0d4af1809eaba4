//! tract vs PyTorch on the golden bundles (tests/golden/): encoder output, policy logits
//! and magnitude within 1e-4 relative, and a full rollout through core's loop within
//! 0.01 px.

use std::path::{Path, PathBuf};

use safetensors::SafeTensors;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::rollout::rollout;
use sutureformer_onnx::OnnxBackend;

const BUNDLES: [&str; 4] = [
    "teacher-window",
    "teacher-causal",
    "student-window",
    "student-causal",
];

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
    for name in BUNDLES {
        let dir = golden(name);
        let mut backend =
            OnnxBackend::from_files(&dir.join("encoder.onnx"), &dir.join("policy.onnx"), 128)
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
        let mask = f32s(&inputs, "mask");

        let z = backend.encode_batch(b, t, &images, &coords, &mask).unwrap();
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
        let n_obs = i64s(&inputs, "n_obs");
        let fs = i64s(&inputs, "frame_size");
        let frame = FrameSize::new(fs[0] as u32, fs[1] as u32).unwrap();
        let n_pred = i64s(&inputs, "n_pred")[0] as usize;
        let want_pos = f32s(&outputs, "rollout_positions");
        let want_goal = f32s(&outputs, "rollout_guidance");
        let d = backend.z_len();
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
                frame,
                Extrapolator::Quadratic,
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
    let backend =
        OnnxBackend::from_files(&dir.join("encoder.onnx"), &dir.join("policy.onnx"), 128).unwrap();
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
    assert!(OnnxBackend::from_bytes(b"not onnx", b"", 128).is_err());
}
