//! `sutureformer predict`: one clip in, the predicted needle-tip path out (method.md §6),
//! with the quadratic baseline and the trajectory's metrics (§10).
//!
//! The observation ends on the setting's K-th keyframe (§2); each observed frame's input is
//! core's crop and guidance channel in the model's guidance mode (§4); the backend is the
//! native runtime or tract on the bundle's ONNX graphs, both driven by core's rollout, so
//! the two differ only by floating-point reassociation inside the graphs.
//!
//! Live mode ([`Options::live`]) streams the clip through a `causal` model (core's
//! [`Stream`]) and predicts at every frame from the third on, from the points observed up
//! to that frame only, to the end of the clip. Its prediction at the K-th keyframe is the
//! ordinary one: a stream's `z_ctx` equals a full encode bit for bit.

use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;
use sutureformer_bundle::Bundle;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::metrics::{self, Protocol, Scores};
use sutureformer_core::model::{Model, Runtime, Stream, kept_frame};
use sutureformer_core::observe::{GuidanceMode, Track, observation};
use sutureformer_core::rollout::{self, Encode, Policy};
use sutureformer_core::split::Setting;

use crate::source::{Source, SourceError};

/// The blue path of the figure: the reference extrapolator.
pub const BASELINE: Extrapolator = Extrapolator::Quadratic;

/// The first frame (0-based) at which live mode predicts: the third.
pub const LIVE_FIRST_FRAME: usize = 2;

/// Which runtime runs the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// core's native runtime (`weights.safetensors`).
    #[default]
    Native,
    /// tract on the bundle's `encoder.onnx` and `policy.onnx`.
    Onnx,
}

/// A prediction that cannot be made, naming what is wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PredictError {
    /// The clip is unusable.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The model bundle is unusable.
    #[error("model {model}: {source}")]
    Bundle {
        /// The model's name.
        model: String,
        /// What is wrong.
        #[source]
        source: sutureformer_bundle::BundleError,
    },
    /// The model was trained for another setting.
    #[error(
        "model {model} was trained for {trained}, not {requested}: pass a {requested} model with --model, or --setting {trained}"
    )]
    SettingMismatch {
        /// The model's name.
        model: String,
        /// Its setting.
        trained: Setting,
        /// The requested setting.
        requested: Setting,
    },
    /// The setting cannot split the clip.
    #[error("trajectory {trajectory}: cannot predict under {setting}: {reason}")]
    Skipped {
        /// The trajectory id.
        trajectory: String,
        /// The setting.
        setting: Setting,
        /// Why.
        reason: String,
    },
    /// Live mode needs what this model or backend lacks.
    #[error("--live: {0}")]
    Live(String),
    /// The runtime rejected the inputs.
    #[error("trajectory {trajectory}: {what}: {message}")]
    Runtime {
        /// The trajectory id.
        trajectory: String,
        /// What was running.
        what: &'static str,
        /// The runtime's message.
        message: String,
    },
}

/// Options of one prediction.
#[derive(Debug, Clone, Copy, Default)]
pub struct Options {
    /// The setting; `None`: the model's. A model for another setting is refused.
    pub setting: Option<Setting>,
    /// The runtime.
    pub backend: Backend,
    /// Stream the clip and predict at every frame from the third on.
    pub live: bool,
}

/// What the model is, as recorded with a prediction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelInfo {
    /// The bundle's name.
    pub name: String,
    /// Its setting.
    pub setting: String,
    /// Its guidance mode.
    pub guidance_mode: String,
    /// Its test-time extrapolator.
    pub extrapolator: String,
    /// Its observation stride.
    pub obs_stride: usize,
    /// The runtime that ran it.
    pub backend: Backend,
}

impl ModelInfo {
    /// The record of `bundle` run on `backend`.
    pub fn of(bundle: &Bundle, backend: Backend) -> Self {
        let m = bundle.manifest();
        Self {
            name: m.name.clone(),
            setting: bundle.setting().to_string(),
            guidance_mode: bundle.guidance().to_string(),
            extrapolator: bundle.guide_name().to_string(),
            obs_stride: bundle.obs_stride(),
            backend,
        }
    }
}

