//! `sutureformer prepare`: the training-tensor shards of data-format.md §4.
//!
//! For every selected trajectory the setting does not skip: the observed frames' `u8`
//! crops with the guidance channel (`[F,4,S,S]`), their normalised coordinates, the
//! predicted frames' ground truth, confidence and keyframe flags, the expert actions,
//! magnitudes, rewards and done flags, and the default extrapolator's test guidance — all
//! computed by `sutureformer-core`, so training and inference cannot drift apart.
//!
//! Layout: `<out>/<setting>-<guidance>/<split>/shard-NNNNN.safetensors`, a fixed number of
//! trajectories per shard (so a re-run knows which shard holds which trajectories), and
//! `index.json` beside the shards. A shard is written to a temporary name and renamed; a
//! re-run keeps every shard whose header matches what it would write, so an interrupted
//! run resumes. At most one shard is held in memory.
//!
//! The safetensors `__metadata__` holds one key, `sutureformer`, whose value is a JSON
//! object (`dataset`, `setting`, `guidance`, `crop`, `frame_width`, `frame_height`,
//! `extrapolator`, `trajectories`: the `"<patient>/<trajectory>"` of each row). One key
//! keeps the header bytes deterministic (the container's metadata map has no fixed order).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use safetensors::{Dtype, tensor::TensorView};
use serde::{Deserialize, Serialize};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::Point;
use sutureformer_core::observe::{GuidanceMode, Track, crop_rgb, observation_u8, window_to_chw};
use sutureformer_core::reward::{Transition, expert_transitions};
use sutureformer_core::split::Setting;
use sutureformer_synth::{Clip, Generator};

use crate::dataset::{Dataset, DatasetError, Trajectory, TrajectoryRef, write_json};
use crate::synth;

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
    #[error("trajectory {trajectory}, frame {index}: {message}")]
    Frame {
        /// The trajectory id.
        trajectory: String,
        /// Index of the frame within the trajectory.
        index: usize,
        /// What went wrong.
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

/// Where the RGB crops come from.
pub trait FrameSource: Sync {
    /// Opens the frames of one trajectory.
    fn open<'a>(
        &'a self,
        t: &'a Trajectory,
    ) -> Result<Box<dyn TrajectoryFrames + 'a>, PrepareError>;
}

/// The frames of one trajectory.
pub trait TrajectoryFrames {
    /// Writes the `3×S×S` CHW RGB crop of frame `index`, centred on `(cx, cy)`.
    fn rgb_crop(
        &mut self,
        index: usize,
        cx: i64,
        cy: i64,
        crop: usize,
        out: &mut [u8],
    ) -> Result<(), PrepareError>;
}

/// Reads frames from the PNG files the labels name.
#[derive(Debug, Clone, Copy, Default)]
pub struct PngFrames;

struct PngTrajectory<'a>(&'a Trajectory);

impl FrameSource for PngFrames {
    fn open<'a>(
        &'a self,
        t: &'a Trajectory,
    ) -> Result<Box<dyn TrajectoryFrames + 'a>, PrepareError> {
        Ok(Box::new(PngTrajectory(t)))
    }
}

impl TrajectoryFrames for PngTrajectory<'_> {
    fn rgb_crop(
        &mut self,
        index: usize,
        cx: i64,
        cy: i64,
        crop: usize,
        out: &mut [u8],
    ) -> Result<(), PrepareError> {
        let t = self.0;
        let err = |message: String| PrepareError::Frame {
            trajectory: t.id.to_string(),
            index,
            message,
        };
        let path = t.dir.join(&t.labels[index].frame_file);
        let img = image::open(&path)
            .map_err(|e| err(format!("{}: {e}", path.display())))?
            .into_rgb8();
        if img.dimensions() != (t.frame.width(), t.frame.height()) {
            return Err(err(format!(
                "{} is {}x{}, the trajectory declares {}x{}",
                path.display(),
                img.width(),
                img.height(),
                t.frame.width(),
                t.frame.height()
            )));
        }
        crop_rgb(img.as_raw(), t.frame, cx, cy, crop, out).map_err(|e| err(e.to_string()))
    }
}

/// Renders crops of a synthetic dataset on demand with its generator, without rendering
/// whole frames; the bytes equal those of the PNG frames `synth --frames png` writes.
pub struct SynthFrames {
    generator: Generator,
}

impl SynthFrames {
    /// A source for the dataset the generator made.
    pub fn new(generator: Generator) -> Self {
        Self { generator }
    }
}

struct SynthTrajectory<'a> {
    t: &'a Trajectory,
    clip: Clip,
    window: Vec<u8>,
}

