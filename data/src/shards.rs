//! The training-tensor shards of data-format.md §4 (`sutureformer prepare`).
//!
//! For every selected trajectory the setting does not skip: the observed frames' `u8`
//! crops with the guidance channel (`[F,4,S,S]`), their normalised coordinates, the
//! predicted frames' ground truth, confidence and keyframe flags, the expert actions,
//! magnitudes, rewards and done flags, the default extrapolator's test guidance and every
//! extrapolator's guidance (`guidance_<name>`, the `matched` training guidance of
//! method.md §8.1) — all computed by `sutureformer-core`, so training and inference cannot
//! drift apart.
//!
//! Observation stride `S` ([`Options::obs_stride`], default 1): only observed frames
//! `0, S, 2S, …` and always the last observed frame get a crop, a coordinate row and an
//! `obs_frame_index` row (the frame's index within the trajectory, which is its
//! position-embedding row); see [`kept_frames`]. The stride drops crops and nothing else:
//! a kept crop's guidance channel is drawn from the observation-phase points exactly as
//! without stride (`window`: every `j < n_obs`; `causal`: `j <= t`), and the expert
//! transitions and extrapolations use every observed point.
//!
//! Layout: `<out>/<setting>-<guidance>/<split>/shard-NNNNN.safetensors`, a fixed number of
//! trajectories per shard (so a re-run knows which shard holds which trajectories), and
//! `index.json` beside the shards. A shard is written to a temporary name and renamed; a
//! re-run keeps every shard whose header matches what it would write, so an interrupted
//! run resumes. At most one shard is held in memory.
//!
//! The safetensors `__metadata__` holds one key, `sutureformer`, whose value is a JSON
//! object (`dataset`, `setting`, `guidance`, `crop`, `obs_stride`, `frame_width`,
//! `frame_height`, `extrapolator`, `trajectories`: the `"<patient>/<trajectory>"` of each
//! row). One key keeps the header bytes deterministic (the container's metadata map has no
//! fixed order). A shard whose metadata differs in anything (the stride included) from
//! what the run would write is rewritten, never kept; `index.json` is removed when a run
//! starts and written when it ends, so its presence means the folder is complete.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use safetensors::{Dtype, tensor::TensorView};
use serde::{Deserialize, Serialize};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::Point;
use sutureformer_core::model::kept_frame;
use sutureformer_core::observe::{GuidanceMode, Track, observation_u8};
use sutureformer_core::reward::{Transition, expert_transitions};
use sutureformer_core::split::Setting;

use crate::dataset::{Dataset, DatasetError, Trajectory, TrajectoryRef, write_json};
use crate::frames::{FrameError, FrameSource};

