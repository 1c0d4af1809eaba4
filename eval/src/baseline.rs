//! Baseline predictions of a whole split in the `score` format: a non-learned
//! extrapolator (method.md §7) here; the fitted `kinematic` predictor's in
//! [`crate::kinematic::predict`].

use std::collections::BTreeMap;
use std::path::Path;

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::Point;
use sutureformer_core::split::Setting;

use sutureformer_data::dataset::{Dataset, DatasetError, write_json};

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