impl FrameSource for SynthFrames {
    fn open<'a>(
        &'a self,
        t: &'a Trajectory,
    ) -> Result<Box<dyn TrajectoryFrames + 'a>, PrepareError> {
        let (p, k) = synth::parse_id(&t.id).ok_or_else(|| PrepareError::Frame {
            trajectory: t.id.to_string(),
            index: 0,
            message: "not a generator id (<patient>/<trajectory> numbers)".to_string(),
        })?;
        let clip = self.generator.clip(p, k);
        let [w, h] = clip.frame_size();
        if (w, h) != (t.frame.width(), t.frame.height()) {
            return Err(PrepareError::Frame {
                trajectory: t.id.to_string(),
                index: 0,
                message: format!(
                    "the generator renders {w}x{h}, the labels declare {}x{}",
                    t.frame.width(),
                    t.frame.height()
                ),
            });
        }
        Ok(Box::new(SynthTrajectory {
            t,
            clip,
            window: Vec::new(),
        }))
    }
}

impl TrajectoryFrames for SynthTrajectory<'_> {
    fn rgb_crop(
        &mut self,
        index: usize,
        cx: i64,
        cy: i64,
        crop: usize,
        out: &mut [u8],
    ) -> Result<(), PrepareError> {
        let err = |message: String| PrepareError::Frame {
            trajectory: self.t.id.to_string(),
            index,
            message,
        };
        let frame = self.t.labels[index].frame_index.unwrap_or(index as u32);
        let half = (crop / 2) as i64;
        self.window.resize(crop * crop * 3, 0);
        let side = u32::try_from(crop).map_err(|e| err(e.to_string()))?;
        self.clip
            .render_window(frame, cx - half, cy - half, side, side, &mut self.window)
            .map_err(|e| err(e.to_string()))?;
        window_to_chw(&self.window, crop, out).map_err(|e| err(e.to_string()))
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
}

/// One trajectory's tensors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    /// `"<patient>/<trajectory>"`.
    pub id: String,
    /// `[n_obs, 4, S, S]` bytes.
    pub obs_crops: Vec<u8>,
    /// `[n_obs, 2]` normalised observed coordinates.
    pub obs_coords: Vec<f32>,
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
}

impl Record {
    /// Number of observed frames.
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
    let plane = 4 * crop * crop;
    let mut obs_crops = vec![0u8; s.n_obs * plane];
    let mut rgb = vec![0u8; 3 * crop * crop];
    let mut frames = source.open(t)?;
    for (i, chunk) in obs_crops.chunks_exact_mut(plane).enumerate() {
        let (x, y) = points[i];
        frames.rgb_crop(i, x, y, crop, &mut rgb)?;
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
    let mut guidance = vec![Point::default(); s.n_pred];
    Extrapolator::default()
        .extrapolate(&obs, t.frame, &mut guidance)
        .map_err(core)?;
    let flat = |v: &[Point]| v.iter().flat_map(|p| [p.x, p.y]).collect::<Vec<f32>>();
    Ok(Some(Record {
        id: key.clone(),
        obs_crops,
        obs_coords: flat(&obs),
        pred_coords: flat(&pred),
        pred_conf,
        pred_is_kf: is_kf.iter().map(|&k| u8::from(k)).collect(),
        transitions,
        test_guidance: flat(&guidance),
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
    /// Frame width of the rows (every row of a shard shares it).
    pub frame_width: u32,
    /// Frame height of the rows.
    pub frame_height: u32,
    /// The extrapolator that made `test_guidance`.
    pub extrapolator: String,
    /// `"<patient>/<trajectory>"` of each row.
    pub trajectories: Vec<String>,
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
    let views = tensors
        .iter()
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

/// Reads the metadata of an existing shard (only its header), or `None` if it cannot.
pub fn read_shard_meta(path: &Path) -> Option<ShardMeta> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).ok()?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len).ok()?;
    let n = usize::try_from(u64::from_le_bytes(len)).ok()?;
    if n > 100_000_000 {
        return None;
    }
    let mut header = vec![0u8; n];
    f.read_exact(&mut header).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&header).ok()?;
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
    /// Shard file names, in order.
    pub shards: Vec<String>,
    /// Rows written.
    pub trajectories: usize,
    /// Observed frames written.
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
    let mut index = Index {
        dataset: dataset.clone(),
        setting: options.setting.to_string(),
        guidance: options.guidance.to_string(),
        split: split_name,
        crop: options.crop,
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
            return Err(PrepareError::Frame {
                trajectory: t.id.to_string(),
                index: 0,
                message: "a shard's trajectories must share one frame size".to_string(),
            });
        }
        let meta = ShardMeta {
            dataset: dataset.clone(),
            setting: options.setting.to_string(),
            guidance: options.guidance.to_string(),
            crop: options.crop,
            frame_width: frame.width(),
            frame_height: frame.height(),
            extrapolator: Extrapolator::default().name().to_string(),
            trajectories: chunk.iter().map(|t| t.id.to_string()).collect(),
        };
        for t in chunk {
            // Sizes follow from the labels alone.
            if let Ok(s) = t.split(options.setting) {
                index.observed_frames += s.n_obs;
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
    write_json(&dir.join("index.json"), &index)?;
    Ok(index)
}
