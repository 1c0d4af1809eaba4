//! `sutureformer score`: scores predictions of any method on a dataset with our protocol
//! (method.md §2, §10).
//!
//! Predictions are `{"<patient>/<trajectory>": [[x, y], ...]}` in pixels, one point per
//! predicted frame of the setting, in order.
//!
//! ADE and FDE are averaged over every scored trajectory (`n`), FD over those with at
//! least two scored frames (`fd_n`; method.md §10), and the report says both counts.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::Value;
use sutureformer_core::geometry::PixelPoint;
use sutureformer_core::metrics::{self, Aggregate, Mean, Protocol};
use sutureformer_core::split::Setting;

use sutureformer_data::dataset::{Dataset, DatasetError, Trajectory};

/// A failed scoring run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScoreError {
    /// The dataset is invalid.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The predictions file is invalid.
    #[error("{}: {message}", path.display())]
    Predictions {
        /// The predictions file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A trajectory that the setting scores has no prediction.
    #[error("no prediction for trajectory {trajectory} (the setting predicts {expected} frames)")]
    Missing {
        /// The trajectory id.
        trajectory: String,
        /// How many points it needs.
        expected: usize,
    },
    /// A prediction has the wrong number of points.
    #[error(
        "prediction for trajectory {trajectory} has {found} points, the setting predicts {expected} frames"
    )]
    WrongLength {
        /// The trajectory id.
        trajectory: String,
        /// How many points it needs.
        expected: usize,
        /// How many it has.
        found: usize,
    },
    /// Every selected trajectory was skipped.
    #[error("nothing to score: all {skipped} selected trajectories were skipped")]
    Nothing {
        /// How many were skipped.
        skipped: usize,
    },
}

/// Predictions read from a file, by trajectory id.
pub type Predictions = BTreeMap<String, Vec<PixelPoint>>;

/// Reads a predictions file, checking every point.
pub fn read_predictions(path: &Path) -> Result<Predictions, ScoreError> {
    let bad = |message: String| ScoreError::Predictions {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let doc: Value = serde_json::from_slice(&bytes).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    let obj = doc.as_object().ok_or_else(|| {
        bad("expected an object {\"<patient>/<trajectory>\": [[x, y], ...]}".into())
    })?;
    let mut out = Predictions::new();
    for (key, v) in obj {
        let pts = v
            .as_array()
            .ok_or_else(|| bad(format!("{key}: expected an array of [x, y] points")))?;
        let mut parsed = Vec::with_capacity(pts.len());
        for (i, p) in pts.iter().enumerate() {
            let xy = p
                .as_array()
                .filter(|a| a.len() == 2)
                .and_then(|a| Some((a[0].as_f64()?, a[1].as_f64()?)));
            match xy {
                Some((x, y)) if x.is_finite() && y.is_finite() => {
                    parsed.push(PixelPoint::new(x, y))
                }
                _ => {
                    return Err(bad(format!(
                        "{key}: point {i} is not [x, y] with finite numbers (got {p})"
                    )));
                }
            }
        }
        out.insert(key.clone(), parsed);
    }
    Ok(out)
}

/// What a scoring run found.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Mean scores over the scored trajectories (ADE and FDE over all `n` of them, FD over
    /// the `fd_n` with at least two scored frames), with both counts.
    pub scores: Mean,
    /// Number of selected trajectories skipped, with the reasons (trajectory id, reason).
    pub skipped: Vec<(String, String)>,
    /// Predictions for trajectories that were not scored (not selected or skipped).
    pub unused_predictions: usize,
}

/// The ground truth of a trajectory's predicted frames under a setting.
pub struct Target {
    /// Ground truth of the predicted frames, pixels.
    pub truth: Vec<PixelPoint>,
    /// Keyframe flags of the predicted frames.
    pub is_keyframe: Vec<bool>,
}

/// The predicted part of a trajectory under a setting, or the reason it is skipped.
pub fn target(t: &Trajectory, setting: Setting) -> Result<Target, String> {
    let s = t.split(setting).map_err(|e| e.to_string())?;
    Ok(Target {
        truth: t.pixels(s.n_obs..s.len()),
        is_keyframe: t.labels[s.n_obs..].iter().map(|l| l.is_keyframe).collect(),
    })
}

