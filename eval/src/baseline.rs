//! `sutureformer baseline`: the non-learned extrapolators (method.md §7) and the fitted
//! `kinematic` predictor ([`crate::kinematic`]) as prediction methods, writing predictions
//! in the `score` format.

use std::collections::BTreeMap;
use std::path::Path;

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::Point;
use sutureformer_core::split::Setting;

use sutureformer_data::dataset::{Dataset, DatasetError, write_json};

/// A baseline method: a non-learned extrapolator or the learned kinematic predictor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// One of core's extrapolators.
    Extrapolator(Extrapolator),
    /// The ridge regression of [`crate::kinematic`], fitted on a training split.
    Kinematic,
}

impl Method {
    /// The name of the kinematic method on the command line.
    pub const KINEMATIC: &'static str = "kinematic";
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Method::Extrapolator(e) => e.fmt(f),
            Method::Kinematic => f.write_str(Self::KINEMATIC),
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s == Self::KINEMATIC {
            return Ok(Method::Kinematic);
        }
        s.parse().map(Method::Extrapolator).map_err(|_| {
            "unknown method (expected quadratic, circle, hold, constant-velocity or kinematic)"
                .to_string()
        })
    }
}

/// What a baseline run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct BaselineOutput {
    /// Predictions by trajectory id: one pixel point per predicted frame.
    pub predictions: BTreeMap<String, Vec<[f64; 2]>>,
    /// Trajectories the setting skips, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// Runs an extrapolator on every selected trajectory: the observed annotated points (the
/// setting's observation phase) in, one point per predicted frame out.
pub fn predict(
    data: &Dataset,
    split_name: Option<&str>,
    setting: Setting,
    method: Extrapolator,
) -> Result<BaselineOutput, DatasetError> {
    let mut out = BaselineOutput {
        predictions: BTreeMap::new(),
        skipped: Vec::new(),
    };
    for r in data.select(split_name)? {
        let t = data.load(r, false)?;
        let s = match t.split(setting) {
            Ok(s) => s,
            Err(skip) => {
                out.skipped.push((t.id.to_string(), skip.to_string()));
                continue;
            }
        };
        let observed: Vec<Point> = t
            .pixels(0..s.n_obs)
            .into_iter()
            .map(|p| t.frame.to_normalized(p))
            .collect();
        let mut goals = vec![Point::default(); s.n_pred];
        method
            .extrapolate(&observed, t.frame, &mut goals)
            .map_err(|e| DatasetError::Invalid {
                path: r.labels_path.clone(),
                message: e.to_string(),
            })?;
        let pts = goals
            .into_iter()
            .map(|g| {
                let p = t.frame.to_pixels(g);
                [p.x, p.y]
            })
            .collect();
        out.predictions.insert(t.id.to_string(), pts);
    }
    Ok(out)
}

/// Writes predictions (atomically, pretty JSON) as `{"<patient>/<trajectory>": [[x, y], ...]}`.
pub fn write_predictions(
    path: &Path,
    predictions: &BTreeMap<String, Vec<[f64; 2]>>,
) -> Result<(), DatasetError> {
    write_json(path, predictions)
}
