//! `sutureformer eval`: method.md §10's results table on any dataset — every requested
//! method on every selected trajectory, scored under both protocols.
//!
//! Methods are the non-learned extrapolators (`hold`, `constant-velocity`, `quadratic`,
//! `circle`), the learned `kinematic` predictor (fitted on the dataset's train split) and
//! model bundles (a folder, or a name under `models/`). A bundle runs with
//! its own guidance mode, observation stride and test-time extrapolator, unless
//! [`Guidance`] overrides the extrapolator (the guidance-sensitivity study of §10;
//! `oracle` gives it the true future points, an upper bound no deployment has).
//! Trajectories run in parallel; every result is a pure function of the inputs, so a run
//! is deterministic.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::Serialize;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{PixelPoint, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::metrics::{self, Aggregate, Mean, Protocol, Scores};
use sutureformer_core::model::{Model, Runtime, kept_frame};
use sutureformer_core::rollout::{Encode, Policy, rollout_with_goals};
use sutureformer_core::split::{Setting, Split};

use sutureformer_data::dataset::{Dataset, DatasetError, Trajectory};
use sutureformer_data::frames::{FrameError, FrameSource};

use crate::bundle::{Bundle, BundleError};
pub use crate::driver::Backend;
pub use crate::method::{Method, fit_kinematic, resolve};
use crate::observations::{Labelled, observations};

/// An evaluation that cannot run, naming what is wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A bundle could not be opened or run.
    #[error(transparent)]
    Bundle(#[from] BundleError),
    /// A crop could not be made.
    #[error(transparent)]
    Frames(#[from] FrameError),
    /// A method name is neither an extrapolator nor a bundle.
    #[error(
        "unknown method `{0}`: expected hold, constant-velocity, quadratic, circle, kinematic, a bundle folder, or a bundle name under models/"
    )]
    UnknownMethod(String),
    /// A bundle was trained for the other setting.
    #[error("{method}: the bundle is for {bundle}, the evaluation is {asked}")]
    Setting {
        /// The method as given.
        method: String,
        /// The bundle's setting.
        bundle: Setting,
        /// The requested setting.
        asked: Setting,
    },
    /// A method failed on one trajectory.
    #[error("{method} on {trajectory}: {message}")]
    Run {
        /// The method as given.
        method: String,
        /// `"<patient>/<trajectory>"`.
        trajectory: String,
        /// What went wrong.
        message: String,
    },
    /// No selected trajectory could be scored.
    #[error("no trajectory to score ({skipped} skipped)")]
    Nothing {
        /// How many were skipped.
        skipped: usize,
    },
}

/// The guidance a bundle gets at test time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guidance {
    /// The extrapolator its manifest names.
    Own,
    /// Another extrapolator.
    Extrapolator(Extrapolator),
    /// The learned kinematic predictor's path ([`Options::kinematic`] holds its weights,
    /// fitted on the dataset's `train` split as the `kinematic` method is).
    Kinematic,
    /// The true future points.
    Oracle,
}

impl std::str::FromStr for Guidance {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "oracle" => Ok(Guidance::Oracle),
            "own" => Ok(Guidance::Own),
            "kinematic" => Ok(Guidance::Kinematic),
            other => other
                .parse()
                .map(Guidance::Extrapolator)
                .map_err(|e: sutureformer_core::Error| format!("{e} (or kinematic, oracle, own)")),
        }
    }
}

/// What to evaluate.
pub struct Options<'a> {
    /// The setting.
    pub setting: Setting,
    /// Only this split (every trajectory when `None`).
    pub split: Option<&'a str>,
    /// The guidance bundles get.
    pub guidance: Guidance,
    /// The runtime for bundles.
    pub backend: Backend,
    /// Where bundles' crops come from.
    pub frames: &'a dyn FrameSource,
    /// Whether the frame files must exist (bundles read PNG frames).
    pub check_frames: bool,
    /// The kinematic predictor's weights for [`Guidance::Kinematic`] (see [`fit_kinematic`]).
    pub kinematic: Option<&'a [u8]>,
}

/// One trajectory's scores under both protocols (`None`: the protocol skips it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryScores {
    /// Keyframe protocol.
    pub keyframe: Option<Scores>,
    /// Dense protocol.
    pub dense: Option<Scores>,
}

