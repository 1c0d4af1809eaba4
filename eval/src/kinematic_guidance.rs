//! Kinematic guidance for the training shards (method.md §8.3, `matched:kinematic`):
//! which fitted `kinematic` predictor makes each row's `guidance_kinematic`.
//!
//! The deployed model is guided by the weights fitted on all of the train split (the
//! file given to `prepare --kinematic`, the one its bundle carries). Rows of the train
//! split must not be guided by a fit that has seen them, or the training guidance would
//! be far better than anything the model meets at test time; so a row whose patient is a
//! train patient is guided **out of fold**: the train patients, in name order, are dealt
//! into [`FOLDS`] folds (patient at position `i` goes to fold `i mod FOLDS`; fewer folds
//! when there are fewer patients, at least 2), and a row of fold `f` gets the predictor
//! fitted, exactly as `baseline --method kinematic` fits it, on the train trajectories
//! of the other folds, its ridge strength chosen on the val split from the same grid
//! ([`crate::kinematic::LAMBDAS`]). Every other row (val, test, or any patient outside
//! train) gets the file's weights. The rule and every fold's fit are recorded in the
//! shard metadata ([`KinematicRecord`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use sutureformer_bundle::sha256_hex;
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::split::Setting;

use sutureformer_data::dataset::Dataset;
pub use sutureformer_data::shards::{
    FOLD_RULE, FOLDS, KinematicGuidance, KinematicRecord, WEIGHTS_FILE,
};

use crate::kinematic::{self, FIT_META, KinematicError, Scene};

/// Checks the weights file (`bytes`, read from `path`) and fits the fold predictors on
/// `data`'s train split (λ on its val split) under `setting`. The file must be a
/// path-only predictor (no scene features: a deployed model has no scene values) of
/// the same setting.
pub fn fit(
    data: &Dataset,
    setting: Setting,
    path: &Path,
    bytes: Vec<u8>,
) -> Result<KinematicGuidance, KinematicError> {
    let bad = |message: String| KinematicError::Weights {
        path: path.to_path_buf(),
        message,
    };
    let model = Kinematic::from_safetensors(&bytes).map_err(|e| bad(e.to_string()))?;
    if !kinematic::scene_names(path, &bytes)?.is_empty() {
        return Err(bad(
            "fitted with scene features (the privileged probe); guidance must come \
             from the path alone"
                .to_string(),
        ));
    }
    if model.layout().keyframes() != setting.observed_keyframes() {
        return Err(bad(format!(
            "fitted for {} observed keyframes, the setting {setting} has {}",
            model.layout().keyframes(),
            setting.observed_keyframes()
        )));
    }
    let fit = fit_record(path, &bytes)?;
    if let Some(s) = fit.get("setting").and_then(|v| v.as_str())
        && s != setting.name()
    {
        return Err(bad(format!(
            "fitted for setting {s}, prepare runs {setting}"
        )));
    }
    let lambda = fit.get("lambda").and_then(serde_json::Value::as_f64);

    let train = kinematic::examples(data, Some("train"), setting, Scene::None)?.examples;
    let val = kinematic::examples(data, Some("val"), setting, Scene::None)?.examples;
    let mut patients: Vec<String> = data
        .select(Some("train"))?
        .iter()
        .map(|t| t.id.patient.clone())
        .collect();
    patients.sort();
    patients.dedup();
    let n_folds = FOLDS.min(patients.len());
    if n_folds < 2 {
        return Err(KinematicError::Fit(format!(
            "out-of-fold guidance needs at least 2 train patients, the train split has {}",
            patients.len()
        )));
    }
    let patient_fold: BTreeMap<String, usize> = patients
        .iter()
        .enumerate()
        .map(|(i, p)| (p.clone(), i % n_folds))
        .collect();
    let fold_of = |id: &str| {
        let patient = id.split('/').next().unwrap_or_default();
        patient_fold.get(patient).copied()
    };
    let mut record = KinematicRecord {
        weights: WEIGHTS_FILE.to_string(),
        weights_sha256: sha256_hex(&bytes),
        lambda,
        folds: n_folds,
        fold_rule: FOLD_RULE.to_string(),
        fold_patients: vec![Vec::new(); n_folds],
        fold_lambdas: Vec::with_capacity(n_folds),
        fold_val_ade: Vec::with_capacity(n_folds),
        fold_sha256: Vec::with_capacity(n_folds),
    };
    for (p, &f) in &patient_fold {
        record.fold_patients[f].push(p.clone());
    }
    let mut folds = Vec::with_capacity(n_folds);
    for f in 0..n_folds {
        let others: Vec<kinematic::Example> = train
            .iter()
            .filter(|e| fold_of(&e.id) != Some(f))
            .cloned()
            .collect();
        let fit = kinematic::fit_examples(
            &others,
            &val,
            &format!("train without fold {f}"),
            "val",
            setting,
            Vec::new(),
        )?;
        let ade = fit
            .grid
            .iter()
            .find(|(l, _)| *l == fit.lambda)
            .map_or(f64::NAN, |(_, a)| *a);
        record.fold_lambdas.push(fit.lambda);
        record.fold_val_ade.push(ade);
        record.fold_sha256.push(sha256_hex(&fit.bytes));
        folds.push(fit.bytes);
    }
    Ok(KinematicGuidance::new(bytes, folds, patient_fold, record))
}

/// The `fit` object of a weights file's metadata (empty when it has none).
fn fit_record(
    path: &Path,
    bytes: &[u8],
) -> Result<serde_json::Map<String, serde_json::Value>, KinematicError> {
    let bad = |message: String| KinematicError::Weights {
        path: PathBuf::from(path),
        message,
    };
    let (_, meta) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| bad(e.to_string()))?;
    match meta.metadata().as_ref().and_then(|m| m.get(FIT_META)) {
        Some(text) => serde_json::from_str(text)
            .map_err(|e| bad(format!("{FIT_META}: not a JSON object: {e}"))),
        None => Ok(serde_json::Map::new()),
    }
}
