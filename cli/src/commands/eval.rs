//! `sutureformer eval`: the results table (method.md §10).

use std::path::PathBuf;

use sutureformer_core::split::Setting;
use sutureformer_data::atomic::write_atomic;
use sutureformer_data::frames::{FrameInput, frame_source};
use sutureformer_eval::evaluate::{self, Backend, EvalError, Format, Guidance, Protocols};

use crate::args::{self, DatasetArgs, progress_bar};
use crate::error::Error;

/// The arguments of `sutureformer eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Evaluation setting.
    #[arg(long, value_parser = args::setting)]
    pub setting: Setting,
    /// Evaluate only this split (train, val or test); default: every trajectory.
    #[arg(long)]
    pub split: Option<String>,
    /// Methods, comma-separated: hold, constant-velocity, quadratic, circle, kinematic
    /// (fitted on the dataset's train split) and model bundles (a folder, or a name
    /// under --models).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "hold,constant-velocity,quadratic,circle,kinematic"
    )]
    pub methods: Vec<String>,
    /// Where bundle names are looked up.
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// Guidance for every bundle: its own extrapolator (`own`), another extrapolator,
    /// `kinematic` (fitted on the train split) or `oracle` (the true future points).
    #[arg(long, default_value = "own")]
    pub guidance: Guidance,
    /// Protocols shown.
    #[arg(long, default_value = "keyframe", value_parser = args::choice::<Protocols>(Protocols::NAMES))]
    pub protocol: Protocols,
    /// Output format.
    #[arg(long, default_value = "table", value_parser = args::choice::<Format>(Format::NAMES))]
    pub format: Format,
    /// Also write every trajectory's scores by method (JSON).
    #[arg(long)]
    pub per_trajectory: Option<PathBuf>,
    /// Runtime for bundles.
    #[arg(long, default_value = "native", value_parser = args::choice::<Backend>(Backend::NAMES))]
    pub backend: Backend,
    /// Where bundles' crops come from (as for prepare).
    #[arg(long, default_value = "auto", value_parser = args::choice::<FrameInput>(FrameInput::NAMES))]
    pub frames: FrameInput,
}

/// Evaluates every method and prints the table.
pub fn run(args: &Args) -> Result<(), Error> {
    let dataset = args.dataset.open()?;
    let setting = args.setting;
    let (source, check_frames) = frame_source(&dataset, args.frames)?;
    let methods = args
        .methods
        .iter()
        .map(|m| {
            Ok((
                m.clone(),
                evaluate::resolve(m, &args.models, &dataset, setting)?,
            ))
        })
        .collect::<Result<Vec<_>, EvalError>>()?;
    let kinematic = match args.guidance {
        Guidance::Kinematic => Some(evaluate::fit_kinematic(&dataset, setting)?),
        _ => None,
    };
    let options = evaluate::Options {
        setting,
        split: args.split.as_deref(),
        guidance: args.guidance,
        backend: args.backend,
        frames: source.as_ref(),
        check_frames,
        kinematic: kinematic.as_deref(),
    };
    let total = dataset.select(args.split.as_deref())?.len() * methods.len();
    let bar = progress_bar(total as u64, "eval");
    let report = evaluate::evaluate(&dataset, &methods, &options, &|| bar.inc(1))?;
    bar.finish_and_clear();
    for (id, reason) in &report.skipped {
        eprintln!("skipped {id}: {reason}");
    }
    if let Some(path) = &args.per_trajectory {
        write_atomic(path, report.per_trajectory_json().as_bytes())?;
    }
    println!(
        "{}",
        report
            .render(args.format, args.protocol, setting)
            .trim_end()
    );
    Ok(())
}