/// Scores `predictions` on the selected trajectories of `data`.
pub fn score(
    data: &Dataset,
    split_name: Option<&str>,
    setting: Setting,
    protocol: Protocol,
    predictions: &Predictions,
) -> Result<Report, ScoreError> {
    let mut agg = Aggregate::new();
    let mut skipped = Vec::new();
    let mut used = 0;
    let mut row = Vec::new();
    for r in data.select(split_name)? {
        let t = data.load(r, false)?;
        let key = t.id.to_string();
        let target = match target(&t, setting) {
            Ok(x) => x,
            Err(reason) => {
                skipped.push((key, reason));
                continue;
            }
        };
        if protocol == Protocol::Keyframe && !target.is_keyframe.contains(&true) {
            skipped.push((key, "no predicted frame is a keyframe".to_string()));
            continue;
        }
        let n = target.truth.len();
        let pred = predictions.get(&key).ok_or_else(|| ScoreError::Missing {
            trajectory: key.clone(),
            expected: n,
        })?;
        if pred.len() != n {
            return Err(ScoreError::WrongLength {
                trajectory: key,
                expected: n,
                found: pred.len(),
            });
        }
        used += 1;
        row.resize(n, 0.0);
        let s = metrics::score(pred, &target.truth, &target.is_keyframe, protocol, &mut row)
            .map_err(|e| ScoreError::Predictions {
                path: PathBuf::from(&key),
                message: e.to_string(),
            })?;
        agg.push(s);
    }
    let scores = agg.mean().ok_or(ScoreError::Nothing {
        skipped: skipped.len(),
    })?;
    Ok(Report {
        scores,
        skipped,
        unused_predictions: predictions.len() - used,
    })
}

/// Output formats of a report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// A Markdown table for people.
    Table,
    /// One JSON object `{"ade", "fde", "fd", "fd_n", "n", "skipped"}`; `fd` is `null` when
    /// no trajectory has a Fréchet distance.
    Json,
    /// A CSV header `ade,fde,fd,fd_n,n,skipped` and one row (`fd` empty when absent).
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

impl Report {
    /// Renders the report. `fd_n` is the number of trajectories FD's mean covers (those
    /// with at least two scored frames), `n` the number ADE's and FDE's cover.
    pub fn render(&self, format: Format, setting: Setting, protocol: Protocol) -> String {
        let s = &self.scores;
        match format {
            Format::Json => {
                let v = serde_json::json!({
                    "ade": s.ade,
                    "fde": s.fde,
                    "fd": s.fd,
                    "fd_n": s.fd_n,
                    "n": s.n,
                    "skipped": self.skipped.len(),
                });
                format!("{v}\n")
            }
            Format::Csv => format!(
                "ade,fde,fd,fd_n,n,skipped\n{},{},{},{},{},{}\n",
                s.ade,
                s.fde,
                s.fd.map(|fd| fd.to_string()).unwrap_or_default(),
                s.fd_n,
                s.n,
                self.skipped.len()
            ),
            Format::Table => {
                let mut out = format!("setting {setting}, protocol {protocol} (pixels)\n\n");
                out.push_str(
                    "| ADE | FDE | FD | FD n | n | skipped |\n|---:|---:|---:|---:|---:|---:|\n",
                );
                let fd =
                    s.fd.map(|fd| format!("{fd:.2}"))
                        .unwrap_or_else(|| "-".into());
                let _ = writeln!(
                    out,
                    "| {:.2} | {:.2} | {fd} | {} | {} | {} |",
                    s.ade,
                    s.fde,
                    s.fd_n,
                    s.n,
                    self.skipped.len()
                );
                if s.fd_n < s.n {
                    let _ = writeln!(
                        out,
                        "\nFD covers the {} of {} trajectories with at least two scored frames.",
                        s.fd_n, s.n
                    );
                }
                out
            }
        }
    }
}