/// The streamed prediction made at one frame (live mode).
#[derive(Debug, Clone, PartialEq)]
pub struct LiveStep {
    /// The frame (0-based index in the clip) whose arrival it follows; it predicts frames
    /// `frame + 1 ..` to the end of the clip.
    pub frame: usize,
    /// The model's prediction, pixels.
    pub predicted: Vec<PixelPoint>,
    /// The baseline's, pixels.
    pub baseline: Vec<PixelPoint>,
}

/// One trajectory's prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The model.
    pub model: ModelInfo,
    /// The setting.
    pub setting: Setting,
    /// The clip's frame size.
    pub frame: FrameSize,
    /// Observed tip pixels, frames `0..n_obs` (the annotation).
    pub observed: Vec<PixelPoint>,
    /// True tip pixels of the predicted frames `n_obs..` (the annotation).
    pub truth: Vec<PixelPoint>,
    /// Which predicted frames are keyframes.
    pub is_keyframe: Vec<bool>,
    /// The model's prediction of frames `n_obs..`, pixels.
    pub predicted: Vec<PixelPoint>,
    /// The baseline's ([`BASELINE`]), pixels.
    pub baseline: Vec<PixelPoint>,
    /// Live mode's per-frame predictions (empty otherwise).
    pub live: Vec<LiveStep>,
    /// Seconds spent in the model (encoding and rollouts), not counting frame decoding.
    pub model_seconds: f64,
}

/// ADE, FDE and FD of the model and the baseline under one protocol.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Comparison {
    /// The model's scores.
    pub model: ScoresOut,
    /// The baseline's.
    pub baseline: ScoresOut,
}

/// [`Scores`] for output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScoresOut {
    /// Average displacement error, pixels.
    pub ade: f64,
    /// Final displacement error, pixels.
    pub fde: f64,
    /// Discrete Fréchet distance, pixels (`null` with one scored frame).
    pub fd: Option<f64>,
}

impl From<Scores> for ScoresOut {
    fn from(s: Scores) -> Self {
        Self {
            ade: s.ade,
            fde: s.fde,
            fd: s.fd,
        }
    }
}

impl Prediction {
    /// Frames observed.
    pub fn n_obs(&self) -> usize {
        self.observed.len()
    }

    /// The scores of a predicted path against the truth.
    pub fn score(&self, path: &[PixelPoint], protocol: Protocol) -> Option<Scores> {
        let mut row = vec![0.0; path.len().max(1)];
        metrics::score(path, &self.truth, &self.is_keyframe, protocol, &mut row).ok()
    }

    /// Model and baseline scores under `protocol` (`None` when it scores no frame).
    pub fn compare(&self, protocol: Protocol) -> Option<Comparison> {
        Some(Comparison {
            model: self.score(&self.predicted, protocol)?.into(),
            baseline: self.score(&self.baseline, protocol)?.into(),
        })
    }
}

fn runtime_error<'a, E: std::fmt::Display>(
    source: &'a Source,
    what: &'static str,
) -> impl Fn(E) -> PredictError + 'a {
    move |e| PredictError::Runtime {
        trajectory: source.trajectory.id.to_string(),
        what,
        message: e.to_string(),
    }
}

/// The labelled track of a clip: integer pixels, confidences and normalised points.
struct Labelled {
    pixels: Vec<(i64, i64)>,
    confidence: Vec<f32>,
    normalized: Vec<Point>,
    is_keyframe: Vec<bool>,
}

fn track_of(source: &Source) -> Labelled {
    let t = &source.trajectory;
    let pixels: Vec<(i64, i64)> = t.labels.iter().map(|l| (l.x, l.y)).collect();
    Labelled {
        confidence: t.labels.iter().map(|l| l.confidence as f32).collect(),
        is_keyframe: t.labels.iter().map(|l| l.is_keyframe).collect(),
        normalized: pixels
            .iter()
            .map(|&(x, y)| t.frame.to_normalized(PixelPoint::new(x as f64, y as f64)))
            .collect(),
        pixels,
    }
}

