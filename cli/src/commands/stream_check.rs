//! `sutureformer stream-check`: a causal bundle streamed frame by frame against its full
//! recompute, plus its deployment sizes.
//!
//! The observation comes from a safetensors file: `images` f32 `[T, 4, S, S]` (CHW, as
//! the runtime takes frames), `coords` f32 `[T, 2]` (normalised), and optionally
//! `z_frames` f32 `[T, D]`, a reference `z_ctx` of every prefix (e.g. PyTorch's). Every
//! frame is pushed into a [`Stream`]; after push `t` its `z_ctx` must equal, bit for bit,
//! [`Model::encode`] of frames `0..=t` (the full recompute, with the model's observation
//! stride). The reference, when given, is compared as `max |native - ref| / max |ref|`.
//!
//! The report also holds the sizes a device must provide: weight bytes (f32),
//! `4 · stream_len(budget_frames)`, `4 · step_scratch_len`, one frame's bytes, and the
//! convolutions' multiply-adds per frame.

use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};
use serde::Serialize;
use sutureformer_core::geometry::Point;
use sutureformer_core::model::{Model, Stream};

use sutureformer_eval::bundle::{Bundle, BundleError};

use crate::error::Error;

/// Why a check could not run (a failed comparison is a [`Report`], not an error).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StreamCheckError {
    /// The bundle cannot be used.
    #[error(transparent)]
    Bundle(#[from] BundleError),
    /// The inputs file cannot be read or does not hold what it must.
    #[error("{}: {what}", path.display())]
    Inputs {
        /// The inputs file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The native runtime refused the model or an input.
    #[error("{}: {source}", dir.display())]
    Runtime {
        /// The bundle folder.
        dir: PathBuf,
        /// The runtime's error.
        #[source]
        source: sutureformer_core::Error,
    },
}

/// What `stream-check` found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The bundle's name.
    pub model: String,
    /// Its guidance mode.
    pub guidance: String,
    /// Its observation stride.
    pub obs_stride: usize,
    /// Frames streamed.
    pub frames: usize,
    /// Whether every streamed `z_ctx` equals the full recompute bit for bit.
    pub bit_identical: bool,
    /// The frames (push index) whose streamed `z_ctx` differs from the recompute.
    pub mismatched_frames: Vec<usize>,
    /// `max |stream - encode|` over all frames and values.
    pub max_abs_stream_vs_encode: f64,
    /// `max |stream - z_frames| / max |z_frames|`, when a reference was given.
    pub reference_max_rel: Option<f64>,
    /// Runtime tensors, f32 bytes.
    pub weight_bytes: usize,
    /// Multiply-adds of one frame's convolutions.
    pub conv_macs: u64,
    /// The clip length the stream memory is sized for.
    pub budget_frames: usize,
    /// `4 · stream_len(budget_frames)`.
    pub stream_bytes: usize,
    /// `4 · step_scratch_len()`.
    pub step_scratch_bytes: usize,
    /// One frame, `4 · 4 S²` bytes.
    pub frame_bytes: usize,
}

