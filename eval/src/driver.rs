//! The per-trajectory prediction driver that `predict`, `render` and the streaming
//! front ends share: one clip in, a bundle's predicted needle-tip path out (method.md §6),
//! with the quadratic baseline and the trajectory's metrics (§10).
//!
//! The observation ends on the setting's K-th keyframe (§2); each observed frame's input is
//! core's crop and guidance channel in the model's guidance mode (§4); the backend is the
//! native runtime or tract on the bundle's ONNX graphs, both driven by core's rollout, so
//! the two differ only by floating-point reassociation inside the graphs.
//!
//! Live mode ([`Options::live`]) streams the clip through a `causal` model (core's
//! [`Session`]) and predicts at every frame from the third on, from the points observed up
//! to that frame only, to the end of the clip. Its prediction at the K-th keyframe is the
//! ordinary one: a stream's `z_ctx` equals a full encode bit for bit.

use std::time::Instant;

use serde::Serialize;
use sutureformer_bundle::Bundle;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::metrics::{self, Protocol, Scores};
use sutureformer_core::model::{Model, Runtime, kept_frame};
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::observe::Pixels;
use sutureformer_core::rollout::{self, Encode, Policy};
use sutureformer_core::session::{Session, Tip};
use sutureformer_core::split::Setting;

use sutureformer_data::source::{Source, SourceError};

use crate::observations::{Labelled, observations};

/// The blue path of the figure: the reference extrapolator.
pub const BASELINE: Extrapolator = Extrapolator::Quadratic;

/// The first frame (0-based) at which live mode predicts: the third.
pub const LIVE_FIRST_FRAME: usize = 2;

/// Which runtime runs the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// core's native runtime (`weights.safetensors`).
    #[default]
    Native,
    /// tract on the bundle's `encoder.onnx` and `policy.onnx`.
    Onnx,
}

sutureformer_data::choices!(Backend { Native => "native", Onnx => "onnx" });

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
    /// The backend's name.
    pub fn backend_name(&self) -> &'static str {
        self.backend.name()
    }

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