/// The `[T, 4, S, S]` observation of frames `0..n_obs` (only `frames`' entries are
/// filled; the rest stay zero): each frame's crop around its tip and its guidance channel
/// drawn from the track's points `0..n_obs` in `mode`.
fn observations(
    source: &Source,
    track: &Labelled,
    n_obs: usize,
    frames: &[usize],
    mode: GuidanceMode,
    crop: usize,
) -> Result<Vec<f32>, PredictError> {
    let plane = 4 * crop * crop;
    let mut images = vec![0.0f32; n_obs * plane];
    let t = Track {
        points: &track.pixels[..n_obs],
        confidence: &track.confidence[..n_obs],
    };
    let mut chunks: Vec<(usize, &mut [f32])> = images.chunks_exact_mut(plane).enumerate().collect();
    chunks.retain(|(k, _)| frames.contains(k));
    chunks.into_par_iter().try_for_each_init(
        || (vec![0u8; 3 * crop * crop], Vec::new()),
        |(rgb, window), (k, out)| -> Result<(), PredictError> {
            source.crop(k, track.pixels[k], crop, window, rgb)?;
            observation(rgb, t, k, mode, crop, out)
                .map_err(runtime_error(source, "the observation"))
        },
    )?;
    Ok(images)
}

/// What a bundle's model is fed for one prediction of a clip under the bundle's setting:
/// exactly the inputs [`predict`] gives the runtime (without `--live`).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInputs {
    /// `[n_obs, 4, S, S]` observations; only the [`kept`](Self::kept) frames are filled
    /// (the rest stay zero and are skipped by the model's stride).
    pub images: Vec<f32>,
    /// The observed frames the model's stride keeps.
    pub kept: Vec<usize>,
    /// The observed points, normalised.
    pub observed: Vec<Point>,
    /// Their keyframe flags.
    pub is_keyframe: Vec<bool>,
    /// The bundle's guidance for the predicted frames, normalised.
    pub goals: Vec<Point>,
    /// The clip's frame size.
    pub frame: FrameSize,
}

/// The inputs of `bundle`'s model for `source` (see [`ModelInputs`]).
pub fn model_inputs(source: &Source, bundle: &Bundle) -> Result<ModelInputs, PredictError> {
    let name = || bundle.manifest().name.clone();
    let traj = &source.trajectory;
    let setting = bundle.setting();
    let split = traj
        .split(setting)
        .map_err(|reason| PredictError::Skipped {
            trajectory: traj.id.to_string(),
            setting,
            reason: reason.to_string(),
        })?;
    let model = bundle.native().map_err(|source| PredictError::Bundle {
        model: name(),
        source,
    })?;
    let guide = bundle.guide().map_err(|source| PredictError::Bundle {
        model: name(),
        source,
    })?;
    let track = track_of(source);
    let n_obs = split.n_obs;
    let kept: Vec<usize> = (0..n_obs)
        .filter(|&k| kept_frame(k, n_obs, model.obs_stride()))
        .collect();
    let images = observations(source, &track, n_obs, &kept, model.guidance(), model.crop())?;
    let observed = track.normalized[..n_obs].to_vec();
    let is_keyframe = track.is_keyframe[..n_obs].to_vec();
    let mut goals = vec![Point::default(); split.n_pred];
    guide
        .goals(&observed, &is_keyframe, traj.frame, &mut goals)
        .map_err(runtime_error(source, "the guidance"))?;
    Ok(ModelInputs {
        images,
        kept,
        observed,
        is_keyframe,
        goals,
        frame: traj.frame,
    })
}

fn to_pixels(frame: FrameSize, points: &[Point]) -> Vec<PixelPoint> {
    points.iter().map(|&p| frame.to_pixels(p)).collect()
}

/// Runs core's whole prediction on any backend: encode the observation, then roll out
/// toward the inputs' goals (method.md §6).
fn run_backend<B>(backend: &mut B, inputs: &ModelInputs) -> Result<Vec<Point>, String>
where
    B: Encode<Error = <B as Policy>::Error> + Policy,
    <B as Policy>::Error: std::fmt::Display,
{
    let mut z = vec![0.0f32; backend.z_len()];
    let mut positions = vec![Point::default(); inputs.goals.len()];
    let start = *inputs
        .observed
        .last()
        .ok_or_else(|| "no observed point".to_string())?;
    backend
        .encode(&inputs.images, &inputs.observed, &mut z)
        .map_err(|e| e.to_string())?;
    rollout::rollout_with_goals(backend, &z, start, &inputs.goals, &mut positions)
        .map_err(|e| e.to_string())?;
    Ok(positions)
}

