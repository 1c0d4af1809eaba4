//! The tract-onnx backend of SutureFormer: runs a model bundle's `encoder.onnx` and
//! `policy.onnx` (the ONNX contract of data-format.md §3) and implements core's backend
//! traits ([`Encode`], [`Policy`]), so [`sutureformer_core::rollout`] drives it exactly
//! as it drives the native runtime.
//!
//! Batch `B` and time `T` stay symbolic: each graph is optimised once with symbols `B`
//! and `T` and runs on any concrete shape (no per-shape plans).
//!
//! ```no_run
//! use sutureformer_onnx::OnnxBackend;
//! let dir = std::path::Path::new("tests/golden/student-causal");
//! let backend = OnnxBackend::from_files(&dir.join("encoder.onnx"), &dir.join("policy.onnx"), 128)?;
//! assert_eq!(backend.z_len(), 16);
//! # Ok::<(), sutureformer_onnx::OnnxError>(())
//! ```

use std::path::Path;
use std::sync::Arc;

use sutureformer_core::geometry::{N_ACTIONS, Point};
use sutureformer_core::model::{MAX_OBS_STRIDE, kept_frame};
use sutureformer_core::rollout::{Encode, Policy, PolicyOutput};
use sutureformer_core::step_input::{STEP_INPUT_WIDTHS, StepIndex};
use tract_onnx::prelude::*;
use tract_onnx::tract_core::dims;
use tract_onnx::tract_hir::infer::Factoid;

/// What can go wrong in the tract backend.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OnnxError {
    /// A graph could not be loaded, optimised or run.
    #[error("{graph}: {message}")]
    Tract {
        /// `encoder` or `policy`.
        graph: &'static str,
        /// tract's message (with its causes).
        message: String,
    },
    /// The inputs do not fit the graphs.
    #[error(transparent)]
    Core(#[from] sutureformer_core::Error),
}

type Plan = Arc<TypedRunnableModel>;

/// A loaded bundle's two graphs.
#[derive(Debug, Clone)]
pub struct OnnxBackend {
    encoder: Plan,
    policy: Plan,
    crop: usize,
    z_len: usize,
    step_inputs: usize,
    obs_stride: usize,
}

fn tract_err(graph: &'static str) -> impl Fn(TractError) -> OnnxError {
    move |e| OnnxError::Tract {
        graph,
        message: format!("{e:#}"),
    }
}

/// Loads an ONNX graph, declares its inputs with symbolic `B` and `T` (`facts` gets the
/// two symbols and the graph's own declared inputs) and optimises it.
fn load(
    graph: &'static str,
    bytes: &[u8],
    mut facts: impl FnMut(&Symbol, &Symbol, &InferenceModel) -> TractResult<Vec<InferenceFact>>,
) -> Result<Plan, OnnxError> {
    let err = tract_err(graph);
    let mut model = tract_onnx::onnx()
        .with_ignore_output_shapes(true)
        .with_ignore_value_info(true)
        .model_for_read(&mut &*bytes)
        .map_err(&err)?;
    let (b, t) = (model.sym("B"), model.sym("T"));
    for (i, fact) in facts(&b, &t, &model).map_err(&err)?.into_iter().enumerate() {
        model.set_input_fact(i, fact).map_err(&err)?;
    }
    model
        .into_optimized()
        .map_err(&err)?
        .into_runnable()
        .map_err(&err)
}

/// The fixed width of the policy's input `index` (`name`), as the graph declares it.
fn declared_width(model: &InferenceModel, index: usize, name: &str) -> TractResult<i64> {
    let fact = model.input_fact(index)?;
    let dim = fact.shape.dims().nth(1).and_then(|d| d.concretize());
    match dim.map(|d| d.to_i64()) {
        Some(Ok(d)) if d > 0 => Ok(d),
        _ => Err(TractError::msg(format!(
            "{name} input has no fixed width (declared {:?})",
            fact.shape
        ))),
    }
}

