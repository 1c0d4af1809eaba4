//! The shipped default model (the embedded bundle, `models/student-kf6`) against PyTorch
//! step by step along one path (issue 17, item 4): the committed inputs
//! (`tests/shipped/<bundle>/inputs.safetensors`) are what `predict` feeds the model for
//! the embedded default clip — checked here by rebuilding them — and the committed
//! outputs are PyTorch's (`models/train/make_shipped_golden.py`). Native and tract encode
//! the same observation and, at every step `k`, are fed PyTorch's `p_k` and the same
//! `g_k`; each realised step `p_{k+1} = clamp(p_k + m Σ π u)` must lie within 0.01 px of
//! PyTorch's. So the closed loop can neither hide nor amplify a difference.
//!
//! Regenerate after changing the default model or clip:
//!
//! ```sh
//! cargo test -p sutureformer --test shipped -- --ignored write_shipped_inputs
//! ~/.cache/sutureformer/venv/bin/python models/train/make_shipped_golden.py \
//!     --bundle models/student-kf6 --golden tests/shipped/student-kf6
//! ```

use std::collections::HashMap;
use std::path::PathBuf;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use sutureformer_assets as embedded;
use sutureformer_bundle::Bundle;
use sutureformer_core::geometry::{self, Point};
use sutureformer_core::model::Runtime;
use sutureformer_core::rollout::{Encode, Policy};
use sutureformer_core::step_input::StepIndex;
use sutureformer_data::source::Source;
use sutureformer_eval::driver::{ModelInputs, model_inputs};

/// The golden folder of the embedded default model.
fn golden() -> PathBuf {
    let dir = PathBuf::from(embedded::DEFAULT_MODEL_DIR);
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/shipped")
        .join(dir.file_name().unwrap())
}

fn default_inputs() -> (Bundle, ModelInputs) {
    let bundle = embedded::default_model().unwrap();
    let source = Source::generated(
        embedded::default_clip().unwrap(),
        embedded::CLIP_SEED,
        embedded::CLIP_PATIENT,
        embedded::CLIP_TRAJECTORY,
    )
    .unwrap();
    let inputs = model_inputs(&source, &bundle).unwrap();
    (bundle, inputs)
}

/// The kept frames' observations as bytes: every value is a multiple of 1/255 (RGB / 255,
/// guidance `round(255 c) / 255`), checked here bit for bit.
fn crops(inputs: &ModelInputs, plane: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(inputs.kept.len() * plane);
    for &t in &inputs.kept {
        for &v in &inputs.images[t * plane..(t + 1) * plane] {
            let b = (v * 255.0).round() as u8;
            assert_eq!(f32::from(b) / 255.0, v, "frame {t}: not a byte / 255");
            out.push(b);
        }
    }
    out
}

fn le<T: Copy, const N: usize>(v: &[T], f: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| f(x)).collect()
}

fn points(p: &[Point]) -> Vec<f32> {
    p.iter().flat_map(|q| [q.x, q.y]).collect()
}

/// The committed inputs' tensors, as this build would write them.
fn input_tensors(
    bundle: &Bundle,
    inputs: &ModelInputs,
) -> Vec<(&'static str, Dtype, Vec<usize>, Vec<u8>)> {
    let s = bundle.manifest().crop_size;
    let plane = 4 * s * s;
    let kept: Vec<i64> = inputs.kept.iter().map(|&t| t as i64).collect();
    vec![
        (
            "crops",
            Dtype::U8,
            vec![kept.len(), 4, s, s],
            crops(inputs, plane),
        ),
        (
            "frame_index",
            Dtype::I64,
            vec![kept.len()],
            le(&kept, i64::to_le_bytes),
        ),
        (
            "observed",
            Dtype::F32,
            vec![inputs.observed.len(), 2],
            le(&points(&inputs.observed), f32::to_le_bytes),
        ),
        (
            "is_keyframe",
            Dtype::U8,
            vec![inputs.is_keyframe.len()],
            inputs.is_keyframe.iter().map(|&k| u8::from(k)).collect(),
        ),
        (
            "goals",
            Dtype::F32,
            vec![inputs.goals.len(), 2],
            le(&points(&inputs.goals), f32::to_le_bytes),
        ),
        (
            "frame_size",
            Dtype::I64,
            vec![2],
            le(
                &[
                    i64::from(inputs.frame.width()),
                    i64::from(inputs.frame.height()),
                ],
                i64::to_le_bytes,
            ),
        ),
    ]
}

