//! `sutureformer baseline`: an extrapolator or the fitted kinematic predictor on every
//! selected trajectory, written as predictions in the `score` format.

use std::path::PathBuf;

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::split::Setting;
use sutureformer_data::atomic::write_atomic;
use sutureformer_data::dataset::Dataset;
use sutureformer_eval::baseline::{self, BaselineOutput};
use sutureformer_eval::kinematic;
use sutureformer_eval::method::KINEMATIC;

use crate::args::{self, DatasetArgs};
use crate::error::Error;

/// The arguments of `sutureformer baseline`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Evaluation setting.
    #[arg(long, value_parser = args::setting)]
    pub setting: Setting,
    /// The method: quadratic, circle, hold, constant-velocity, or kinematic (a ridge
    /// regression from the observed path, fitted on --fit-split, λ chosen on --val-split).
    #[arg(long, value_parser = baseline_method)]
    pub method: Which,
    /// kinematic: dataset to fit on (default: --data).
    #[arg(long)]
    pub fit_data: Option<PathBuf>,
    /// kinematic: split of the fit dataset to fit on.
    #[arg(long, default_value = "train")]
    pub fit_split: String,
    /// kinematic: split of the fit dataset that chooses the ridge strength.
    #[arg(long, default_value = "val")]
    pub val_split: String,
    /// kinematic: also use every value of each trajectory's scene.json (the privileged
    /// probe).
    #[arg(long, conflicts_with = "weights")]
    pub scene_features: bool,
    /// kinematic: where the fitted weights go (default: --out with extension
    /// .safetensors).
    #[arg(long, conflicts_with = "weights")]
    pub save_weights: Option<PathBuf>,
    /// kinematic: predict with these weights instead of fitting.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Output predictions JSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Predict only this split (train, val or test); default: every trajectory.
    #[arg(long)]
    pub split: Option<String>,
}

/// What `--method` names: an extrapolator, or the kinematic predictor (fitted here, or
/// read with `--weights`; `sutureformer-eval`'s `Method` holds it once fitted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// One of core's extrapolators.
    Extrapolator(Extrapolator),
    /// The kinematic predictor.
    Kinematic,
}

fn baseline_method(s: &str) -> Result<Which, String> {
    if s == KINEMATIC {
        return Ok(Which::Kinematic);
    }
    s.parse().map(Which::Extrapolator).map_err(|_| {
        "unknown method (expected quadratic, circle, hold, constant-velocity or kinematic)"
            .to_string()
    })
}

/// Predicts and writes the predictions file.
pub fn run(args: &Args) -> Result<(), Error> {
    let dataset = args.dataset.open()?;
    let split = args.split.as_deref();
    let result = match args.method {
        Which::Extrapolator(e) => {
            if args.fit_data.is_some()
                || args.scene_features
                || args.save_weights.is_some()
                || args.weights.is_some()
            {
                return Err(format!(
                    "--fit-data, --scene-features, --save-weights and --weights are for --method kinematic, not {e}"
                )
                .into());
            }
            baseline::predict(&dataset, split, args.setting, e)?
        }
        Which::Kinematic => run_kinematic(&dataset, args)?,
    };
    for (id, reason) in &result.skipped {
        eprintln!("skipped {id}: {reason}");
    }
    baseline::write_predictions(&args.out, &result.predictions)?;
    eprintln!(
        "wrote {} predictions for {} trajectories ({} skipped) to {}",
        match args.method {
            Which::Extrapolator(e) => e.name(),
            Which::Kinematic => KINEMATIC,
        },
        result.predictions.len(),
        result.skipped.len(),
        args.out.display()
    );
    Ok(())
}

/// Fits (or loads) the kinematic predictor and predicts the selected trajectories.
fn run_kinematic(dataset: &Dataset, o: &Args) -> Result<BaselineOutput, Error> {
    let (path, bytes) = match &o.weights {
        Some(path) => {
            let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
            (path.clone(), bytes)
        }
        None => {
            let fit_set = match &o.fit_data {
                Some(d) => Dataset::open(d, None)?,
                None => dataset.clone(),
            };
            let fit = kinematic::fit(
                &fit_set,
                &o.fit_split,
                &o.val_split,
                o.setting,
                o.scene_features,
            )?;
            for (lambda, ade) in &fit.grid {
                eprintln!(
                    "kinematic λ = {lambda}: {} keyframe ADE {ade:.2} px",
                    o.val_split
                );
            }
            let path = o
                .save_weights
                .clone()
                .unwrap_or_else(|| o.out.with_extension("safetensors"));
            write_atomic(&path, &fit.bytes)?;
            eprintln!(
                "kinematic: fitted on {} {} trajectories ({} scene features), λ = {} chosen on {} {}; weights in {}",
                fit.n_train,
                o.fit_split,
                fit.scene_names.len(),
                fit.lambda,
                fit.n_val,
                o.val_split,
                path.display()
            );
            (path, fit.bytes)
        }
    };
    let names = kinematic::scene_names(&path, &bytes)?;
    let model =
        Kinematic::from_safetensors(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    let k = model.layout().keyframes();
    if k != o.setting.observed_keyframes() {
        return Err(format!(
            "{}: fitted with {k} observed keyframes, the setting {} observes {}",
            path.display(),
            o.setting,
            o.setting.observed_keyframes()
        )
        .into());
    }
    Ok(kinematic::predict(
        dataset,
        o.split.as_deref(),
        o.setting,
        &model,
        &names,
    )?)
}
