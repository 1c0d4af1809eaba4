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
use sutureformer_core::split::{Setting, Split};

use sutureformer_data::dataset::{Dataset, DatasetError, Trajectory};
use sutureformer_data::frames::{FrameError, FrameSource};

use crate::bundle::{Bundle, BundleError};
pub use crate::driver::Backend;
use crate::driver::encode_and_roll_out;
pub use crate::method::{Method, fit_kinematic, resolve};
use crate::observations::{Labelled, observations};
/// Output formats of `eval` (those of `score`): a Markdown table with the best value of
/// each column in bold, one JSON object, or CSV with one row per method and protocol.
pub use crate::score::Format;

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
            match runner {
                Runner::Native(model) => {
                    let mut scratch = vec![0.0f32; model.scratch_len(s.n_obs)];
                    let mut rt = Runtime::new(model, &mut scratch);
                    encode_and_roll_out(&mut rt, &images, &observed, &goals, &mut path)
                        .map_err(|e| run_err(e.to_string()))?;
                }
                #[cfg(feature = "onnx")]
                Runner::Onnx(onnx) => {
                    let mut onnx = onnx.clone();
                    encode_and_roll_out(&mut onnx, &images, &observed, &goals, &mut path)
                        .map_err(|e| run_err(e.to_string()))?;
                }
                Runner::None => return Err(run_err("internal: no runtime for the bundle".into())),
            }
        }
    }
    Ok(path.into_iter().map(|p| t.frame.to_pixels(p)).collect())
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

sutureformer_data::choices!(Protocols { Keyframe => "keyframe", Dense => "dense", Both => "both" });