fn extrapolate(
    observed: &[Point],
    frame: FrameSize,
    n: usize,
) -> Result<Vec<Point>, sutureformer_core::Error> {
    let mut out = vec![Point::default(); n];
    BASELINE.extrapolate(observed, frame, &mut out)?;
    Ok(out)
}

/// Predicts `source` with `bundle` (method.md §6) and scores it.
pub fn predict(
    source: &Source,
    bundle: &Bundle,
    options: &Options,
) -> Result<Prediction, PredictError> {
    let name = bundle.manifest().name.clone();
    let setting = options.setting.unwrap_or(bundle.setting());
    if setting != bundle.setting() {
        return Err(PredictError::SettingMismatch {
            model: name,
            trained: bundle.setting(),
            requested: setting,
        });
    }
    let traj = &source.trajectory;
    let split = traj
        .split(setting)
        .map_err(|reason| PredictError::Skipped {
            trajectory: traj.id.to_string(),
            setting,
            reason: reason.to_string(),
        })?;
    let model = bundle.native().map_err(|source| PredictError::Bundle {
        model: name.clone(),
        source,
    })?;
    let frame = traj.frame;
    let track = track_of(source);
    let (n_obs, n_pred) = (split.n_obs, split.n_pred);
    let observed_norm = &track.normalized[..n_obs];
    let baseline =
        extrapolate(observed_norm, frame, n_pred).map_err(runtime_error(source, "the baseline"))?;

    let mut live = Vec::new();
    let model_seconds;
    let predicted = if options.live {
        if options.backend != Backend::Native {
            return Err(PredictError::Live(
                "streams with the native runtime only; drop --backend onnx".to_string(),
            ));
        }
        let guide = bundle.guide().map_err(|source| PredictError::Bundle {
            model: name.clone(),
            source,
        })?;
        let (steps, seconds) = stream(source, &track, &model, &guide)?;
        model_seconds = seconds;
        live = steps;
        live.iter()
            .find(|s| s.frame + 1 == n_obs)
            .map(|s| s.predicted.clone())
            .ok_or_else(|| {
                PredictError::Live(format!(
                    "the K-th keyframe is frame {}; live predictions start at frame {}",
                    n_obs - 1,
                    LIVE_FIRST_FRAME
                ))
            })?
    } else {
        let inputs = model_inputs(source, bundle)?;
        let start = Instant::now();
        let points = match options.backend {
            Backend::Native => {
                let mut scratch = vec![0.0f32; model.scratch_len(n_obs)];
                let mut rt = Runtime::new(&model, &mut scratch);
                run_backend(&mut rt, &inputs)
            }
            Backend::Onnx => onnx(bundle, &inputs),
        }
        .map_err(runtime_error(source, "the model"))?;
        model_seconds = start.elapsed().as_secs_f64();
        to_pixels(frame, &points)
    };
    Ok(Prediction {
        model: ModelInfo::of(bundle, options.backend),
        setting,
        frame,
        observed: to_pixels(frame, observed_norm),
        truth: to_pixels(frame, &track.normalized[n_obs..]),
        is_keyframe: traj.labels[n_obs..].iter().map(|l| l.is_keyframe).collect(),
        predicted,
        baseline: to_pixels(frame, &baseline),
        live,
        model_seconds,
    })
}

#[cfg(feature = "onnx")]
fn onnx(bundle: &Bundle, inputs: &ModelInputs) -> Result<Vec<Point>, String> {
    let mut backend = crate::bundle::onnx_backend(bundle).map_err(|e| e.to_string())?;
    run_backend(&mut backend, inputs)
}

#[cfg(not(feature = "onnx"))]
fn onnx(_: &Bundle, _: &ModelInputs) -> Result<Vec<Point>, String> {
    Err("this build has no tract backend (the cli's `onnx` feature is off)".to_string())
}