impl OnnxBackend {
    /// Loads the two graphs from their bytes; `crop` is the bundle's crop size.
    pub fn from_bytes(encoder: &[u8], policy: &[u8], crop: usize) -> Result<Self, OnnxError> {
        let s = crop as i64;
        let encoder = load("encoder", encoder, |b, t, _| {
            Ok(vec![
                f32::fact(dims!(b, t, 4, s, s)).into(),
                f32::fact(dims!(b, t, 2)).into(),
                f32::fact(dims!(b, t)).into(),
            ])
        })?;
        let (mut z_len, mut step_inputs) = (0, 0);
        let policy = load("policy", policy, |b, _, model| {
            let d = declared_width(model, 0, "z_ctx")?;
            // 1, or 3 with the horizon in the state (core's step_input module).
            let s = declared_width(model, 3, "step_ratio")?;
            if !STEP_INPUT_WIDTHS.contains(&(s as usize)) {
                return Err(TractError::msg(format!(
                    "step_ratio input is {s} wide; a policy reads 1 or 3 step inputs"
                )));
            }
            (z_len, step_inputs) = (d as usize, s as usize);
            Ok(vec![
                f32::fact(dims!(b, d)).into(),
                f32::fact(dims!(b, 2)).into(),
                f32::fact(dims!(b, 2)).into(),
                f32::fact(dims!(b, s)).into(),
            ])
        })?;
        Ok(Self {
            encoder,
            policy,
            crop,
            z_len,
            step_inputs,
            obs_stride: 1,
        })
    }

    /// The same backend for a model trained with observation stride `stride` (the
    /// manifest's `obs_stride`, data-format.md §4). [`Encode::encode`] then passes every
    /// observed frame to the encoder graph at its own time index — so its
    /// position-embedding row is its frame index — and marks the frames that
    /// [`kept_frame`] drops as padding in `mask`: the graph's padding mask keeps them out
    /// of attention, and the last observed frame (always kept) gives `z_ctx`.
    pub fn with_obs_stride(mut self, stride: usize) -> Result<Self, OnnxError> {
        if stride == 0 || stride > MAX_OBS_STRIDE {
            return Err(sutureformer_core::Error::OutOfRange {
                what: "observation stride (1..=512)",
                index: 0,
                value: stride as f64,
            }
            .into());
        }
        self.obs_stride = stride;
        Ok(self)
    }

    /// The observation stride.
    pub fn obs_stride(&self) -> usize {
        self.obs_stride
    }