/// A failed `prepare` run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PrepareError {
    /// The dataset is invalid.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The core rejected a trajectory's data.
    #[error("trajectory {trajectory}: {source}")]
    Core {
        /// The trajectory id.
        trajectory: String,
        /// What the core said.
        #[source]
        source: sutureformer_core::Error,
    },
    /// A frame could not be produced.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// An option is out of range.
    #[error("invalid option {name}: {message}")]
    Option {
        /// The option.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A shard could not be written.
    #[error("cannot write shard {}: {message}", path.display())]
    Shard {
        /// The shard file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Folds of the train patients (the fold rule of `sutureformer-eval`'s kinematic
/// guidance fit) (fewer when train has fewer patients).
pub const FOLDS: usize = 5;
/// The file name of the full-train weights beside the shards and in a bundle.
pub const WEIGHTS_FILE: &str = "kinematic.safetensors";
/// The fold rule, as recorded.
pub const FOLD_RULE: &str = "rows of train patients: weights fitted on the train \
    trajectories of the other folds (train patients in name order, patient i in fold i mod \
    folds), lambda chosen on the val split; other rows: the weights file";

/// What a shard records about its `guidance_kinematic` (the `kinematic` key of its
/// metadata; data-format.md §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KinematicRecord {
    /// The full-train weights file's name beside the shards ([`WEIGHTS_FILE`]).
    pub weights: String,
    /// Its SHA-256.
    pub weights_sha256: String,
    /// Its ridge strength (from its fit record; `null` when it has none).
    pub lambda: Option<f64>,
    /// The number of folds.
    pub folds: usize,
    /// [`FOLD_RULE`].
    pub fold_rule: String,
    /// The train patients of each fold.
    pub fold_patients: Vec<Vec<String>>,
    /// Each fold's chosen ridge strength.
    pub fold_lambdas: Vec<f64>,
    /// Each fold's validation keyframe ADE (pixels) at that strength.
    pub fold_val_ade: Vec<f64>,
    /// The SHA-256 of each fold's weights.
    pub fold_sha256: Vec<String>,
}

/// The predictors that guide the rows: the file's and one per fold.
#[derive(Debug, Clone)]
pub struct KinematicGuidance {
    full: Vec<u8>,
    folds: Vec<Vec<u8>>,
    patient_fold: BTreeMap<String, usize>,
    record: KinematicRecord,
}

impl KinematicGuidance {
    /// The guidance made of the full-train weights `full` and one fitted predictor per
    /// fold (`folds[f]`, for the train patients `patient_fold` maps to `f`), as `record`
    /// describes them (`sutureformer-eval` fits them).
    pub fn new(
        full: Vec<u8>,
        folds: Vec<Vec<u8>>,
        patient_fold: BTreeMap<String, usize>,
        record: KinematicRecord,
    ) -> Self {
        Self {
            full,
            folds,
            patient_fold,
            record,
        }
    }

    /// The weights that guide a row of `patient`: its fold's for a train patient, the
    /// file's otherwise.
    pub fn weights_for(&self, patient: &str) -> &[u8] {
        match self.patient_fold.get(patient) {
            Some(&f) => self.folds.get(f).map_or(&self.full, Vec::as_slice),
            None => &self.full,
        }
    }

    /// The full-train weights file.
    pub fn full(&self) -> &[u8] {
        &self.full
    }

    /// What the shards record.
    pub fn record(&self) -> &KinematicRecord {
        &self.record
    }
}

/// Options of a `prepare` run.
#[derive(Debug, Clone)]
pub struct Options {
    /// The evaluation setting.
    pub setting: Setting,
    /// Guidance-channel mode.
    pub guidance: GuidanceMode,
    /// Crop size `S` (the paper's 128).
    pub crop: usize,
    /// Trajectories per shard.
    pub shard_trajectories: usize,
    /// Observation stride `S >= 1`: keep observed frames `0, S, 2S, …` and the last.
    pub obs_stride: usize,
    /// The fitted `kinematic` predictors that make `guidance_kinematic` (out of fold for
    /// train patients; fitted by `sutureformer-eval`); `None`: no such tensor.
    pub kinematic: Option<std::sync::Arc<KinematicGuidance>>,
}

/// The observed frames kept under stride `stride`: those [`kept_frame`] selects (`0, S,
/// 2S, …` and always the last), the rule every runtime applies. Empty when `n_obs` is 0;
/// every frame when `stride <= 1`.
pub fn kept_frames(n_obs: usize, stride: usize) -> Vec<usize> {
    (0..n_obs)
        .filter(|&t| kept_frame(t, n_obs, stride))
        .collect()
}

/// The number of extrapolators, each with its `guidance_<name>` tensor.
pub const N_EXTRAPOLATORS: usize = Extrapolator::ALL.len();

/// The tensor name of an extrapolator's guidance: `guidance_<name>` with `-` as `_`
/// (`guidance_hold`, `guidance_constant_velocity`, `guidance_quadratic`, `guidance_circle`).
pub fn guidance_tensor_name(e: Extrapolator) -> String {
    format!("guidance_{}", e.name().replace('-', "_"))
}

/// One trajectory's tensors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    /// `"<patient>/<trajectory>"`.
    pub id: String,
    /// `[F, 4, S, S]` bytes, one crop per kept observed frame.
    pub obs_crops: Vec<u8>,
    /// `[F, 2]` normalised coordinates of the kept observed frames.
    pub obs_coords: Vec<f32>,
    /// `[F]` index within the trajectory of each kept observed frame.
    pub obs_frame_index: Vec<i64>,
    /// `[n_pred, 2]` normalised ground truth of the predicted frames.
    pub pred_coords: Vec<f32>,
    /// `[n_pred]` confidences.
    pub pred_conf: Vec<f32>,
    /// `[n_pred]` keyframe flags.
    pub pred_is_kf: Vec<u8>,
    /// `[n_pred]` expert transitions.
    pub transitions: Vec<Transition>,
    /// `[n_pred, 2]` test-time guidance of the default extrapolator.
    pub test_guidance: Vec<f32>,
    /// `[n_pred, 2]` guidance of each extrapolator, in [`Extrapolator::ALL`] order.
    pub guidance: [Vec<f32>; N_EXTRAPOLATORS],
    /// `[n_pred, 2]` the fitted kinematic predictor's path ([`Options::kinematic`]).
    pub guidance_kinematic: Option<Vec<f32>>,
}

impl Record {
    /// Number of kept observed frames (rows of `obs_crops`).
    pub fn n_obs(&self) -> usize {
        self.obs_coords.len() / 2
    }

    /// Number of predicted frames.
    pub fn n_pred(&self) -> usize {
        self.pred_coords.len() / 2
    }
}