/// One method's results.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodResult {
    /// The method as given.
    pub name: String,
    /// Mean scores under the keyframe protocol.
    pub keyframe: Mean,
    /// Mean scores under the dense protocol.
    pub dense: Mean,
    /// Per trajectory, in dataset order.
    pub per_trajectory: Vec<(String, TrajectoryScores)>,
}

/// The whole table.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// One entry per method, in the order given.
    pub methods: Vec<MethodResult>,
    /// Trajectories the setting skips, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// A selected trajectory the setting can score.
struct Item {
    trajectory: Trajectory,
    split: Split,
}

/// A bundle's runtime, made once per method and shared by every trajectory.
enum Runner<'b> {
    /// Not a bundle.
    None,
    /// core's native runtime (each trajectory brings its own scratch).
    Native(Box<Model<'b>>),
    /// tract (its optimised plans are shared; each trajectory clones the handle).
    #[cfg(feature = "onnx")]
    Onnx(sutureformer_onnx::OnnxBackend),
}

impl<'b> Runner<'b> {
    fn new(method: &'b Method, backend: Backend) -> Result<Self, EvalError> {
        let Method::Bundle(bundle) = method else {
            return Ok(Runner::None);
        };
        Ok(match backend {
            Backend::Native => Runner::Native(Box::new(bundle.native()?)),
            #[cfg(feature = "onnx")]
            Backend::Onnx => Runner::Onnx(bundle.onnx()?),
            #[cfg(not(feature = "onnx"))]
            Backend::Onnx => {
                return Err(EvalError::Run {
                    method: bundle.manifest().name.clone(),
                    trajectory: "(every trajectory)".to_string(),
                    message: "this build has no tract backend (the `onnx` feature is off)"
                        .to_string(),
                });
            }
        })
    }
}

/// Predicts trajectory `t`'s future with `method`: pixel points, one per predicted frame.
fn predict(
    method: &Method,
    runner: &Runner<'_>,
    name: &str,
    item: &Item,
    options: &Options<'_>,
) -> Result<Vec<PixelPoint>, EvalError> {
    let t = &item.trajectory;
    let s = item.split;
    let run_err = |message: String| EvalError::Run {
        method: name.to_string(),
        trajectory: t.id.to_string(),
        message,
    };
    let observed: Vec<Point> = t
        .pixels(0..s.n_obs)
        .into_iter()
        .map(|p| t.frame.to_normalized(p))
        .collect();
    // The kinematic predictor's path (the `kinematic` method, or a bundle's guidance).
    let kinematic_path = |bytes: &[u8]| -> Result<Vec<Point>, EvalError> {
        let model = Kinematic::from_safetensors(bytes).map_err(|e| run_err(e.to_string()))?;
        let is_kf: Vec<bool> = t.labels[..s.n_obs].iter().map(|l| l.is_keyframe).collect();
        let mut out = vec![Point::default(); s.n_pred];
        model
            .predict(&observed, &is_kf, &[], &mut out)
            .map_err(|e| run_err(e.to_string()))?;
        Ok(out)
    };
    let mut path = vec![Point::default(); s.n_pred];
    match method {
        Method::Extrapolator(e) => e
            .extrapolate(&observed, t.frame, &mut path)
            .map_err(|e| run_err(e.to_string()))?,
        Method::Kinematic(bytes) => path = kinematic_path(bytes)?,
        Method::Bundle(bundle) => {
            let goals =
                match options.guidance {
                    Guidance::Oracle => t
                        .pixels(s.n_obs..s.len())
                        .into_iter()
                        .map(|p| t.frame.to_normalized(p))
                        .collect(),
                    Guidance::Kinematic => kinematic_path(options.kinematic.ok_or_else(|| {
                        run_err("kinematic guidance without fitted weights".into())
                    })?)?,
                    Guidance::Own | Guidance::Extrapolator(_) => {
                        let guide = match options.guidance {
                            Guidance::Extrapolator(e) => Guide::Extrapolator(e),
                            _ => bundle.guide().map_err(|e| run_err(e.to_string()))?,
                        };
                        let is_kf: Vec<bool> =
                            t.labels[..s.n_obs].iter().map(|l| l.is_keyframe).collect();
                        let mut g = vec![Point::default(); s.n_pred];
                        guide
                            .goals(&observed, &is_kf, t.frame, &mut g)
                            .map_err(|e| run_err(e.to_string()))?;
                        g
                    }
                };
            let images = bundle_observations(bundle, item, options.frames)?;
            let start = observed[s.n_obs - 1];
            match runner {
                Runner::Native(model) => {
                    let mut scratch = vec![0.0f32; model.scratch_len(s.n_obs)];
                    let mut rt = Runtime::new(model, &mut scratch);
                    run(&mut rt, &images, &observed, start, &goals, &mut path)
                        .map_err(|e| run_err(e.to_string()))?;
                }
                #[cfg(feature = "onnx")]
                Runner::Onnx(onnx) => {
                    let mut onnx = onnx.clone();
                    run(&mut onnx, &images, &observed, start, &goals, &mut path)
                        .map_err(|e| run_err(e.to_string()))?;
                }
                Runner::None => return Err(run_err("internal: no runtime for the bundle".into())),
            }
        }
    }
    Ok(path.into_iter().map(|p| t.frame.to_pixels(p)).collect())
}

