//! A method: what predicts a trajectory's future — one of core's non-learned
//! extrapolators, the fitted `kinematic` predictor (method.md §7) or a model bundle — as
//! `eval`, `baseline` and `render` name it.

use std::path::{Path, PathBuf};

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::Dataset;

use crate::bundle::Bundle;
use crate::evaluate::EvalError;

/// The name of the kinematic method.
pub const KINEMATIC: &str = "kinematic";

/// One method (of the table, of a baseline run).
#[derive(Debug)]
pub enum Method {
    /// A non-learned extrapolator.
    Extrapolator(Extrapolator),
    /// A model bundle.
    Bundle(Box<Bundle>),
    /// The learned kinematic predictor (method.md §7): its fitted weights file.
    Kinematic(Vec<u8>),
}

/// Resolves a method name: an extrapolator, `kinematic` (fitted on `data`'s `train`
/// split, its ridge strength chosen on `val`, as `baseline --method kinematic` does), a
/// bundle folder, or a folder under `models`.
pub fn resolve(
    name: &str,
    models: &Path,
    data: &Dataset,
    setting: Setting,
) -> Result<Method, EvalError> {
    if let Ok(e) = name.parse::<Extrapolator>() {
        return Ok(Method::Extrapolator(e));
    }
    if name == KINEMATIC {
        return Ok(Method::Kinematic(fit_kinematic(data, setting)?));
    }
    let candidates = [PathBuf::from(name), models.join(name)];
    for dir in candidates {
        if dir.join("model.json").is_file() {
            return Ok(Method::Bundle(Box::new(Bundle::open(&dir)?)));
        }
    }
    Err(EvalError::UnknownMethod(name.to_string()))
}

/// The kinematic predictor (path only) fitted on `data`'s `train` split with its ridge
/// strength chosen on `val`, as `baseline --method kinematic` fits it: the `kinematic`
/// method and [`Guidance::Kinematic`].
pub fn fit_kinematic(data: &Dataset, setting: Setting) -> Result<Vec<u8>, EvalError> {
    crate::kinematic::fit(data, "train", "val", setting, false)
        .map(|fit| fit.bytes)
        .map_err(|e| EvalError::Run {
            method: "kinematic".to_string(),
            trajectory: "(fit on the train split)".to_string(),
            message: e.to_string(),
        })
}