/// Live mode: every frame through a [`Stream`], a rollout after each from the third on.
fn stream(
    source: &Source,
    track: &Labelled,
    model: &Model<'_>,
    guide: &Guide<'_>,
) -> Result<(Vec<LiveStep>, f64), PredictError> {
    if model.guidance() != GuidanceMode::Causal {
        return Err(PredictError::Live(format!(
            "streaming needs a causal-guidance model; this one is {} (predict without --live)",
            model.guidance()
        )));
    }
    let n = source.len();
    let frame = source.frame_size();
    let crop = model.crop();
    let plane = 4 * crop * crop;
    let every: Vec<usize> = (0..n).collect();
    // In causal mode frame t draws the points 0..=t whatever the observation's length,
    // so one pass over the whole clip gives every frame's input.
    let images = observations(source, track, n, &every, GuidanceMode::Causal, crop)?;
    let start = Instant::now();
    let err = runtime_error(source, "the stream");
    let mut memory = vec![0.0f32; model.stream_len(n)];
    let mut stream = Stream::new(model, n, &mut memory).map_err(&err)?;
    let mut scratch = vec![0.0f32; model.step_scratch_len()];
    let mut steps = Vec::new();
    for (t, image) in images.chunks_exact(plane).enumerate() {
        stream.push(image, track.normalized[t]).map_err(&err)?;
        let horizon = n - 1 - t;
        if t < LIVE_FIRST_FRAME || horizon == 0 {
            continue;
        }
        let z = stream.z_ctx().ok_or(sutureformer_core::Error::TooFew {
            what: "streamed frames",
            needed: 1,
            found: 0,
        });
        let z = z.map_err(&err)?;
        let observed = &track.normalized[..=t];
        let mut goals = vec![Point::default(); horizon];
        let mut positions = vec![Point::default(); horizon];
        let mut policy = Runtime::new(model, &mut scratch);
        rollout::rollout(
            &mut policy,
            z,
            observed,
            &track.is_keyframe[..=t],
            frame,
            guide,
            &mut goals,
            &mut positions,
        )
        .map_err(&err)?;
        let baseline = extrapolate(observed, frame, horizon).map_err(&err)?;
        steps.push(LiveStep {
            frame: t,
            predicted: to_pixels(frame, &positions),
            baseline: to_pixels(frame, &baseline),
        });
    }
    Ok((steps, start.elapsed().as_secs_f64()))
}

/// One point of a path in `prediction.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PathPoint {
    /// Frame index within the clip (0-based).
    pub frame: usize,
    /// Pixels, x to the right.
    pub x: f64,
    /// Pixels, y down.
    pub y: f64,
}

fn path_points(first: usize, points: &[PixelPoint]) -> Vec<PathPoint> {
    points
        .iter()
        .enumerate()
        .map(|(i, p)| PathPoint {
            frame: first + i,
            x: p.x,
            y: p.y,
        })
        .collect()
}

/// The clip, as recorded in `prediction.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClipInfo {
    /// Where it came from, in words.
    pub origin: String,
    /// Its trajectory id.
    pub id: String,
    /// Frame width, pixels.
    pub frame_width: u32,
    /// Frame height, pixels.
    pub frame_height: u32,
    /// Frames in the clip.
    pub frames: usize,
}

/// A live-mode prediction in `prediction.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveOut {
    /// The last observed frame.
    pub frame: usize,
    /// The model's prediction of the following frames.
    pub predicted: Vec<PathPoint>,
    /// The baseline's.
    pub baseline: Vec<PathPoint>,
}

/// The contents of `prediction.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Document {
    /// The model.
    pub model: ModelInfo,
    /// Whether the model is a random-weight stand-in (a golden bundle).
    pub stand_in: bool,
    /// The setting.
    pub setting: String,
    /// The clip.
    pub clip: ClipInfo,
    /// Observed path, frames `0..n_obs`.
    pub observed: Vec<PathPoint>,
    /// The model's prediction, frames `n_obs..`.
    pub predicted: Vec<PathPoint>,
    /// The true path (the annotation) of the predicted frames.
    pub truth: Vec<PathPoint>,
    /// Frames of `truth` that are keyframes (the keyframe protocol scores these).
    pub keyframes: Vec<usize>,
    /// The baseline's name.
    pub baseline_method: String,
    /// The baseline's prediction.
    pub baseline: Vec<PathPoint>,
    /// Scores under the keyframe protocol (method.md §10).
    pub keyframe: Option<Comparison>,
    /// Scores under the dense protocol.
    pub dense: Option<Comparison>,
    /// Live mode: the prediction after every frame from the third on.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub live: Vec<LiveOut>,
    /// Seconds spent in the model.
    pub model_seconds: f64,
}