/// Builds the record of a trajectory, or `None` when the setting skips it.
pub fn record(
    t: &Trajectory,
    options: &Options,
    source: &dyn FrameSource,
) -> Result<Option<Record>, PrepareError> {
    let Ok(s) = t.split(options.setting) else {
        return Ok(None);
    };
    let key = t.id.to_string();
    let core = |source| PrepareError::Core {
        trajectory: key.clone(),
        source,
    };
    let crop = options.crop;
    let points: Vec<(i64, i64)> = t.labels[..s.n_obs].iter().map(|l| (l.x, l.y)).collect();
    let conf_obs: Vec<f32> = t.labels[..s.n_obs]
        .iter()
        .map(|l| l.confidence as f32)
        .collect();
    let track = Track {
        points: &points,
        confidence: &conf_obs,
    };
    let kept = kept_frames(s.n_obs, options.obs_stride);
    let plane = 4 * crop * crop;
    let mut obs_crops = vec![0u8; kept.len() * plane];
    let mut rgb = vec![0u8; 3 * crop * crop];
    let mut frames = source.open(t)?;
    for (&i, chunk) in kept.iter().zip(obs_crops.chunks_exact_mut(plane)) {
        let (x, y) = points[i];
        frames.rgb_crop(i, x, y, crop, &mut rgb)?;
        // The whole observed track: the stride drops crops, not guidance points.
        observation_u8(&rgb, track, i, options.guidance, crop, chunk).map_err(core)?;
    }
    let norm = |range: std::ops::Range<usize>| -> Vec<Point> {
        t.pixels(range)
            .into_iter()
            .map(|p| t.frame.to_normalized(p))
            .collect()
    };
    let obs = norm(0..s.n_obs);
    let pred = norm(s.n_obs..s.len());
    let pred_labels = &t.labels[s.n_obs..];
    let pred_conf: Vec<f32> = pred_labels.iter().map(|l| l.confidence as f32).collect();
    let is_kf: Vec<bool> = pred_labels.iter().map(|l| l.is_keyframe).collect();
    let mut transitions = vec![Transition::default(); s.n_pred];
    expert_transitions(
        obs[s.n_obs - 1],
        &pred,
        &pred_conf,
        &is_kf,
        options.setting,
        &mut transitions,
    )
    .map_err(core)?;
    let flat = |v: &[Point]| v.iter().flat_map(|p| [p.x, p.y]).collect::<Vec<f32>>();
    let mut goals = vec![Point::default(); s.n_pred];
    let mut extrapolate = |e: Extrapolator| -> Result<Vec<f32>, PrepareError> {
        e.extrapolate(&obs, t.frame, &mut goals).map_err(core)?;
        Ok(flat(&goals))
    };
    let mut guidance: [Vec<f32>; N_EXTRAPOLATORS] = Default::default();
    for (g, e) in guidance.iter_mut().zip(Extrapolator::ALL) {
        *g = extrapolate(e)?;
    }
    let default = Extrapolator::ALL
        .iter()
        .position(|&e| e == Extrapolator::default())
        .unwrap_or(0);
    let guidance_kinematic = match &options.kinematic {
        Some(k) => {
            let weights = k.weights_for(&t.id.patient);
            let model =
                sutureformer_core::kinematic::Kinematic::from_safetensors(weights).map_err(core)?;
            let obs_kf: Vec<bool> = t.labels[..s.n_obs].iter().map(|l| l.is_keyframe).collect();
            model
                .predict(&obs, &obs_kf, &[], &mut goals)
                .map_err(core)?;
            Some(flat(&goals))
        }
        None => None,
    };
    let kept_obs: Vec<Point> = kept.iter().map(|&i| obs[i]).collect();
    Ok(Some(Record {
        id: key.clone(),
        obs_crops,
        obs_coords: flat(&kept_obs),
        obs_frame_index: kept.iter().map(|&i| i as i64).collect(),
        pred_coords: flat(&pred),
        pred_conf,
        pred_is_kf: is_kf.iter().map(|&k| u8::from(k)).collect(),
        transitions,
        test_guidance: guidance[default].clone(),
        guidance,
        guidance_kinematic,
    }))
}

/// The JSON object stored under the `sutureformer` metadata key of a shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardMeta {
    /// Dataset name (or root folder name).
    pub dataset: String,
    /// `kf6` or `kf3`.
    pub setting: String,
    /// `window` or `causal`.
    pub guidance: String,
    /// Crop size.
    pub crop: usize,
    /// Observation stride `S` (1: every observed frame has a crop).
    pub obs_stride: usize,
    /// Frame width of the rows (every row of a shard shares it).
    pub frame_width: u32,
    /// Frame height of the rows.
    pub frame_height: u32,
    /// The extrapolator that made `test_guidance`.
    pub extrapolator: String,
    /// `"<patient>/<trajectory>"` of each row.
    pub trajectories: Vec<String>,
    /// How `guidance_kinematic` was made (absent without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kinematic: Option<KinematicRecord>,
}

/// The metadata key of a shard.
pub const META_KEY: &str = "sutureformer";

fn le_bytes<T: Copy, const N: usize>(v: &[T], f: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| f(x)).collect()
}

fn offsets(counts: impl Iterator<Item = usize>) -> Vec<u8> {
    let mut acc = 0i64;
    let mut out = vec![0i64];
    for c in counts {
        acc += c as i64;
        out.push(acc);
    }
    le_bytes(&out, i64::to_le_bytes)
}