    /// Loads `encoder.onnx` and `policy.onnx` from files.
    pub fn from_files(encoder: &Path, policy: &Path, crop: usize) -> Result<Self, OnnxError> {
        let read = |graph: &'static str, p: &Path| {
            std::fs::read(p).map_err(|e| OnnxError::Tract {
                graph,
                message: format!("{}: {e}", p.display()),
            })
        };
        Self::from_bytes(&read("encoder", encoder)?, &read("policy", policy)?, crop)
    }

    /// The crop size the encoder expects.
    pub fn crop(&self) -> usize {
        self.crop
    }

    /// The width `D` of `z_ctx`.
    pub fn z_len(&self) -> usize {
        self.z_len
    }

    /// The width of the policy's step input (`step_ratio`): 1, or 3 with the horizon.
    pub fn step_inputs(&self) -> usize {
        self.step_inputs
    }

    /// Runs the encoder on a batch: `images [B,T,4,S,S]`, `coords [B,T,2]`,
    /// `mask [B,T]` (1 valid, 0 padding; valid frames first) → `z_ctx [B,D]`.
    pub fn encode_batch(
        &self,
        b: usize,
        t: usize,
        images: &[f32],
        coords: &[f32],
        mask: &[f32],
    ) -> Result<Vec<f32>, OnnxError> {
        let s = self.crop;
        check("images", b * t * 4 * s * s, images.len())?;
        check("coords", b * t * 2, coords.len())?;
        check("mask", b * t, mask.len())?;
        let err = tract_err("encoder");
        let inputs = tvec!(
            tensor(&[b, t, 4, s, s], images).map_err(&err)?,
            tensor(&[b, t, 2], coords).map_err(&err)?,
            tensor(&[b, t], mask).map_err(&err)?,
        );
        let out = self.encoder.run(inputs).map_err(&err)?;
        let z = flat(&out[0]).map_err(&err)?;
        check("z_ctx", b * self.z_len, z.len())?;
        Ok(z)
    }

    /// Runs the policy on a batch: `z_ctx [B,D]`, `pos`, `goal [B,2]`,
    /// `step_ratio [B,S]` (`S` = [`step_inputs`](Self::step_inputs)) → (`logits [B,9]`,
    /// `magnitude [B,1]`).
    pub fn policy_batch(
        &self,
        z_ctx: &[f32],
        pos: &[f32],
        goal: &[f32],
        step_ratio: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>), OnnxError> {
        if !step_ratio.len().is_multiple_of(self.step_inputs) {
            return Err(sutureformer_core::Error::LengthMismatch {
                what: "step_ratio values (a multiple of the step input width)",
                expected: step_ratio.len().next_multiple_of(self.step_inputs),
                found: step_ratio.len(),
            }
            .into());
        }
        let b = step_ratio.len() / self.step_inputs;
        check("z_ctx", b * self.z_len, z_ctx.len())?;
        check("pos", 2 * b, pos.len())?;
        check("goal", 2 * b, goal.len())?;
        let err = tract_err("policy");
        let inputs = tvec!(
            tensor(&[b, self.z_len], z_ctx).map_err(&err)?,
            tensor(&[b, 2], pos).map_err(&err)?,
            tensor(&[b, 2], goal).map_err(&err)?,
            tensor(&[b, self.step_inputs], step_ratio).map_err(&err)?,
        );
        let out = self.policy.run(inputs).map_err(&err)?;
        let (logits, magnitude) = (flat(&out[0]).map_err(&err)?, flat(&out[1]).map_err(&err)?);
        check("logits", b * N_ACTIONS, logits.len())?;
        check("magnitude", b, magnitude.len())?;
        Ok((logits, magnitude))
    }
}

fn check(what: &'static str, expected: usize, found: usize) -> Result<(), OnnxError> {
    if expected != found {
        return Err(sutureformer_core::Error::LengthMismatch {
            what,
            expected,
            found,
        }
        .into());
    }
    Ok(())
}

fn tensor(shape: &[usize], data: &[f32]) -> TractResult<TValue> {
    Ok(Tensor::from_shape(shape, data)?.into_tvalue())
}

fn flat(v: &TValue) -> TractResult<Vec<f32>> {
    Ok(v.to_plain_array_view::<f32>()?.iter().copied().collect())
}

impl Encode for OnnxBackend {
    type Error = OnnxError;

    fn z_len(&self) -> usize {
        self.z_len
    }

    fn encode(
        &mut self,
        images: &[f32],
        coords: &[Point],
        z_ctx: &mut [f32],
    ) -> Result<(), OnnxError> {
        let t = coords.len();
        check("z_ctx", self.z_len, z_ctx.len())?;
        let flat_coords: Vec<f32> = coords.iter().flat_map(|p| [p.x, p.y]).collect();
        let mask: Vec<f32> = (0..t)
            .map(|k| f32::from(u8::from(kept_frame(k, t, self.obs_stride))))
            .collect();
        let z = self.encode_batch(1, t, images, &flat_coords, &mask)?;
        z_ctx.copy_from_slice(&z);
        Ok(())
    }
}

impl Policy for OnnxBackend {
    type Error = OnnxError;

    fn step(
        &mut self,
        z_ctx: &[f32],
        pos: Point,
        goal: Point,
        step: StepIndex,
    ) -> Result<PolicyOutput, OnnxError> {
        let input = step.input(self.step_inputs)?;
        let (logits, magnitude) =
            self.policy_batch(z_ctx, &[pos.x, pos.y], &[goal.x, goal.y], input.as_slice())?;
        let mut out = PolicyOutput {
            logits: [0.0; N_ACTIONS],
            magnitude: magnitude[0],
        };
        out.logits.copy_from_slice(&logits);
        Ok(out)
    }
}