/// [`observations`] of a clip, its crops cut from [`Source::crop`].
fn clip_observations(
    source: &Source,
    track: &Labelled,
    n_obs: usize,
    frames: &[usize],
    mode: GuidanceMode,
    crop: usize,
) -> Result<Vec<f32>, PredictError> {
    let mut window = Vec::new();
    observations(
        track,
        n_obs,
        frames,
        mode,
        crop,
        |k, tip, rgb| Ok(source.crop(k, tip, crop, &mut window, rgb)?),
        runtime_error(source, "the observation"),
    )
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
    let track = Labelled::of(&source.trajectory);
    let n_obs = split.n_obs;
    let kept: Vec<usize> = (0..n_obs)
        .filter(|&k| kept_frame(k, n_obs, model.obs_stride()))
        .collect();
    let images = clip_observations(source, &track, n_obs, &kept, model.guidance(), model.crop())?;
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

/// Core's whole prediction on any backend (method.md §6): encode the observation
/// (`images` of the `observed` points' frames), then roll the policy out from the last
/// observed point toward `goals`, one point per goal into `path`. The one rollout driver
/// of `predict`, `render` and `eval`.
pub fn encode_and_roll_out<B>(
    backend: &mut B,
    images: &[f32],
    observed: &[Point],
    goals: &[Point],
    path: &mut [Point],
) -> Result<(), <B as Policy>::Error>
where
    B: Encode<Error = <B as Policy>::Error> + Policy,
{
    let start = observed.last().copied().unwrap_or_default();
    let mut z = vec![0.0f32; backend.z_len()];
    backend.encode(images, observed, &mut z)?;
    rollout::rollout_with_goals(backend, &z, start, goals, path)
}

/// [`encode_and_roll_out`] of a clip's [`ModelInputs`].
fn run_backend<B>(backend: &mut B, inputs: &ModelInputs) -> Result<Vec<Point>, String>
where
    B: Encode<Error = <B as Policy>::Error> + Policy,
    <B as Policy>::Error: std::fmt::Display,
{
    if inputs.observed.is_empty() {
        return Err("no observed point".to_string());
    }
    let mut positions = vec![Point::default(); inputs.goals.len()];
    encode_and_roll_out(
        backend,
        &inputs.images,
        &inputs.observed,
        &inputs.goals,
        &mut positions,
    )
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
    let track = Labelled::of(&source.trajectory);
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

/// Live mode: every frame through core's streaming [`Session`], a prediction after each
/// from the third on.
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
    let rgb_len = 3 * crop * crop;
    // Every frame's crop first: decoding or rendering frames is not the model's time.
    let mut window = Vec::new();
    let mut crops = vec![0u8; n * rgb_len];
    for (t, out) in crops.chunks_exact_mut(rgb_len).enumerate() {
        source.crop(t, track.pixels[t], crop, &mut window, out)?;
    }
    let start = Instant::now();
    let err = runtime_error(source, "the stream");
    // core's streaming session, the one the page's Predictor and the firmware drive.
    let mut session = Session::new(model, n).map_err(&err)?;
    let mut steps = Vec::new();
    for (t, chw) in crops.chunks_exact(rgb_len).enumerate() {
        let (x, y) = track.pixels[t];
        let tip = Tip {
            x,
            y,
            confidence: track.confidence[t],
            is_keyframe: track.is_keyframe[t],
        };
        session
            .push(model, frame, tip, Pixels::Crop(chw))
            .map_err(&err)?;
        let horizon = n - 1 - t;
        if t < LIVE_FIRST_FRAME || horizon == 0 {
            continue;
        }
        let mut goals = vec![Point::default(); horizon];
        let mut positions = vec![Point::default(); horizon];
        session
            .predict(model, guide, &mut goals, &mut positions)
            .map_err(&err)?;
        let baseline = extrapolate(&track.normalized[..=t], frame, horizon).map_err(&err)?;
        steps.push(LiveStep {
            frame: t,
            predicted: to_pixels(frame, &positions),
            baseline: to_pixels(frame, &baseline),
        });
    }
    Ok((steps, start.elapsed().as_secs_f64()))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use sutureformer_synth::{CountInterval, Generator, SceneConfig};

    use super::*;

    fn golden(name: &str) -> crate::bundle::Bundle {
        crate::bundle::Bundle::open(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../tests/golden")
                .join(name),
        )
        .unwrap()
    }

    /// A generated 160x120 clip of 20 to 24 frames.
    fn clip() -> Source {
        let config = SceneConfig {
            width: 160,
            height: 120,
            frames: CountInterval::new(20, 24),
            ..SceneConfig::default()
        };
        let generator = Generator::new(config, 31).unwrap();
        Source::generated(generator.clip(1, 0), 31, 1, 0).unwrap()
    }

    fn px(v: &[(f64, f64)]) -> Vec<PixelPoint> {
        v.iter().map(|&(x, y)| PixelPoint::new(x, y)).collect()
    }

    fn hand_prediction() -> Prediction {
        Prediction {
            model: ModelInfo {
                name: "m".into(),
                setting: "kf3".into(),
                guidance_mode: "window".into(),
                extrapolator: "quadratic".into(),
                obs_stride: 1,
                backend: Backend::Native,
            },
            setting: Setting::Kf3,
            frame: FrameSize::new(101, 101).unwrap(),
            observed: px(&[(0.0, 0.0), (5.0, 0.0)]),
            truth: px(&[(0.0, 0.0), (10.0, 0.0), (20.0, 0.0)]),
            is_keyframe: vec![false, true, true],
            // 3, 4 and 0 px off.
            predicted: px(&[(0.0, 3.0), (10.0, 4.0), (20.0, 0.0)]),
            baseline: px(&[(0.0, 0.0), (10.0, 0.0), (20.0, 0.0)]),
            live: Vec::new(),
            model_seconds: 0.0,
        }
    }

    #[test]
    fn scores_and_comparisons_by_hand() {
        let p = hand_prediction();
        assert_eq!(p.n_obs(), 2);
        // Dense: ADE 7/3, FDE 0; every coupling pairs (10, 4) with a point 4 or more away.
        let s = p.score(&p.predicted, Protocol::Dense).unwrap();
        assert!(
            (s.ade - 7.0 / 3.0).abs() < 1e-12 && s.fde == 0.0 && s.fd == Some(4.0),
            "{s:?}"
        );
        // Keyframe: frames 1 and 2 only.
        let s = p.score(&p.predicted, Protocol::Keyframe).unwrap();
        assert_eq!((s.ade, s.fde, s.fd), (2.0, 0.0, Some(4.0)));
        let c = p.compare(Protocol::Keyframe).unwrap();
        assert_eq!(
            c.model,
            ScoresOut {
                ade: 2.0,
                fde: 0.0,
                fd: Some(4.0)
            }
        );
        assert_eq!(
            (c.baseline.ade, c.baseline.fde, c.baseline.fd),
            (0.0, 0.0, Some(0.0))
        );
        // A path of another length, an empty one, NaN: no score, no panic.
        assert_eq!(p.score(&p.predicted[..2], Protocol::Dense), None);
        assert_eq!(p.score(&[], Protocol::Dense), None);
        assert_eq!(
            p.score(
                &px(&[(f64::NAN, 0.0), (1.0, 1.0), (2.0, 2.0)]),
                Protocol::Dense
            ),
            None
        );
        // No predicted keyframe: the keyframe protocol scores nothing.
        let mut none = hand_prediction();
        none.is_keyframe = vec![false; 3];
        assert_eq!(none.compare(Protocol::Keyframe), None);
        assert!(none.compare(Protocol::Dense).is_some());
        // One scored frame: no Fréchet distance.
        none.is_keyframe[2] = true;
        assert_eq!(
            none.score(&none.predicted, Protocol::Keyframe).unwrap().fd,
            None
        );
    }

    #[test]
    fn backend_names() {
        for b in [Backend::Native, Backend::Onnx] {
            assert_eq!(b.name().parse(), Ok(b));
        }
        assert_eq!(Backend::default(), Backend::Native);
        assert_eq!(
            "tract".parse::<Backend>().unwrap_err(),
            "\"tract\": expected one of native, onnx"
        );
        assert_eq!(serde_json::to_string(&Backend::Onnx).unwrap(), "\"onnx\"");
    }

    #[test]
    fn a_prediction_covers_the_setting_and_its_baseline_is_the_guidance() {
        let source = clip();
        let bundle = golden("student-window");
        let p = predict(&source, &bundle, &Options::default()).unwrap();
        let split = source.trajectory.split(Setting::Kf3).unwrap();
        assert_eq!(p.setting, Setting::Kf3);
        assert_eq!((p.n_obs(), p.truth.len()), (split.n_obs, split.n_pred));
        assert_eq!(
            (p.predicted.len(), p.baseline.len()),
            (split.n_pred, split.n_pred)
        );
        assert_eq!(p.is_keyframe.len(), split.n_pred);
        assert!(p.is_keyframe.contains(&true));
        assert!(p.live.is_empty() && p.model_seconds >= 0.0);
        assert_eq!(p.frame, source.frame_size());
        assert!(p.predicted.iter().all(|q| q.is_finite()));
        for (t, l) in p.truth.iter().zip(&source.trajectory.labels[split.n_obs..]) {
            assert!((t.x - l.x as f64).abs() < 1e-3 && (t.y - l.y as f64).abs() < 1e-3);
        }
        assert_eq!(
            p.model,
            ModelInfo {
                name: "golden-student-window".into(),
                setting: "kf3".into(),
                guidance_mode: "window".into(),
                extrapolator: "quadratic".into(),
                obs_stride: 1,
                backend: Backend::Native,
            }
        );
        assert_eq!(p.model.backend_name(), "native");
        // The bundle's guidance is the quadratic baseline: the model's goals are the blue
        // path.
        let inputs = model_inputs(&source, &bundle).unwrap();
        assert_eq!(to_pixels(inputs.frame, &inputs.goals), p.baseline);
        assert_eq!(inputs.kept, (0..split.n_obs).collect::<Vec<_>>());
        assert_eq!(inputs.observed.len(), split.n_obs);
        assert_eq!(inputs.is_keyframe.iter().filter(|&&k| k).count(), 3);
        // Deterministic.
        assert_eq!(
            predict(&source, &bundle, &Options::default())
                .unwrap()
                .predicted,
            p.predicted
        );
        // The comparison scores both paths.
        let c = p.compare(Protocol::Dense).unwrap();
        assert!(c.model.ade.is_finite() && c.baseline.ade.is_finite());
    }

    #[test]
    fn a_strided_model_is_fed_only_its_kept_frames() {
        let source = clip();
        let bundle = golden("student-causal-s3");
        let inputs = model_inputs(&source, &bundle).unwrap();
        let n = inputs.observed.len();
        let want: Vec<usize> = (0..n).filter(|&k| k % 3 == 0 || k + 1 == n).collect();
        assert_eq!(inputs.kept, want);
        let crop = bundle.manifest().crop_size;
        let plane = 4 * crop * crop;
        assert_eq!(inputs.images.len(), n * plane);
        let mut rgb = vec![0u8; 3 * crop * crop];
        for (k, image) in inputs.images.chunks_exact(plane).enumerate() {
            if inputs.kept.contains(&k) {
                let l = &source.trajectory.labels[k];
                source
                    .crop(k, (l.x, l.y), crop, &mut Vec::new(), &mut rgb)
                    .unwrap();
                let scaled: Vec<f32> = rgb.iter().map(|&b| f32::from(b) / 255.0).collect();
                assert!(image[..3 * crop * crop] == scaled[..], "frame {k}");
            } else {
                assert!(image.iter().all(|&v| v == 0.0), "frame {k} is dropped");
            }
        }
        assert_eq!(
            predict(&source, &bundle, &Options::default())
                .unwrap()
                .model
                .obs_stride,
            3
        );
    }

    #[test]
    fn live_mode_predicts_every_frame_and_agrees_at_the_kth_keyframe() {
        let source = clip();
        let bundle = golden("student-causal");
        let once = predict(&source, &bundle, &Options::default()).unwrap();
        let live = predict(
            &source,
            &bundle,
            &Options {
                live: true,
                ..Options::default()
            },
        )
        .unwrap();
        let n = source.len();
        let frames: Vec<usize> = live.live.iter().map(|s| s.frame).collect();
        assert_eq!(frames, (LIVE_FIRST_FRAME..n - 1).collect::<Vec<_>>());
        for s in &live.live {
            assert_eq!(s.predicted.len(), n - 1 - s.frame);
            assert_eq!(s.baseline.len(), n - 1 - s.frame);
        }
        // A stream's z_ctx equals a full encode bit for bit.
        assert_eq!(live.predicted, once.predicted);
        assert_eq!(live.baseline, once.baseline);
        let at_k = live
            .live
            .iter()
            .find(|s| s.frame + 1 == once.n_obs())
            .unwrap();
        assert_eq!(at_k.baseline, once.baseline);
    }

    #[test]
    fn refusals_name_the_model_the_setting_and_the_mode() {
        let source = clip();
        let window = golden("student-window");
        let e = predict(
            &source,
            &window,
            &Options {
                setting: Some(Setting::Kf6),
                ..Options::default()
            },
        )
        .unwrap_err();
        assert!(
            matches!(&e, PredictError::SettingMismatch { model, trained: Setting::Kf3, requested: Setting::Kf6 }
                if model == "golden-student-window"),
            "{e}"
        );
        let live = Options {
            live: true,
            ..Options::default()
        };
        let e = predict(&source, &window, &live).unwrap_err();
        assert!(
            matches!(&e, PredictError::Live(m) if m.contains("causal-guidance")),
            "{e}"
        );
        let causal = golden("student-causal");
        let e = predict(
            &source,
            &causal,
            &Options {
                backend: Backend::Onnx,
                ..live
            },
        )
        .unwrap_err();
        assert!(
            matches!(&e, PredictError::Live(m) if m.contains("native runtime only")),
            "{e}"
        );
        // Too few keyframes for the setting.
        let mut few = clip();
        for l in &mut few.trajectory.labels[1..] {
            l.is_keyframe = false;
        }
        let e = predict(&few, &window, &Options::default()).unwrap_err();
        assert!(
            matches!(&e, PredictError::Skipped { trajectory, setting: Setting::Kf3, .. } if trajectory == "001/000"),
            "{e}"
        );
        assert!(matches!(
            model_inputs(&few, &window),
            Err(PredictError::Skipped { .. })
        ));
        #[cfg(not(feature = "onnx"))]
        {
            let e = predict(
                &source,
                &window,
                &Options {
                    backend: Backend::Onnx,
                    ..Options::default()
                },
            )
            .unwrap_err();
            assert!(
                matches!(&e, PredictError::Runtime { what: "the model", message, .. } if message.contains("no tract backend")),
                "{e}"
            );
        }
    }
}