/// Encode and roll out on any backend.
fn run<B>(
    backend: &mut B,
    images: &[f32],
    observed: &[Point],
    start: Point,
    goals: &[Point],
    path: &mut [Point],
) -> Result<(), <B as Policy>::Error>
where
    B: Encode<Error = <B as Policy>::Error> + Policy,
{
    let mut z = vec![0.0f32; backend.z_len()];
    backend.encode(images, observed, &mut z)?;
    rollout_with_goals(backend, &z, start, goals, path)
}

/// The `[n_obs, 4, S, S]` observation of a trajectory in the bundle's guidance mode
/// ([`observations`]); the frames its observation stride drops stay zero.
fn bundle_observations(
    bundle: &Bundle,
    item: &Item,
    frames: &dyn FrameSource,
) -> Result<Vec<f32>, EvalError> {
    let t = &item.trajectory;
    let n = item.split.n_obs;
    let crop = bundle.manifest().crop_size;
    let kept: Vec<usize> = (0..n)
        .filter(|&i| kept_frame(i, n, bundle.obs_stride()))
        .collect();
    let mut source = frames.open(t)?;
    observations(
        &Labelled::of(t),
        n,
        &kept,
        bundle.guidance(),
        crop,
        |i, (x, y), rgb| Ok(source.rgb_crop(i, x, y, crop, rgb)?),
        |e| EvalError::Run {
            method: bundle.manifest().name.clone(),
            trajectory: t.id.to_string(),
            message: e.to_string(),
        },
    )
}

/// Scores one prediction under a protocol (`None` when the protocol scores no frame).
fn score(pred: &[PixelPoint], item: &Item, protocol: Protocol) -> Option<Scores> {
    let t = &item.trajectory;
    let s = item.split;
    let truth = t.pixels(s.n_obs..s.len());
    let is_kf: Vec<bool> = t.labels[s.n_obs..].iter().map(|l| l.is_keyframe).collect();
    if protocol == Protocol::Keyframe && !is_kf.contains(&true) {
        return None;
    }
    let mut row = vec![0.0; truth.len()];
    metrics::score(pred, &truth, &is_kf, protocol, &mut row).ok()
}