/// Writes one shard (atomically, through the safetensors crate).
pub fn write_shard(path: &Path, meta: &ShardMeta, records: &[Record]) -> Result<(), PrepareError> {
    let shard_err = |message: String| PrepareError::Shard {
        path: path.to_path_buf(),
        message,
    };
    let f: usize = records.iter().map(Record::n_obs).sum();
    let fp: usize = records.iter().map(Record::n_pred).sum();
    let n = records.len();
    let crop = meta.crop;
    let cat_u8 = |g: &dyn Fn(&Record) -> &[u8]| {
        records
            .iter()
            .flat_map(|r| g(r).iter().copied())
            .collect::<Vec<u8>>()
    };
    let cat_f32 = |g: &dyn Fn(&Record) -> Vec<f32>| {
        records
            .iter()
            .flat_map(|r| le_bytes(&g(r), f32::to_le_bytes))
            .collect::<Vec<u8>>()
    };
    let tr = |g: fn(&Transition) -> f32| {
        move |r: &Record| r.transitions.iter().map(g).collect::<Vec<f32>>()
    };
    let tensors: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
        (
            "obs_crops",
            Dtype::U8,
            vec![f, 4, crop, crop],
            cat_u8(&|r| &r.obs_crops),
        ),
        (
            "obs_coords",
            Dtype::F32,
            vec![f, 2],
            cat_f32(&|r| r.obs_coords.clone()),
        ),
        (
            "obs_frame_index",
            Dtype::I64,
            vec![f],
            records
                .iter()
                .flat_map(|r| le_bytes(&r.obs_frame_index, i64::to_le_bytes))
                .collect(),
        ),
        (
            "obs_offsets",
            Dtype::I64,
            vec![n + 1],
            offsets(records.iter().map(Record::n_obs)),
        ),
        (
            "pred_coords",
            Dtype::F32,
            vec![fp, 2],
            cat_f32(&|r| r.pred_coords.clone()),
        ),
        (
            "pred_conf",
            Dtype::F32,
            vec![fp],
            cat_f32(&|r| r.pred_conf.clone()),
        ),
        (
            "pred_is_kf",
            Dtype::U8,
            vec![fp],
            cat_u8(&|r| &r.pred_is_kf),
        ),
        (
            "pred_offsets",
            Dtype::I64,
            vec![n + 1],
            offsets(records.iter().map(Record::n_pred)),
        ),
        (
            "expert_action",
            Dtype::U8,
            vec![fp],
            records
                .iter()
                .flat_map(|r| r.transitions.iter().map(|t| t.action))
                .collect(),
        ),
        (
            "expert_mag",
            Dtype::F32,
            vec![fp],
            cat_f32(&tr(|t| t.magnitude)),
        ),
        ("reward", Dtype::F32, vec![fp], cat_f32(&tr(|t| t.reward))),
        (
            "done",
            Dtype::U8,
            vec![fp],
            records
                .iter()
                .flat_map(|r| r.transitions.iter().map(|t| u8::from(t.done)))
                .collect(),
        ),
        (
            "test_guidance",
            Dtype::F32,
            vec![fp, 2],
            cat_f32(&|r| r.test_guidance.clone()),
        ),
    ];
    let names: Vec<String> = Extrapolator::ALL
        .into_iter()
        .map(guidance_tensor_name)
        .collect();
    let per_extrapolator: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = names
        .iter()
        .enumerate()
        .map(|(e, name)| {
            (
                name.as_str(),
                Dtype::F32,
                vec![fp, 2],
                cat_f32(&|r| r.guidance[e].clone()),
            )
        })
        .collect();
    let kinematic_rows = records
        .iter()
        .filter(|r| r.guidance_kinematic.is_some())
        .count();
    let kinematic: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = match (kinematic_rows, &meta.kinematic)
    {
        (0, None) => Vec::new(),
        (n, Some(_)) if n == records.len() => vec![(
            "guidance_kinematic",
            Dtype::F32,
            vec![fp, 2],
            cat_f32(&|r| r.guidance_kinematic.clone().unwrap_or_default()),
        )],
        _ => {
            return Err(shard_err(
                "guidance_kinematic must be on every row, with its record in the metadata, or on none"
                    .to_string(),
            ));
        }
    };
    let views = tensors
        .iter()
        .chain(&per_extrapolator)
        .chain(&kinematic)
        .map(|(name, dtype, shape, data)| {
            TensorView::new(*dtype, shape.clone(), data)
                .map(|v| (name.to_string(), v))
                .map_err(|e| shard_err(e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let meta_json = serde_json::to_string(meta).map_err(|e| shard_err(e.to_string()))?;
    let info = std::collections::HashMap::from([(META_KEY.to_string(), meta_json)]);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| shard_err(e.to_string()))?;
    }
    safetensors::serialize_to_file(views, Some(info), path)
        .map_err(|e| shard_err(e.to_string()))?;
    // The crate writes through a temporary file (owner-only permissions) and renames it.
    std::fs::File::open(path)
        .and_then(|f| crate::atomic::publish(&f))
        .map_err(|e| shard_err(e.to_string()))
}

/// Reads the metadata of an existing shard (only its header), or `None` if it cannot, or
/// if the file is not exactly as long as its header says (a truncated shard, which a
/// re-run then rewrites).
pub fn read_shard_meta(path: &Path) -> Option<ShardMeta> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).ok()?;
    let file_len = f.metadata().ok()?.len();
    let mut len = [0u8; 8];
    f.read_exact(&mut len).ok()?;
    let n = usize::try_from(u64::from_le_bytes(len)).ok()?;
    if n > 100_000_000 {
        return None;
    }
    let mut header = vec![0u8; n];
    f.read_exact(&mut header).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&header).ok()?;
    // A complete shard is exactly header + data: the data section ends where the last
    // tensor ends. A truncated (or extended) file is not a shard to keep.
    let data_end = v
        .as_object()?
        .iter()
        .filter(|(k, _)| k.as_str() != "__metadata__")
        .map(|(_, t)| t.get("data_offsets")?.get(1)?.as_u64())
        .try_fold(0u64, |end, e| e.map(|e| end.max(e)))?;
    if file_len != 8 + n as u64 + data_end {
        return None;
    }
    serde_json::from_str(v.get("__metadata__")?.get(META_KEY)?.as_str()?).ok()
}

/// The summary written as `index.json` beside the shards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Index {
    /// Dataset name.
    pub dataset: String,
    /// Setting.
    pub setting: String,
    /// Guidance mode.
    pub guidance: String,
    /// Split name (`all` when none was named).
    pub split: String,
    /// Crop size.
    pub crop: usize,
    /// Observation stride.
    pub obs_stride: usize,
    /// Shard file names, in order.
    pub shards: Vec<String>,
    /// Rows written.
    pub trajectories: usize,
    /// Observed frames written (kept under the stride).
    pub observed_frames: usize,
    /// Predicted frames written.
    pub predicted_frames: usize,
    /// Trajectories the setting skipped, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// Progress reporting hook: called with the number of trajectories just finished.
pub type Progress<'a> = &'a (dyn Fn(usize) + Sync);