fn inputs_error(path: &Path, what: impl Into<String>) -> StreamCheckError {
    StreamCheckError::Inputs {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

/// A tensor's f32 values and its shape.
type Values = (Vec<f32>, Vec<usize>);

/// Tensor `name` as f32 values with its shape; `None` if absent.
fn f32_tensor(
    st: &SafeTensors<'_>,
    name: &str,
    path: &Path,
) -> Result<Option<Values>, StreamCheckError> {
    let Ok(t) = st.tensor(name) else {
        return Ok(None);
    };
    if t.dtype() != Dtype::F32 {
        return Err(inputs_error(
            path,
            format!("{name} is {:?}, expected F32", t.dtype()),
        ));
    }
    let values = t
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(Some((values, t.shape().to_vec())))
}

/// Streams the observation in `inputs` through `bundle`'s native model; see the module.
pub fn check(
    bundle: &Bundle,
    inputs: &Path,
    budget_frames: usize,
) -> Result<Report, StreamCheckError> {
    let model = bundle.native()?;
    let core = |source| StreamCheckError::Runtime {
        dir: bundle.dir().to_path_buf(),
        source,
    };
    let bytes = std::fs::read(inputs).map_err(|e| inputs_error(inputs, e.to_string()))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| inputs_error(inputs, e.to_string()))?;
    let (s, d) = (model.crop(), model.d_model());
    let (images, ishape) =
        f32_tensor(&st, "images", inputs)?.ok_or_else(|| inputs_error(inputs, "no images"))?;
    let (coords, cshape) =
        f32_tensor(&st, "coords", inputs)?.ok_or_else(|| inputs_error(inputs, "no coords"))?;
    let t = ishape.first().copied().unwrap_or(0);
    if t == 0 || ishape != [t, 4, s, s] || cshape != [t, 2] {
        return Err(inputs_error(
            inputs,
            format!(
                "images {ishape:?} and coords {cshape:?}: expected [T,4,{s},{s}] and [T,2], T >= 1"
            ),
        ));
    }
    let reference = f32_tensor(&st, "z_frames", inputs)?;
    if let Some((_, shape)) = &reference
        && shape.as_slice() != [t, d]
    {
        return Err(inputs_error(
            inputs,
            format!("z_frames {shape:?}, expected [{t}, {d}]"),
        ));
    }
    let points: Vec<Point> = coords
        .chunks_exact(2)
        .map(|c| Point::new(c[0], c[1]))
        .collect();
    let fl = model.frame_len();
    let mut memory = vec![0.0f32; model.stream_len(t)];
    let mut stream = Stream::new(&model, t, &mut memory).map_err(core)?;
    let mut scratch = vec![0.0f32; model.scratch_len(t)];
    let mut z = vec![0.0f32; d];
    let (mut mismatched, mut max_abs) = (Vec::new(), 0.0f64);
    let (mut ref_abs, mut ref_scale) = (0.0f64, 0.0f64);
    for k in 0..t {
        stream
            .push(&images[k * fl..(k + 1) * fl], points[k])
            .map_err(core)?;
        let streamed = stream.z_ctx().unwrap_or(&[]);
        model
            .encode(&images[..(k + 1) * fl], &points[..=k], &mut scratch, &mut z)
            .map_err(core)?;
        if streamed.len() != d
            || streamed
                .iter()
                .zip(&z)
                .any(|(a, b)| a.to_bits() != b.to_bits())
        {
            mismatched.push(k);
        }
        for (a, b) in streamed.iter().zip(&z) {
            max_abs = max_abs.max((f64::from(*a) - f64::from(*b)).abs());
        }
        if let Some((want, _)) = &reference {
            for (a, w) in streamed.iter().zip(&want[k * d..(k + 1) * d]) {
                ref_abs = ref_abs.max((f64::from(*a) - f64::from(*w)).abs());
                ref_scale = ref_scale.max(f64::from(*w).abs());
            }
        }
    }
    Ok(Report {
        model: bundle.manifest().name.clone(),
        guidance: bundle.guidance().to_string(),
        obs_stride: model.obs_stride(),
        frames: t,
        bit_identical: mismatched.is_empty(),
        mismatched_frames: mismatched,
        max_abs_stream_vs_encode: max_abs,
        reference_max_rel: reference.map(|_| ref_abs / ref_scale.max(f64::MIN_POSITIVE)),
        weight_bytes: weight_bytes(&model),
        conv_macs: model.conv_macs(),
        budget_frames,
        stream_bytes: 4 * model.stream_len(budget_frames),
        step_scratch_bytes: 4 * model.step_scratch_len(),
        frame_bytes: 4 * fl,
    })
}

/// f32 bytes of every runtime tensor of the model's architecture.
fn weight_bytes(model: &Model<'_>) -> usize {
    let a = model.architecture();
    (0..a.tensor_count())
        .filter_map(|k| a.tensor(k))
        .map(|t| 4 * t.shape.numel())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn golden(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/golden")
            .join(name)
    }

    /// A deterministic observation of `t` frames for `model`.
    fn write_inputs(path: &Path, t: usize, crop: usize) {
        let n = t * 4 * crop * crop;
        let images: Vec<u8> = (0..n)
            .flat_map(|i| (((i * 7919) % 1000) as f32 / 1000.0).to_le_bytes())
            .collect();
        let coords: Vec<u8> = (0..2 * t)
            .flat_map(|i| (0.3 + 0.01 * i as f32).to_le_bytes())
            .collect();
        let views = [
            (
                "images",
                safetensors::tensor::TensorView::new(Dtype::F32, vec![t, 4, crop, crop], &images)
                    .unwrap(),
            ),
            (
                "coords",
                safetensors::tensor::TensorView::new(Dtype::F32, vec![t, 2], &coords).unwrap(),
            ),
        ];
        safetensors::serialize_to_file(views, None, path).unwrap();
    }

    #[test]
    fn golden_causal_bundles_stream_bit_identically() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "student-causal",
            "student-causal-s3",
            "student-causal-kinematic",
            "student-causal-horizon",
        ] {
            let b = Bundle::open(&golden(name)).unwrap();
            let crop = b.native().unwrap().crop();
            let path = dir.path().join("inputs.safetensors");
            write_inputs(&path, 7, crop);
            let r = check(&b, &path, 256).unwrap();
            assert!(r.bit_identical, "{name}: {r:?}");
            assert_eq!((r.frames, r.max_abs_stream_vs_encode), (7, 0.0));
            assert_eq!(r.frame_bytes, 4 * 4 * crop * crop);
            assert!(r.reference_max_rel.is_none() && r.stream_bytes > 0 && r.weight_bytes > 0);
        }
    }

    #[test]
    fn window_bundles_and_bad_inputs_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("inputs.safetensors");
        let b = Bundle::open(&golden("student-window")).unwrap();
        write_inputs(&path, 2, b.native().unwrap().crop());
        let e = check(&b, &path, 256).unwrap_err().to_string();
        assert!(e.contains("window"), "{e}");
        let c = Bundle::open(&golden("student-causal")).unwrap();
        write_inputs(&path, 2, 64);
        let e = check(&c, &path, 256).unwrap_err().to_string();
        assert!(
            e.contains("images") && e.contains("inputs.safetensors"),
            "{e}"
        );
        let e = check(&c, &dir.path().join("missing"), 256)
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing"), "{e}");
    }
}