impl Document {
    /// The document of a prediction on `source`.
    pub fn new(source: &Source, p: &Prediction, stand_in: bool) -> Self {
        let n_obs = p.n_obs();
        Self {
            model: p.model.clone(),
            stand_in,
            setting: p.setting.to_string(),
            clip: ClipInfo {
                origin: source.origin.to_string(),
                id: source.trajectory.id.to_string(),
                frame_width: p.frame.width(),
                frame_height: p.frame.height(),
                frames: source.len(),
            },
            observed: path_points(0, &p.observed),
            predicted: path_points(n_obs, &p.predicted),
            truth: path_points(n_obs, &p.truth),
            keyframes: p
                .is_keyframe
                .iter()
                .enumerate()
                .filter(|(_, k)| **k)
                .map(|(i, _)| n_obs + i)
                .collect(),
            baseline_method: BASELINE.to_string(),
            baseline: path_points(n_obs, &p.baseline),
            keyframe: p.compare(Protocol::Keyframe),
            dense: p.compare(Protocol::Dense),
            live: p
                .live
                .iter()
                .map(|s| LiveOut {
                    frame: s.frame,
                    predicted: path_points(s.frame + 1, &s.predicted),
                    baseline: path_points(s.frame + 1, &s.baseline),
                })
                .collect(),
            model_seconds: p.model_seconds,
        }
    }
}

/// How `predict` prints its summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SummaryFormat {
    /// Lines for a person.
    #[default]
    Text,
    /// One JSON object.
    Json,
}

fn parse_setting(s: &str) -> Result<Setting, String> {
    s.parse()
        .map_err(|e: sutureformer_core::Error| e.to_string())
}

/// The arguments of `sutureformer predict`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Output folder: prediction.json, overlay.png and clip.gif.
    #[arg(long, default_value = "sutureformer-out")]
    pub out: PathBuf,
    /// Dataset root in the reference layout (with --trajectory); default: the embedded
    /// synthetic clip.
    #[arg(long, requires = "trajectory", conflicts_with_all = ["frames", "labels"])]
    pub data: Option<PathBuf>,
    /// The dataset's trajectory, <patient>/<trajectory>.
    #[arg(long, requires = "data")]
    pub trajectory: Option<String>,
    /// Frame size WxH for a dataset that records it nowhere.
    #[arg(long, requires = "data", value_parser = crate::dataset::parse_frame_size)]
    pub frame_size: Option<FrameSize>,
    /// A loose clip's folder of PNG or JPEG frames (with --labels).
    #[arg(long, requires = "labels")]
    pub frames: Option<PathBuf>,
    /// The loose clip's labels file (reference format; frame_file relative to --frames).
    #[arg(long, requires = "frames")]
    pub labels: Option<PathBuf>,
    /// Model bundle folder; default: the bundle compiled into this binary (the trained
    /// kf6 student, models/student-kf6).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The runtime.
    #[arg(long, value_enum, default_value_t = Backend::Native)]
    pub backend: Backend,
    /// Evaluation setting (kf6 or kf3); default: the model's. Must be the model's.
    #[arg(long, value_parser = parse_setting)]
    pub setting: Option<Setting>,
    /// Predict after every frame from the third on (streaming; causal models, native
    /// runtime), so clip.gif shows the prediction moving.
    #[arg(long)]
    pub live: bool,
    /// How to print the summary.
    #[arg(long, value_enum, default_value_t = SummaryFormat::Text)]
    pub format: SummaryFormat,
}

/// What `predict` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The model.
    pub model: ModelInfo,
    /// Whether it is a random-weight stand-in.
    pub stand_in: bool,
    /// The setting.
    pub setting: String,
    /// The clip.
    pub clip: ClipInfo,
    /// Observed frames.
    pub n_obs: usize,
    /// Predicted frames.
    pub n_pred: usize,
    /// Keyframe-protocol scores.
    pub keyframe: Option<Comparison>,
    /// Dense-protocol scores.
    pub dense: Option<Comparison>,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Seconds in the model.
    pub model_seconds: f64,
    /// Seconds for the whole command.
    pub total_seconds: f64,
}

/// The names of the files `predict` writes.
pub const OUTPUTS: [&str; 3] = ["prediction.json", "overlay.png", "clip.gif"];