/// Runs every method on the selected trajectories of `data`. `progress` is called once
/// per trajectory and method done.
pub fn evaluate(
    data: &Dataset,
    methods: &[(String, Method)],
    options: &Options<'_>,
    progress: &(dyn Fn() + Sync),
) -> Result<Report, EvalError> {
    for (name, m) in methods {
        if let Method::Bundle(b) = m
            && b.setting() != options.setting
        {
            return Err(EvalError::Setting {
                method: name.clone(),
                bundle: b.setting(),
                asked: options.setting,
            });
        }
    }
    let mut items = Vec::new();
    let mut skipped = Vec::new();
    let needs_frames = methods.iter().any(|(_, m)| matches!(m, Method::Bundle(_)));
    for r in data.select(options.split)? {
        let trajectory = data.load(r, needs_frames && options.check_frames)?;
        match trajectory.split(options.setting) {
            Ok(split) => items.push(Item { trajectory, split }),
            Err(skip) => skipped.push((trajectory.id.to_string(), skip.to_string())),
        }
    }
    if items.is_empty() {
        return Err(EvalError::Nothing {
            skipped: skipped.len(),
        });
    }
    let mut results = Vec::with_capacity(methods.len());
    for (name, method) in methods {
        let runner = Runner::new(method, options.backend)?;
        let rows: Vec<TrajectoryScores> = items
            .par_iter()
            .map(|item| {
                let pred = predict(method, &runner, name, item, options)?;
                progress();
                Ok(TrajectoryScores {
                    keyframe: score(&pred, item, Protocol::Keyframe),
                    dense: score(&pred, item, Protocol::Dense),
                })
            })
            .collect::<Result<_, EvalError>>()?;
        let mean = |pick: fn(&TrajectoryScores) -> Option<Scores>| {
            let mut agg = Aggregate::new();
            rows.iter().filter_map(pick).for_each(|s| agg.push(s));
            agg.mean().ok_or(EvalError::Nothing {
                skipped: skipped.len(),
            })
        };
        results.push(MethodResult {
            name: name.clone(),
            keyframe: mean(|r| r.keyframe)?,
            dense: mean(|r| r.dense)?,
            per_trajectory: items
                .iter()
                .map(|i| i.trajectory.id.to_string())
                .zip(rows.iter().copied())
                .collect(),
        });
    }
    Ok(Report {
        methods: results,
        skipped,
    })
}

/// Which protocols a table shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Protocols {
    /// Keyframe only (the reference's).
    #[default]
    Keyframe,
    /// Dense only.
    Dense,
    /// Both.
    Both,
}

impl Protocols {
    /// Every value's name, as the command line spells it.
    pub const NAMES: &[&str] = &["keyframe", "dense", "both"];

    /// Its name.
    pub const fn name(self) -> &'static str {
        match self {
            Protocols::Keyframe => "keyframe",
            Protocols::Dense => "dense",
            Protocols::Both => "both",
        }
    }
}

impl std::str::FromStr for Protocols {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        [Protocols::Keyframe, Protocols::Dense, Protocols::Both]
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("{s:?}: expected one of {}", Self::NAMES.join(", ")))
    }
}

impl Protocols {
    fn list(self) -> &'static [Protocol] {
        match self {
            Protocols::Keyframe => &[Protocol::Keyframe],
            Protocols::Dense => &[Protocol::Dense],
            Protocols::Both => &[Protocol::Keyframe, Protocol::Dense],
        }
    }
}

/// Output formats of `eval`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Format {
    /// A Markdown table, the best value of each column in bold.
    #[default]
    Table,
    /// One JSON object.
    Json,
    /// CSV, one row per method and protocol.
    Csv,
}

impl Format {
    /// Every value's name, as the command line spells it.
    pub const NAMES: &[&str] = &["table", "json", "csv"];

    /// Its name.
    pub const fn name(self) -> &'static str {
        match self {
            Format::Table => "table",
            Format::Json => "json",
            Format::Csv => "csv",
        }
    }
}

impl std::str::FromStr for Format {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        [Format::Table, Format::Json, Format::Csv]
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("{s:?}: expected one of {}", Self::NAMES.join(", ")))
    }
}

#[derive(Serialize)]
struct JsonMean {
    ade: f64,
    fde: f64,
    fd: Option<f64>,
    n: usize,
    fd_n: usize,
}

impl From<&Mean> for JsonMean {
    fn from(m: &Mean) -> Self {
        Self {
            ade: m.ade,
            fde: m.fde,
            fd: m.fd,
            n: m.n,
            fd_n: m.fd_n,
        }
    }
}

#[derive(Serialize)]
struct JsonScores {
    ade: f64,
    fde: f64,
    fd: Option<f64>,
}

#[derive(Serialize)]
struct JsonRow {
    keyframe: Option<JsonScores>,
    dense: Option<JsonScores>,
}