/// The arguments of `sutureformer stream-check`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Model bundle folder (a `causal` model).
    #[arg(long)]
    pub model: PathBuf,
    /// safetensors file: `images` f32 [T,4,S,S], `coords` f32 [T,2], optionally
    /// `z_frames` f32 [T,D] (a reference z_ctx of every prefix).
    #[arg(long)]
    pub inputs: PathBuf,
    /// Clip length the reported stream memory is sized for.
    #[arg(long, default_value_t = 256)]
    pub budget_frames: usize,
    /// Largest accepted `max |native - z_frames| / max |z_frames|`.
    #[arg(long, default_value_t = 1e-4)]
    pub tolerance: f64,
}

/// Checks the bundle, prints the report (JSON) and fails on a mismatch.
pub fn run(args: &Args) -> Result<(), Error> {
    let bundle = Bundle::open(&args.model)?;
    let report = check(&bundle, &args.inputs, args.budget_frames)?;
    println!("{}", serde_json::to_string(&report)?);
    if !report.bit_identical {
        return Err(format!(
            "{}: streamed z_ctx differs from the full recompute at frames {:?}",
            args.model.display(),
            report.mismatched_frames
        )
        .into());
    }
    if let Some(err) = report.reference_max_rel
        && (err.is_nan() || err > args.tolerance)
    {
        return Err(format!(
            "{}: z_ctx differs from the reference z_frames (max_rel {err:e} > {:e})",
            args.model.display(),
            args.tolerance
        )
        .into());
    }
    Ok(())
}