/// Runs `sutureformer predict`: the prediction, its three files, the summary.
pub fn run(args: &Args) -> Result<Summary, Box<dyn std::error::Error>> {
    let start = Instant::now();
    let source = match (&args.data, &args.trajectory, &args.frames, &args.labels) {
        (Some(data), Some(id), _, _) => {
            let mut dataset = crate::dataset::Dataset::open(data, None)?;
            if let Some(f) = args.frame_size {
                dataset = dataset.with_frame_size(f)?;
            }
            Source::from_dataset(&dataset, id)?
        }
        (_, _, Some(frames), Some(labels)) => Source::loose(frames, labels)?,
        _ => Source::embedded()?,
    };
    let folder;
    let embedded;
    let bundle: &Bundle = match &args.model {
        Some(dir) => {
            folder = crate::bundle::Bundle::open(dir)?;
            &folder
        }
        None => {
            embedded = crate::embedded::default_model().map_err(|source| PredictError::Bundle {
                model: "embedded".to_string(),
                source,
            })?;
            &embedded
        }
    };
    let stand_in = crate::embedded::is_stand_in(bundle);
    let options = Options {
        setting: args.setting,
        backend: args.backend,
        live: args.live,
    };
    let p = predict(&source, bundle, &options)?;
    let doc = Document::new(&source, &p, stand_in);
    let files: Vec<PathBuf> = OUTPUTS.iter().map(|f| args.out.join(f)).collect();
    crate::dataset::write_json(&files[0], &doc)?;
    let mut footer = vec![format!(
        "{} | {} | {}, {} runtime | frame {} of {}",
        source.trajectory.id,
        p.setting,
        p.model.name,
        p.model.backend_name(),
        p.n_obs(),
        source.len()
    )];
    if stand_in {
        footer.push("stand-in model: random weights, not trained".to_string());
    }
    let img = crate::figure::overlay_image(&source, &p, &footer)?;
    crate::figure::write_png(&files[1], &img)?;
    crate::figure::write_gif(&files[2], &source, &p)?;
    Ok(Summary {
        model: doc.model,
        stand_in,
        setting: doc.setting,
        clip: doc.clip,
        n_obs: p.n_obs(),
        n_pred: p.predicted.len(),
        keyframe: doc.keyframe,
        dense: doc.dense,
        files,
        model_seconds: p.model_seconds,
        total_seconds: start.elapsed().as_secs_f64(),
    })
}

impl ModelInfo {
    /// The backend's name.
    pub fn backend_name(&self) -> &'static str {
        match self.backend {
            Backend::Native => "native",
            Backend::Onnx => "onnx",
        }
    }
}

impl Summary {
    /// The summary for a person.
    pub fn text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "clip: {} ({}, {}x{}, {} frames)",
            self.clip.origin,
            self.clip.id,
            self.clip.frame_width,
            self.clip.frame_height,
            self.clip.frames
        );
        let _ = writeln!(
            s,
            "model: {} ({}, {} guidance, {} extrapolator, {} runtime)",
            self.model.name,
            self.model.setting,
            self.model.guidance_mode,
            self.model.extrapolator,
            self.model.backend_name()
        );
        if self.stand_in {
            let _ = writeln!(
                s,
                "  note: a stand-in with random weights until the trained student is bundled; its path means nothing"
            );
        }
        let _ = writeln!(
            s,
            "observed frames 0..={}, predicted {} frames ({})",
            self.n_obs.saturating_sub(1),
            self.n_pred,
            self.setting
        );
        if let Some(k) = &self.keyframe {
            let fd = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.1}"));
            let _ = writeln!(s, "keyframe protocol   ADE px   FDE px    FD px");
            for (name, sc) in [("model", k.model), ("quadratic", k.baseline)] {
                let _ = writeln!(
                    s,
                    "  {name:<17} {:>6.1}   {:>6.1}   {:>6}",
                    sc.ade,
                    sc.fde,
                    fd(sc.fd)
                );
            }
        }
        let names: Vec<String> = self.files.iter().map(|f| f.display().to_string()).collect();
        let _ = writeln!(s, "wrote {}", names.join(", "));
        let _ = writeln!(
            s,
            "time: {:.2} s (model {:.3} s)",
            self.total_seconds, self.model_seconds
        );
        s
    }
}