#[test]
#[ignore = "writes tests/shipped/<default model>/inputs.safetensors"]
fn write_shipped_inputs() {
    let (bundle, inputs) = default_inputs();
    let tensors = input_tensors(&bundle, &inputs);
    let views: Vec<(&str, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, d, s, b)| (*n, TensorView::new(*d, s.clone(), b).unwrap()))
        .collect();
    let meta = HashMap::from([(
        "generator".to_string(),
        "cargo test -p sutureformer --test shipped -- --ignored write_shipped_inputs".to_string(),
    )]);
    std::fs::create_dir_all(golden()).unwrap();
    safetensors::serialize_to_file(views, Some(meta), &golden().join("inputs.safetensors"))
        .unwrap();
}

fn f32s(st: &SafeTensors<'_>, name: &str) -> Vec<f32> {
    st.tensor(name)
        .unwrap()
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// `z` against PyTorch's, and every step from PyTorch's `p_k` toward `g_k` within 0.01 px.
fn check_backend<B>(name: &str, backend: &mut B, inputs: &ModelInputs, reference: &SafeTensors<'_>)
where
    B: Encode + Policy,
    <B as Encode>::Error: std::fmt::Debug,
    <B as Policy>::Error: std::fmt::Debug,
{
    let want_z = f32s(reference, "z_ctx");
    let mut z = vec![0.0f32; backend.z_len()];
    backend
        .encode(&inputs.images, &inputs.observed, &mut z)
        .unwrap();
    assert_eq!(z.len(), want_z.len(), "{name}: z_ctx length");
    let dz = z
        .iter()
        .zip(&want_z)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(dz < 1e-4, "{name}: z_ctx differs from PyTorch's by {dz}");
    let want = f32s(reference, "positions");
    let n = inputs.goals.len();
    assert_eq!(want.len(), 2 * n);
    let (sx, sy) = inputs.frame.scale();
    let mut worst = 0.0f64;
    for k in 0..n {
        let p = if k == 0 {
            inputs.observed[inputs.observed.len() - 1]
        } else {
            Point::new(want[2 * k - 2], want[2 * k - 1])
        };
        let out = backend
            .step(&z, p, inputs.goals[k], StepIndex::new(k, n).unwrap())
            .unwrap();
        let probs = geometry::softmax(&out.logits).unwrap();
        let q = geometry::step(p, &probs, out.magnitude).unwrap();
        let gap = (f64::from(q.x - want[2 * k]) * sx)
            .abs()
            .max((f64::from(q.y - want[2 * k + 1]) * sy).abs());
        worst = worst.max(gap);
        assert!(gap < 0.01, "{name}: step {k} is {gap} px from PyTorch's");
    }
    eprintln!(
        "{name}: z_ctx within {dz}, every one of {n} steps within {worst:.2e} px of PyTorch's"
    );
}

#[test]
fn the_shipped_model_matches_pytorch_at_every_step() {
    let (bundle, inputs) = default_inputs();
    let dir = golden();
    // The committed inputs are what predict feeds the model today.
    let bytes = std::fs::read(dir.join("inputs.safetensors")).unwrap();
    let committed = SafeTensors::deserialize(&bytes).unwrap();
    for (name, dtype, shape, data) in input_tensors(&bundle, &inputs) {
        let t = committed.tensor(name).unwrap();
        assert_eq!((t.dtype(), t.shape()), (dtype, &shape[..]), "{name}");
        assert!(
            t.data() == &data[..],
            "inputs.safetensors: {name} differs from what predict feeds the model (regenerate: see this file's header)"
        );
    }
    let out = std::fs::read(dir.join("outputs.safetensors")).unwrap();
    let reference = SafeTensors::deserialize(&out).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&out).unwrap();
    let sha = &meta.metadata().as_ref().unwrap()["weights_sha256"];
    assert_eq!(
        sha,
        &sutureformer_bundle::sha256_hex(bundle.weights()),
        "outputs.safetensors was made for other weights (regenerate: see this file's header)"
    );

    let model = bundle.native().unwrap();
    let mut scratch = vec![0.0f32; model.scratch_len(inputs.observed.len())];
    check_backend(
        "native",
        &mut Runtime::new(&model, &mut scratch),
        &inputs,
        &reference,
    );
    let mut onnx = sutureformer_eval::bundle::onnx_backend(&bundle).unwrap();
    check_backend("tract", &mut onnx, &inputs, &reference);
}