impl From<&TrajectoryScores> for JsonRow {
    fn from(t: &TrajectoryScores) -> Self {
        let conv = |s: Option<Scores>| {
            s.map(|s| JsonScores {
                ade: s.ade,
                fde: s.fde,
                fd: s.fd,
            })
        };
        Self {
            keyframe: conv(t.keyframe),
            dense: conv(t.dense),
        }
    }
}

impl Report {
    fn mean(m: &MethodResult, p: Protocol) -> &Mean {
        match p {
            Protocol::Keyframe => &m.keyframe,
            Protocol::Dense => &m.dense,
        }
    }

    /// The report as text in `format`, for `protocols`.
    pub fn render(&self, format: Format, protocols: Protocols, setting: Setting) -> String {
        match format {
            Format::Json => {
                let mut obj = serde_json::Map::new();
                for m in &self.methods {
                    let mut per = serde_json::Map::new();
                    for &p in protocols.list() {
                        let v = serde_json::to_value(JsonMean::from(Self::mean(m, p)))
                            .unwrap_or_default();
                        per.insert(p.to_string(), v);
                    }
                    obj.insert(m.name.clone(), per.into());
                }
                obj.insert("skipped".into(), self.skipped.len().into());
                serde_json::Value::Object(obj).to_string()
            }
            Format::Csv => {
                let mut out = String::from("method,protocol,ade,fde,fd,n,fd_n\n");
                for m in &self.methods {
                    for &p in protocols.list() {
                        let s = Self::mean(m, p);
                        let fd = s.fd.map(|v| v.to_string()).unwrap_or_default();
                        out.push_str(&format!(
                            "{},{p},{},{},{fd},{},{}\n",
                            m.name, s.ade, s.fde, s.n, s.fd_n
                        ));
                    }
                }
                out
            }
            Format::Table => {
                let mut head = String::from("| method |");
                let mut rule = String::from("|---|");
                for &p in protocols.list() {
                    head.push_str(&format!(" {setting} {p} ADE | FDE | FD |"));
                    rule.push_str("---|---|---|");
                }
                let mut out = format!("{head}\n{rule}\n");
                // Best (lowest) value per column.
                let columns: Vec<(Protocol, usize)> = protocols
                    .list()
                    .iter()
                    .flat_map(|&p| (0..3).map(move |c| (p, c)))
                    .collect();
                let value = |m: &MethodResult, (p, c): (Protocol, usize)| {
                    let s = Self::mean(m, p);
                    [Some(s.ade), Some(s.fde), s.fd][c]
                };
                let best: Vec<Option<f64>> = columns
                    .iter()
                    .map(|&col| {
                        self.methods
                            .iter()
                            .filter_map(|m| value(m, col))
                            .fold(None, |b: Option<f64>, v| Some(b.map_or(v, |b| b.min(v))))
                    })
                    .collect();
                for m in &self.methods {
                    out.push_str(&format!("| {} |", m.name));
                    for (col, b) in columns.iter().zip(&best) {
                        let cell = match value(m, *col) {
                            Some(v) if Some(v) == *b => format!(" **{v:.2}** |"),
                            Some(v) => format!(" {v:.2} |"),
                            None => " - |".to_string(),
                        };
                        out.push_str(&cell);
                    }
                    out.push('\n');
                }
                let n = self.methods.first().map_or(0, |m| m.keyframe.n);
                out.push_str(&format!(
                    "\n{n} trajectories scored (keyframe), {} skipped; pixels\n",
                    self.skipped.len()
                ));
                out
            }
        }
    }

    /// Every trajectory's scores by method, as JSON:
    /// `{"<method>": {"<patient>/<trajectory>": {"keyframe": {..} | null, "dense": ..}}}`.
    pub fn per_trajectory_json(&self) -> String {
        let obj: BTreeMap<&str, BTreeMap<&str, JsonRow>> = self
            .methods
            .iter()
            .map(|m| {
                let rows = m
                    .per_trajectory
                    .iter()
                    .map(|(id, s)| (id.as_str(), JsonRow::from(s)))
                    .collect();
                (m.name.as_str(), rows)
            })
            .collect();
        serde_json::to_string_pretty(&obj).unwrap_or_default()
    }
}
