//! `sutureformer predict`: one clip in (the embedded default clip, a dataset's
//! trajectory or a loose clip), the predicted needle-tip path out as `prediction.json`,
//! `overlay.png` and `clip.gif` (the prediction itself is `sutureformer-eval`'s
//! [`driver`](sutureformer_eval::driver)).

use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;
use sutureformer_bundle::Bundle;
use sutureformer_core::geometry::{FrameSize, PixelPoint};
use sutureformer_core::metrics::Protocol;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::{Dataset, write_json};
use sutureformer_data::source::{Source, SourceError};
use sutureformer_eval::driver::{
    BASELINE, Backend, Comparison, ModelInfo, Options, PredictError, Prediction, predict,
};

use crate::args;
use crate::draw::figure;
use crate::error::Error;

/// The embedded default clip (`sutureformer-assets`), as a clip source.
pub fn embedded_source() -> Result<Source, SourceError> {
    let clip = sutureformer_assets::default_clip().map_err(|e| SourceError::Synth {
        what: "the embedded default clip".to_string(),
        message: e.to_string(),
    })?;
    Source::generated(
        clip,
        sutureformer_assets::CLIP_SEED,
        sutureformer_assets::CLIP_PATIENT,
        sutureformer_assets::CLIP_TRAJECTORY,
    )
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
    #[arg(long, requires = "data", value_parser = args::frame_size)]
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
    #[arg(long, default_value = "native", value_parser = args::choice::<Backend>(Backend::NAMES))]
    pub backend: Backend,
    /// Evaluation setting (kf6 or kf3); default: the model's. Must be the model's.
    #[arg(long, value_parser = args::setting)]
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
pub fn predict_clip(args: &Args) -> Result<Summary, Error> {
    let start = Instant::now();
    let source = match (&args.data, &args.trajectory, &args.frames, &args.labels) {
        (Some(data), Some(id), _, _) => {
            let mut dataset = Dataset::open(data, None)?;
            if let Some(f) = args.frame_size {
                dataset = dataset.with_frame_size(f)?;
            }
            Source::from_dataset(&dataset, id)?
        }
        (_, _, Some(frames), Some(labels)) => Source::loose(frames, labels)?,
        _ => embedded_source()?,
    };
    let folder;
    let embedded;
    let bundle: &Bundle = match &args.model {
        Some(dir) => {
            folder = sutureformer_eval::bundle::Bundle::open(dir)?;
            &folder
        }
        None => {
            embedded =
                sutureformer_assets::default_model().map_err(|source| PredictError::Bundle {
                    model: "embedded".to_string(),
                    source,
                })?;
            &embedded
        }
    };
    let stand_in = sutureformer_assets::is_stand_in(bundle);
    let options = Options {
        setting: args.setting,
        backend: args.backend,
        live: args.live,
    };
    let p = predict(&source, bundle, &options)?;
    let doc = Document::new(&source, &p, stand_in);
    let files: Vec<PathBuf> = OUTPUTS.iter().map(|f| args.out.join(f)).collect();
    write_json(&files[0], &doc)?;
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
    let img = figure::overlay_image(&source, &p, &footer)?;
    figure::write_png(&files[1], &img)?;
    figure::write_gif(&files[2], &source, &p)?;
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

/// Runs `sutureformer predict` and prints its summary.
pub fn run(args: &Args) -> Result<(), Error> {
    let summary = predict_clip(args)?;
    match args.format {
        SummaryFormat::Text => print!("{}", summary.text()),
        SummaryFormat::Json => println!("{}", serde_json::to_string(&summary)?),
    }
    Ok(())
}