/// Writes the shards of one split; returns its index.
pub fn prepare_split(
    data: &Dataset,
    split: Option<&str>,
    options: &Options,
    source: &dyn FrameSource,
    out: &Path,
    progress: Progress<'_>,
) -> Result<Index, PrepareError> {
    if options.obs_stride == 0 {
        return Err(PrepareError::Option {
            name: "obs_stride",
            message: "must be at least 1".to_string(),
        });
    }
    let refs: Vec<&TrajectoryRef> = data.select(split)?;
    let dataset = data.manifest().map(|m| m.name.clone()).unwrap_or_else(|| {
        data.root()
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    // Labels decide skips and sizes; load them all first (small) to fix the shard layout.
    let mut kept = Vec::new();
    let mut skipped = Vec::new();
    for r in &refs {
        let t = data.load(r, false)?;
        match t.split(options.setting) {
            Ok(_) => kept.push(t),
            Err(skip) => skipped.push((t.id.to_string(), skip.to_string())),
        }
    }
    let split_name = split.unwrap_or("all").to_string();
    let dir = out
        .join(format!("{}-{}", options.setting, options.guidance))
        .join(&split_name);
    let per = options.shard_trajectories.max(1);
    // The index marks a finished folder: drop it until this run has finished.
    let index_path = dir.join("index.json");
    match std::fs::remove_file(&index_path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => {
            return Err(PrepareError::Shard {
                path: index_path,
                message: e.to_string(),
            });
        }
    }
    // The full-train weights the deployed model uses, beside the shards.
    let weights_path = dir.join(WEIGHTS_FILE);
    match &options.kinematic {
        Some(k) => {
            std::fs::create_dir_all(&dir).map_err(|e| PrepareError::Shard {
                path: dir.clone(),
                message: e.to_string(),
            })?;
            crate::atomic::write_atomic(&weights_path, k.full()).map_err(|e| {
                PrepareError::Shard {
                    path: weights_path.clone(),
                    message: e.to_string(),
                }
            })?;
        }
        None => match std::fs::remove_file(&weights_path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(PrepareError::Shard {
                    path: weights_path,
                    message: e.to_string(),
                });
            }
        },
    }
    let mut index = Index {
        dataset: dataset.clone(),
        setting: options.setting.to_string(),
        guidance: options.guidance.to_string(),
        split: split_name,
        crop: options.crop,
        obs_stride: options.obs_stride,
        shards: Vec::new(),
        trajectories: kept.len(),
        observed_frames: 0,
        predicted_frames: 0,
        skipped,
    };
    for (k, chunk) in kept.chunks(per).enumerate() {
        let name = format!("shard-{k:05}.safetensors");
        let path = dir.join(&name);
        let frame = chunk[0].frame;
        if let Some(t) = chunk.iter().find(|t| t.frame != frame) {
            return Err(PrepareError::Frame(FrameError {
                trajectory: t.id.to_string(),
                index: 0,
                message: "a shard's trajectories must share one frame size".to_string(),
            }));
        }
        let meta = ShardMeta {
            dataset: dataset.clone(),
            setting: options.setting.to_string(),
            guidance: options.guidance.to_string(),
            crop: options.crop,
            obs_stride: options.obs_stride,
            frame_width: frame.width(),
            frame_height: frame.height(),
            extrapolator: Extrapolator::default().name().to_string(),
            trajectories: chunk.iter().map(|t| t.id.to_string()).collect(),
            kinematic: options.kinematic.as_ref().map(|k| k.record().clone()),
        };
        for t in chunk {
            // Sizes follow from the labels alone.
            if let Ok(s) = t.split(options.setting) {
                index.observed_frames += kept_frames(s.n_obs, options.obs_stride).len();
                index.predicted_frames += s.n_pred;
            }
        }
        if read_shard_meta(&path).as_ref() != Some(&meta) {
            let records = chunk
                .par_iter()
                .map(|t| {
                    let r = record(t, options, source)?;
                    progress(1);
                    Ok(r)
                })
                .collect::<Result<Vec<_>, PrepareError>>()?;
            let records: Vec<Record> = records.into_iter().flatten().collect();
            write_shard(&path, &meta, &records)?;
        } else {
            progress(chunk.len());
        }
        index.shards.push(name);
    }
    write_json(&index_path, &index)?;
    Ok(index)
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use safetensors::SafeTensors;
    use sutureformer_core::geometry::FrameSize;
    use sutureformer_synth::{CountInterval, SceneConfig};

    use super::*;
    use crate::dataset::{Label, TrajectoryId};
    use crate::frames::{PngFrames, SynthFrames, TrajectoryFrames};
    use crate::synthetic::{self as synth, Frames};

    #[test]
    fn kept_frames_by_hand() {
        assert_eq!(kept_frames(10, 3), [0, 3, 6, 9]);
        assert_eq!(kept_frames(8, 3), [0, 3, 6, 7]);
        assert_eq!(kept_frames(7, 3), [0, 3, 6]);
        assert_eq!(kept_frames(4, 1), [0, 1, 2, 3]);
        assert_eq!(kept_frames(3, 0), [0, 1, 2]);
        assert_eq!(kept_frames(5, 100), [0, 4]);
        assert_eq!(kept_frames(1, 3), [0]);
        assert!(kept_frames(0, 3).is_empty());
    }

    #[test]
    fn guidance_tensor_names() {
        let names: Vec<String> = Extrapolator::ALL
            .into_iter()
            .map(guidance_tensor_name)
            .collect();
        assert_eq!(
            names,
            [
                "guidance_hold",
                "guidance_constant_velocity",
                "guidance_quadratic",
                "guidance_circle"
            ]
        );
    }

    fn record_record() -> KinematicRecord {
        KinematicRecord {
            weights: WEIGHTS_FILE.into(),
            weights_sha256: "00".repeat(32),
            lambda: Some(0.1),
            folds: 2,
            fold_rule: FOLD_RULE.into(),
            fold_patients: vec![vec!["a".into()], vec!["b".into()]],
            fold_lambdas: vec![0.1, 1.0],
            fold_val_ade: vec![3.0, 4.0],
            fold_sha256: vec!["11".repeat(32), "22".repeat(32)],
        }
    }

    #[test]
    fn guidance_weights_by_patient_fold() {
        let g = KinematicGuidance::new(
            b"full".to_vec(),
            vec![b"fold0".to_vec(), b"fold1".to_vec()],
            BTreeMap::from([("a".into(), 0), ("b".into(), 1), ("c".into(), 7)]),
            record_record(),
        );
        assert_eq!(g.weights_for("a"), b"fold0");
        assert_eq!(g.weights_for("b"), b"fold1");
        // A fold it does not have, a patient outside train: the full weights.
        assert_eq!(g.weights_for("c"), b"full");
        assert_eq!(g.weights_for("val-patient"), b"full");
        assert_eq!(g.full(), b"full");
        assert_eq!(g.record(), &record_record());
    }

    /// A record of `n_obs` kept frames and `n_pred` predicted ones, crop 2, values from
    /// `seed`.
    fn hand_record(id: &str, n_obs: usize, n_pred: usize, seed: f32) -> Record {
        let pairs = |n: usize, k: f32| (0..2 * n).map(|i| seed + k * i as f32).collect::<Vec<_>>();
        Record {
            id: id.into(),
            obs_crops: (0..n_obs * 16)
                .map(|i| (i as u8).wrapping_add(seed as u8))
                .collect(),
            obs_coords: pairs(n_obs, 0.01),
            obs_frame_index: (0..n_obs as i64).map(|i| 2 * i).collect(),
            pred_coords: pairs(n_pred, 0.02),
            pred_conf: vec![0.5; n_pred],
            pred_is_kf: (0..n_pred).map(|k| u8::from(k + 1 == n_pred)).collect(),
            transitions: (0..n_pred)
                .map(|k| Transition {
                    action: k as u8,
                    magnitude: 0.25,
                    reward: -1.0,
                    done: k + 1 == n_pred,
                    ..Transition::default()
                })
                .collect(),
            test_guidance: pairs(n_pred, 0.03),
            guidance: std::array::from_fn(|e| pairs(n_pred, 0.1 * e as f32)),
            guidance_kinematic: None,
        }
    }

    fn meta(ids: &[&str]) -> ShardMeta {
        ShardMeta {
            dataset: "tiny".into(),
            setting: "kf3".into(),
            guidance: "window".into(),
            crop: 2,
            obs_stride: 2,
            frame_width: 64,
            frame_height: 48,
            extrapolator: "quadratic".into(),
            trajectories: ids.iter().map(|s| s.to_string()).collect(),
            kinematic: None,
        }
    }

    fn f32s(bytes: &[u8]) -> Vec<f32> {
        bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }

    fn i64s(bytes: &[u8]) -> Vec<i64> {
        bytes
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }

    #[test]
    fn a_written_shard_reads_back() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("kf3-window/train/shard-00000.safetensors");
        let records = [hand_record("p/a", 3, 2, 1.0), hand_record("p/b", 2, 4, 5.0)];
        let m = meta(&["p/a", "p/b"]);
        write_shard(&path, &m, &records).unwrap();
        assert_eq!(read_shard_meta(&path), Some(m.clone()));
        let bytes = std::fs::read(&path).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let shape = |name: &str| st.tensor(name).unwrap().shape().to_vec();
        assert_eq!(shape("obs_crops"), [5, 4, 2, 2]);
        assert_eq!(shape("obs_coords"), [5, 2]);
        assert_eq!(shape("pred_coords"), [6, 2]);
        assert_eq!(shape("guidance_circle"), [6, 2]);
        assert_eq!(shape("done"), [6]);
        assert!(st.tensor("guidance_kinematic").is_err());
        let data = |name: &str| st.tensor(name).unwrap().data().to_vec();
        assert_eq!(i64s(&data("obs_offsets")), [0, 3, 5]);
        assert_eq!(i64s(&data("pred_offsets")), [0, 2, 6]);
        assert_eq!(i64s(&data("obs_frame_index")), [0, 2, 4, 0, 2]);
        assert_eq!(data("expert_action"), [0, 1, 0, 1, 2, 3]);
        assert_eq!(data("done"), [0, 1, 0, 0, 0, 1]);
        assert_eq!(data("pred_is_kf"), [0, 1, 0, 0, 0, 1]);
        assert_eq!(f32s(&data("reward")), [-1.0; 6]);
        let want: Vec<f32> = records.iter().flat_map(|r| r.guidance[1].clone()).collect();
        assert_eq!(f32s(&data("guidance_constant_velocity")), want);
        let crops: Vec<u8> = records.iter().flat_map(|r| r.obs_crops.clone()).collect();
        assert_eq!(data("obs_crops"), crops);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o644);
        }

        // With the kinematic guidance on every row and its record.
        let mut with = records.clone();
        for r in &mut with {
            r.guidance_kinematic = Some(vec![0.5; 2 * r.n_pred()]);
        }
        let mut mk = m.clone();
        mk.kinematic = Some(record_record());
        write_shard(&path, &mk, &with).unwrap();
        assert_eq!(read_shard_meta(&path), Some(mk.clone()));
        // ... on some rows only, or without the record: refused naming the shard.
        with[1].guidance_kinematic = None;
        let e = write_shard(&path, &mk, &with).unwrap_err();
        assert!(
            matches!(&e, PrepareError::Shard { path: p, message } if p == &path && message.contains("every row")),
            "{e}"
        );
        with[1].guidance_kinematic = Some(vec![0.5; 8]);
        let e = write_shard(&path, &m, &with).unwrap_err();
        assert!(matches!(e, PrepareError::Shard { .. }), "{e}");
        // A record whose sizes disagree with its tensors' shapes.
        let mut bad = records.clone();
        bad[0].obs_crops.pop();
        assert!(matches!(
            write_shard(&path, &m, &bad),
            Err(PrepareError::Shard { .. })
        ));
    }

    #[test]
    fn unreadable_shards_have_no_metadata() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.safetensors");
        assert_eq!(read_shard_meta(&p), None);
        std::fs::write(&p, b"short").unwrap();
        assert_eq!(read_shard_meta(&p), None);
        // A header length far beyond the file.
        std::fs::write(&p, u64::MAX.to_le_bytes()).unwrap();
        assert_eq!(read_shard_meta(&p), None);
        // A valid safetensors file without our key.
        let data = [0u8; 4];
        let view = TensorView::new(Dtype::F32, vec![1], &data).unwrap();
        safetensors::serialize_to_file([("x", view)], None, &p).unwrap();
        assert_eq!(read_shard_meta(&p), None);
    }

    /// Writes RGB bytes equal to the frame index into every crop.
    struct Constant;
    struct ConstantFrames;
    impl FrameSource for Constant {
        fn open<'a>(
            &'a self,
            _: &'a Trajectory,
        ) -> Result<Box<dyn TrajectoryFrames + 'a>, FrameError> {
            Ok(Box::new(ConstantFrames))
        }
    }
    impl TrajectoryFrames for ConstantFrames {
        fn rgb_crop(
            &mut self,
            index: usize,
            _: i64,
            _: i64,
            crop: usize,
            out: &mut [u8],
        ) -> Result<(), FrameError> {
            out[..3 * crop * crop].fill(index as u8 + 1);
            Ok(())
        }
    }

    /// 10 frames on a 101x51 frame, keyframes 0, 3, 6, 9 (kf3 observes 0..=6), the tip at
    /// `(10 i, 50 - 5 i)`.
    fn hand_trajectory() -> Trajectory {
        Trajectory {
            id: TrajectoryId {
                patient: "p".into(),
                trajectory: "t".into(),
            },
            dir: PathBuf::new(),
            frame: FrameSize::new(101, 51).unwrap(),
            labels: (0..10)
                .map(|i| Label {
                    frame_file: String::new(),
                    x: 10 * i,
                    y: 50 - 5 * i,
                    is_keyframe: i % 3 == 0,
                    confidence: if i % 3 == 0 { 1.0 } else { 0.5 },
                    frame_index: None,
                    truth: None,
                    tip_visible: None,
                })
                .collect(),
        }
    }

    fn options(stride: usize) -> Options {
        Options {
            setting: Setting::Kf3,
            guidance: GuidanceMode::Window,
            crop: 4,
            shard_trajectories: 2,
            obs_stride: stride,
            kinematic: None,
        }
    }

    #[test]
    fn a_record_holds_the_kept_crops_and_every_target() {
        let t = hand_trajectory();
        let r = record(&t, &options(3), &Constant).unwrap().unwrap();
        assert_eq!(r.id, "p/t");
        assert_eq!((r.n_obs(), r.n_pred()), (3, 3));
        assert_eq!(r.obs_frame_index, [0, 3, 6]);
        // Normalised: x / 100, y / 50.
        let want = [0.0, 1.0, 0.3, 0.7, 0.6, 0.4];
        for (a, b) in r.obs_coords.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{:?}", r.obs_coords);
        }
        let want = [0.7, 0.3, 0.8, 0.2, 0.9, 0.1];
        for (a, b) in r.pred_coords.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{:?}", r.pred_coords);
        }
        assert_eq!(r.pred_conf, [0.5, 0.5, 1.0]);
        assert_eq!(r.pred_is_kf, [0, 0, 1]);
        assert_eq!(r.transitions.len(), 3);
        assert!(r.transitions[2].done && !r.transitions[1].done);
        // Each kept crop: 3 RGB planes of its source frame's bytes, then guidance.
        let plane = 16;
        assert_eq!(r.obs_crops.len(), 3 * 4 * plane);
        for (k, &i) in [0usize, 3, 6].iter().enumerate() {
            let crop = &r.obs_crops[k * 4 * plane..(k + 1) * 4 * plane];
            assert!(
                crop[..3 * plane].iter().all(|&v| v == i as u8 + 1),
                "frame {i}"
            );
        }
        // Hold's guidance is the last observed point; the default extrapolator's is the
        // test guidance.
        let hold = Extrapolator::ALL
            .iter()
            .position(|&e| e == Extrapolator::Hold)
            .unwrap();
        for p in r.guidance[hold].chunks_exact(2) {
            assert!((p[0] - 0.6).abs() < 1e-6 && (p[1] - 0.4).abs() < 1e-6);
        }
        let quadratic = Extrapolator::ALL
            .iter()
            .position(|&e| e == Extrapolator::default())
            .unwrap();
        assert_eq!(r.test_guidance, r.guidance[quadratic]);
        assert_eq!(r.guidance_kinematic, None);
        // The stride drops crops, nothing else.
        let full = record(&t, &options(1), &Constant).unwrap().unwrap();
        assert_eq!(full.obs_frame_index, [0, 1, 2, 3, 4, 5, 6]);
        assert_eq!(
            (&full.pred_coords, &full.transitions, &full.guidance),
            (&r.pred_coords, &r.transitions, &r.guidance)
        );
        assert_eq!(
            &full.obs_crops[6 * 4 * plane..],
            &r.obs_crops[2 * 4 * plane..],
            "frame 6 has the same guidance channel under both strides"
        );
        // A setting that skips the trajectory.
        let mut kf6 = options(1);
        kf6.setting = Setting::Kf6;
        assert_eq!(record(&t, &kf6, &Constant).unwrap(), None);
    }

    fn tiny_dataset(out: &Path, frames: Frames) -> Dataset {
        let options = synth::Options {
            out: out.to_path_buf(),
            patients: 2,
            trajectories_per_patient: 1,
            seed: 6,
            config: SceneConfig {
                width: 160,
                height: 120,
                frames: CountInterval::new(20, 24),
                ..SceneConfig::default()
            },
            frames,
        };
        synth::generate(&options, &|| {}).unwrap();
        Dataset::open(out, None).unwrap()
    }

    #[test]
    fn prepare_split_writes_resumes_and_rewrites_on_a_new_stride() {
        let (a, b, out) = (
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
        );
        let data = tiny_dataset(a.path(), Frames::None);
        let generator = synth::generator_of(data.manifest().unwrap())
            .unwrap()
            .unwrap();
        let rendered = SynthFrames::new(generator);
        let done = AtomicUsize::new(0);
        let progress = |n: usize| {
            done.fetch_add(n, Ordering::Relaxed);
        };
        let mut opts = options(2);
        opts.shard_trajectories = 1;
        let e =
            prepare_split(&data, None, &options(0), &rendered, out.path(), &progress).unwrap_err();
        assert!(
            matches!(
                e,
                PrepareError::Option {
                    name: "obs_stride",
                    ..
                }
            ),
            "{e}"
        );
        let index = prepare_split(&data, None, &opts, &rendered, out.path(), &progress).unwrap();
        assert_eq!(done.load(Ordering::Relaxed), 2);
        let dir = out.path().join("kf3-window/all");
        assert_eq!(
            index.shards,
            ["shard-00000.safetensors", "shard-00001.safetensors"]
        );
        assert_eq!((index.trajectories, index.split.as_str()), (2, "all"));
        assert_eq!(index.dataset, "synthetic-seed6");
        assert!(index.skipped.is_empty());
        let mut observed = 0;
        let mut predicted = 0;
        for (r, shard) in data.select(None).unwrap().iter().zip(&index.shards) {
            let t = data.load(r, false).unwrap();
            let s = t.split(Setting::Kf3).unwrap();
            observed += kept_frames(s.n_obs, 2).len();
            predicted += s.n_pred;
            let m = read_shard_meta(&dir.join(shard)).unwrap();
            assert_eq!(m.trajectories, [t.id.to_string()]);
            assert_eq!(
                (m.crop, m.obs_stride, m.frame_width, m.frame_height),
                (4, 2, 160, 120)
            );
        }
        assert_eq!(
            (index.observed_frames, index.predicted_frames),
            (observed, predicted)
        );
        let on_disk: Index =
            serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
        assert_eq!(on_disk, index);
        assert!(!dir.join(WEIGHTS_FILE).exists());

        // A re-run keeps the shards (same bytes) and reports them done.
        let shard0 = dir.join(&index.shards[0]);
        let bytes = std::fs::read(&shard0).unwrap();
        let modified = std::fs::metadata(&shard0).unwrap().modified().unwrap();
        done.store(0, Ordering::Relaxed);
        assert_eq!(
            prepare_split(&data, None, &opts, &rendered, out.path(), &progress).unwrap(),
            index
        );
        assert_eq!(done.load(Ordering::Relaxed), 2);
        assert_eq!(
            std::fs::metadata(&shard0).unwrap().modified().unwrap(),
            modified
        );
        // The same shards from the PNG frames of the same dataset.
        let png_data = tiny_dataset(b.path(), Frames::Png);
        let png_out = tempfile::tempdir().unwrap();
        prepare_split(&png_data, None, &opts, &PngFrames, png_out.path(), &|_| {}).unwrap();
        assert!(
            std::fs::read(
                png_out
                    .path()
                    .join("kf3-window/all/shard-00000.safetensors")
            )
            .unwrap()
                == bytes
        );
        // Another stride: the shard's metadata differs, so it is rewritten.
        opts.obs_stride = 3;
        prepare_split(&data, None, &opts, &rendered, out.path(), &|_| {}).unwrap();
        assert_eq!(read_shard_meta(&shard0).unwrap().obs_stride, 3);
        assert!(std::fs::read(&shard0).unwrap() != bytes);
        // An unknown split is the dataset's refusal.
        let e =
            prepare_split(&data, Some("dev"), &opts, &rendered, out.path(), &|_| {}).unwrap_err();
        assert!(
            matches!(e, PrepareError::Dataset(DatasetError::UnknownSplit { .. })),
            "{e}"
        );
    }

    #[test]
    fn a_truncated_shard_is_not_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("shard-00000.safetensors");
        let records = [hand_record("p/a", 3, 2, 1.0), hand_record("p/b", 2, 4, 5.0)];
        let m = meta(&["p/a", "p/b"]);
        write_shard(&path, &m, &records).unwrap();
        assert_eq!(read_shard_meta(&path), Some(m.clone()));
        let bytes = std::fs::read(&path).unwrap();
        // Cut anywhere in the data section (the header intact): not a shard to keep.
        for cut in [bytes.len() - 1, bytes.len() - 100, bytes.len() / 2] {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            assert_eq!(read_shard_meta(&path), None, "cut at {cut}");
        }
        // One byte too many is not it either.
        let mut longer = bytes.clone();
        longer.push(0);
        std::fs::write(&path, &longer).unwrap();
        assert_eq!(read_shard_meta(&path), None);
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(read_shard_meta(&path), Some(m));
    }
}