impl Protocols {
    fn list(self) -> &'static [Protocol] {
        match self {
            Protocols::Keyframe => &[Protocol::Keyframe],
            Protocols::Dense => &[Protocol::Dense],
            Protocols::Both => &[Protocol::Keyframe, Protocol::Dense],
        }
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

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};
    use std::sync::atomic::{AtomicUsize, Ordering};

    use serde_json::Value;
    use sutureformer_data::frames::{PngFrames, SynthFrames};
    use sutureformer_data::source::Source;
    use sutureformer_data::synthetic::{self as synth, Frames};
    use sutureformer_synth::{CountInterval, SceneConfig};

    use super::*;
    use crate::driver;

    fn golden(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/golden")
            .join(name)
    }

    fn mean(ade: f64, fde: f64, fd: Option<f64>, n: usize) -> Mean {
        Mean {
            ade,
            fde,
            fd,
            n,
            fd_n: if fd.is_some() { n } else { 0 },
        }
    }

    fn hand_report() -> Report {
        let m = |name: &str, keyframe, dense| MethodResult {
            name: name.into(),
            keyframe,
            dense,
            per_trajectory: Vec::new(),
        };
        Report {
            methods: vec![
                m(
                    "A",
                    mean(1.5, 3.0, Some(2.0), 4),
                    mean(4.0, 5.0, Some(6.0), 4),
                ),
                m("B", mean(2.25, 2.0, None, 4), mean(3.0, 5.0, Some(7.0), 4)),
            ],
            skipped: vec![("x/y".into(), "too few keyframes".into())],
        }
    }

    #[test]
    fn the_table_bolds_the_best_of_each_column() {
        let table = hand_report().render(Format::Table, Protocols::Both, Setting::Kf3);
        assert_eq!(
            table,
            "| method | kf3 keyframe ADE | FDE | FD | kf3 dense ADE | FDE | FD |\n\
             |---|---|---|---|---|---|---|\n\
             | A | **1.50** | 3.00 | **2.00** | 4.00 | **5.00** | **6.00** |\n\
             | B | 2.25 | **2.00** | - | **3.00** | **5.00** | 7.00 |\n\
             \n4 trajectories scored (keyframe), 1 skipped; pixels\n"
        );
        let dense = hand_report().render(Format::Table, Protocols::Dense, Setting::Kf6);
        assert!(dense.starts_with("| method | kf6 dense ADE | FDE | FD |\n|---|---|---|---|\n"));
        assert!(
            dense.contains("| A | 4.00 | **5.00** | **6.00** |\n"),
            "{dense}"
        );
        // Keyframe only is the default.
        let kf = hand_report().render(Format::Table, Protocols::default(), Setting::Kf3);
        assert!(kf.contains("| B | 2.25 | **2.00** | - |\n"), "{kf}");
    }

    #[test]
    fn json_and_csv_carry_every_mean() {
        let r = hand_report();
        let json: Value =
            serde_json::from_str(&r.render(Format::Json, Protocols::Both, Setting::Kf3)).unwrap();
        assert_eq!(
            json,
            serde_json::json!({
                "A": {
                    "keyframe": {"ade": 1.5, "fde": 3.0, "fd": 2.0, "n": 4, "fd_n": 4},
                    "dense": {"ade": 4.0, "fde": 5.0, "fd": 6.0, "n": 4, "fd_n": 4}
                },
                "B": {
                    "keyframe": {"ade": 2.25, "fde": 2.0, "fd": null, "n": 4, "fd_n": 0},
                    "dense": {"ade": 3.0, "fde": 5.0, "fd": 7.0, "n": 4, "fd_n": 4}
                },
                "skipped": 1
            })
        );
        assert_eq!(
            r.render(Format::Csv, Protocols::Keyframe, Setting::Kf3),
            "method,protocol,ade,fde,fd,n,fd_n\nA,keyframe,1.5,3,2,4,4\nB,keyframe,2.25,2,,4,0\n"
        );
        assert_eq!(
            r.render(Format::Csv, Protocols::Both, Setting::Kf3)
                .lines()
                .count(),
            5
        );
    }

    #[test]
    fn degenerate_reports_render_without_panicking() {
        let empty = Report {
            methods: Vec::new(),
            skipped: Vec::new(),
        };
        let t = empty.render(Format::Table, Protocols::Both, Setting::Kf3);
        assert!(
            t.ends_with("\n0 trajectories scored (keyframe), 0 skipped; pixels\n"),
            "{t}"
        );
        assert_eq!(
            empty.render(Format::Json, Protocols::Both, Setting::Kf3),
            r#"{"skipped":0}"#
        );
        assert_eq!(empty.per_trajectory_json(), "{}");
        // A NaN mean is never the best and prints as NaN (null in JSON).
        let mut r = hand_report();
        r.methods[0].keyframe.ade = f64::NAN;
        let t = r.render(Format::Table, Protocols::Keyframe, Setting::Kf3);
        assert!(
            t.contains("| A | NaN | 3.00 | **2.00** |") && t.contains("| B | **2.25** |"),
            "{t}"
        );
        let json: Value =
            serde_json::from_str(&r.render(Format::Json, Protocols::Keyframe, Setting::Kf3))
                .unwrap();
        assert_eq!(json["A"]["keyframe"]["ade"], Value::Null);
    }

    #[test]
    fn option_names_parse() {
        assert_eq!("oracle".parse(), Ok(Guidance::Oracle));
        assert_eq!("own".parse(), Ok(Guidance::Own));
        assert_eq!("kinematic".parse(), Ok(Guidance::Kinematic));
        assert_eq!(
            "circle".parse(),
            Ok(Guidance::Extrapolator(Extrapolator::Circle))
        );
        let e = "best".parse::<Guidance>().unwrap_err();
        assert!(e.ends_with("(or kinematic, oracle, own)"), "{e}");
        for p in [Protocols::Keyframe, Protocols::Dense, Protocols::Both] {
            assert_eq!(p.name().parse(), Ok(p));
        }
        for f in [Format::Table, Format::Json, Format::Csv] {
            assert_eq!(f.name().parse(), Ok(f));
        }
        assert!("all".parse::<Protocols>().is_err() && "md".parse::<Format>().is_err());
    }

    /// `p/a`: 10 frames at `(10 i, 50)` on a 101x101 frame, keyframes 0, 3, 6, 9 (kf3
    /// predicts 7..=9, the last a keyframe); `p/b`: two keyframes (skipped).
    fn hand_dataset(root: &Path) -> Dataset {
        for (t, kf) in [("a", "K..K..K..K"), ("b", "K..K")] {
            let entries: Vec<String> = kf
                .bytes()
                .enumerate()
                .map(|(i, k)| {
                    format!(
                        r#"{{"frame_file": "{i}.png", "pos_x": {}, "pos_y": 50, "is_keyframe": {}, "confidence": 1.0}}"#,
                        10 * i,
                        k == b'K'
                    )
                })
                .collect();
            let dir = root.join("p").join(t);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(
                dir.join(format!("p_{t}_labels.json")),
                format!(
                    r#"{{"width": 101, "height": 101, "labels": [{}]}}"#,
                    entries.join(",")
                ),
            )
            .unwrap();
        }
        Dataset::open(root, None).unwrap()
    }

    fn options<'a>(setting: Setting, frames: &'a dyn FrameSource) -> Options<'a> {
        Options {
            setting,
            split: None,
            guidance: Guidance::Own,
            backend: Backend::Native,
            frames,
            check_frames: false,
            kinematic: None,
        }
    }

    #[test]
    fn extrapolators_score_by_hand() {
        let d = tempfile::tempdir().unwrap();
        let data = hand_dataset(d.path());
        let methods = vec![
            ("hold".to_string(), Method::Extrapolator(Extrapolator::Hold)),
            (
                "cv".to_string(),
                Method::Extrapolator(Extrapolator::ConstantVelocity),
            ),
        ];
        let calls = AtomicUsize::new(0);
        let r = evaluate(&data, &methods, &options(Setting::Kf3, &PngFrames), &|| {
            calls.fetch_add(1, Ordering::Relaxed);
        })
        .unwrap();
        assert_eq!(calls.load(Ordering::Relaxed), 2);
        assert_eq!(r.skipped.len(), 1);
        assert_eq!(r.skipped[0].0, "p/b");
        // Hold sits at (60, 50): 10, 20 and 30 px off; the keyframe is frame 9.
        let hold = &r.methods[0];
        let near = |a: f64, b: f64| (a - b).abs() < 1e-3;
        assert!(
            near(hold.dense.ade, 20.0) && near(hold.dense.fde, 30.0),
            "{hold:?}"
        );
        assert!(near(hold.dense.fd.unwrap(), 30.0));
        assert!(near(hold.keyframe.ade, 30.0) && hold.keyframe.fd.is_none());
        assert_eq!((hold.keyframe.n, hold.keyframe.fd_n), (1, 0));
        // Constant velocity continues the line exactly.
        let cv = &r.methods[1];
        assert!(cv.dense.ade < 1e-3 && cv.keyframe.fde < 1e-3, "{cv:?}");
        assert_eq!(cv.per_trajectory.len(), 1);
        assert_eq!(cv.per_trajectory[0].0, "p/a");
        let table = r.render(Format::Table, Protocols::Keyframe, Setting::Kf3);
        assert!(table.contains("| hold | 30.00 | 30.00 | - |"), "{table}");
        assert!(
            table.contains("| cv | **0.00** | **0.00** | - |"),
            "{table}"
        );
        let per: Value = serde_json::from_str(&r.per_trajectory_json()).unwrap();
        assert!(near(
            per["hold"]["p/a"]["dense"]["ade"].as_f64().unwrap(),
            20.0
        ));
        assert_eq!(per["hold"]["p/a"]["keyframe"]["fd"], Value::Null);
        assert_eq!(per["cv"].as_object().unwrap().len(), 1);
        // Nothing the setting can score.
        let e = evaluate(&data, &methods, &options(Setting::Kf6, &PngFrames), &|| {}).unwrap_err();
        assert!(matches!(e, EvalError::Nothing { skipped: 2 }), "{e}");
        // A split without a definition.
        let mut o = options(Setting::Kf3, &PngFrames);
        o.split = Some("test");
        let e = evaluate(&data, &methods, &o, &|| {}).unwrap_err();
        assert!(
            matches!(e, EvalError::Dataset(DatasetError::NoSplit { .. })),
            "{e}"
        );
    }

    fn tiny_synthetic(root: &Path) -> Dataset {
        let options = synth::Options {
            out: root.to_path_buf(),
            patients: 2,
            trajectories_per_patient: 1,
            seed: 12,
            config: SceneConfig {
                width: 160,
                height: 120,
                frames: CountInterval::new(20, 24),
                ..SceneConfig::default()
            },
            frames: Frames::None,
        };
        synth::generate(&options, &|| {}).unwrap();
        Dataset::open(root, None).unwrap()
    }

    #[test]
    fn bundles_score_as_the_prediction_driver_predicts() {
        let d = tempfile::tempdir().unwrap();
        let data = tiny_synthetic(d.path());
        let generator = synth::generator_of(data.manifest().unwrap())
            .unwrap()
            .unwrap();
        let frames = SynthFrames::new(generator);
        let bundle = Bundle::open(&golden("student-window")).unwrap();
        let methods = vec![(
            "golden".to_string(),
            Method::Bundle(Box::new(bundle.clone())),
        )];
        let r = evaluate(&data, &methods, &options(Setting::Kf3, &frames), &|| {}).unwrap();
        let m = &r.methods[0];
        assert_eq!(m.per_trajectory.len(), 2);
        for (id, scores) in &m.per_trajectory {
            let source = Source::from_dataset(&data, id).unwrap();
            let p = driver::predict(&source, &bundle, &driver::Options::default()).unwrap();
            // Scored against the integer annotation (the driver's `truth` went through
            // normalised f32 coordinates): the same path, bit for bit.
            let t = &source.trajectory;
            let truth = t.pixels(p.n_obs()..t.labels.len());
            let mut row = vec![0.0; truth.len()];
            for (protocol, got) in [
                (Protocol::Dense, scores.dense),
                (Protocol::Keyframe, scores.keyframe),
            ] {
                let want = metrics::score(&p.predicted, &truth, &p.is_keyframe, protocol, &mut row);
                assert_eq!(got, Some(want.unwrap()), "{id} {protocol}");
                let driver = p.score(&p.predicted, protocol).unwrap();
                assert!(
                    (driver.ade - got.unwrap().ade).abs() < 1e-4,
                    "{id} {protocol}"
                );
            }
        }
        // The oracle's guidance is another prediction; kinematic guidance needs weights.
        let mut o = options(Setting::Kf3, &frames);
        o.guidance = Guidance::Oracle;
        let oracle = evaluate(&data, &methods, &o, &|| {}).unwrap();
        assert_ne!(oracle.methods[0].dense, m.dense);
        o.guidance = Guidance::Kinematic;
        let e = evaluate(&data, &methods, &o, &|| {}).unwrap_err();
        assert!(
            matches!(&e, EvalError::Run { method, message, .. }
                if method == "golden" && message.contains("without fitted weights")),
            "{e}"
        );
        // A bundle for the other setting.
        let e = evaluate(&data, &methods, &options(Setting::Kf6, &frames), &|| {}).unwrap_err();
        assert!(
            matches!(&e, EvalError::Setting { method, bundle: Setting::Kf3, asked: Setting::Kf6 } if method == "golden"),
            "{e}"
        );
        // Frames checked on disk: a labels-only dataset has none.
        let mut o = options(Setting::Kf3, &frames);
        o.check_frames = true;
        let e = evaluate(&data, &methods, &o, &|| {}).unwrap_err();
        assert!(
            matches!(
                e,
                EvalError::Dataset(DatasetError::MissingFrame { index: 0, .. })
            ),
            "{e}"
        );
        #[cfg(not(feature = "onnx"))]
        {
            let mut o = options(Setting::Kf3, &frames);
            o.backend = Backend::Onnx;
            let e = evaluate(&data, &methods, &o, &|| {}).unwrap_err();
            assert!(e.to_string().contains("no tract backend"), "{e}");
        }
    }
}
