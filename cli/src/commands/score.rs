//! `sutureformer score`: ADE, FDE and discrete Fréchet distance of a predictions file on
//! a dataset.

use std::path::PathBuf;

use sutureformer_core::metrics::Protocol;
use sutureformer_core::split::Setting;
use sutureformer_eval::score::{self, Format};

use crate::args::{self, DatasetArgs};
use crate::error::Error;

/// The arguments of `sutureformer score`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Evaluation setting.
    #[arg(long, value_parser = args::setting)]
    pub setting: Setting,
    /// Predictions JSON: {"<patient>/<trajectory>": [[x, y], ...]}, pixels.
    #[arg(long)]
    pub pred: PathBuf,
    /// Score only this split (train, val or test); default: every trajectory.
    #[arg(long)]
    pub split: Option<String>,
    /// Which predicted frames are scored.
    #[arg(long, default_value = "keyframe", value_parser = args::protocol)]
    pub protocol: Protocol,
    /// Output format.
    #[arg(long, default_value = "table", value_parser = args::choice::<Format>(Format::NAMES))]
    pub format: Format,
}

/// Scores the predictions and prints the report.
pub fn run(args: &Args) -> Result<(), Error> {
    let dataset = args.dataset.open()?;
    let predictions = score::read_predictions(&args.pred)?;
    let report = score::score(
        &dataset,
        args.split.as_deref(),
        args.setting,
        args.protocol,
        &predictions,
    )?;
    for (id, reason) in &report.skipped {
        eprintln!("skipped {id}: {reason}");
    }
    if report.unused_predictions > 0 {
        eprintln!(
            "note: {} predictions belong to trajectories that were not scored",
            report.unused_predictions
        );
    }
    print!(
        "{}",
        report.render(args.format, args.setting, args.protocol)
    );
    Ok(())
}
