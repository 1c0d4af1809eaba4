//! `sutureformer prepare`: the training-tensor shards (`sutureformer-data`'s `shards`),
//! with the kinematic guidance fitted out of fold (`sutureformer-eval`).

use std::path::PathBuf;

use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::split::Setting;
use sutureformer_data::frames::{FrameInput, frame_source};
use sutureformer_data::shards::{self, Options};
use sutureformer_eval::kinematic_guidance;

use crate::args::{self, DatasetArgs, progress_bar};
use crate::error::Error;

/// The arguments of `sutureformer prepare`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Evaluation setting.
    #[arg(long, value_parser = args::setting)]
    pub setting: Setting,
    /// Output folder; shards go to OUT/<setting>-<guidance>/<split>/.
    #[arg(long)]
    pub out: PathBuf,
    /// Guidance-channel mode.
    #[arg(long, default_value = "window", value_parser = args::guidance)]
    pub guidance: GuidanceMode,
    /// Comma-separated splits to write; default: train,val,test when the dataset
    /// defines a split, else every trajectory into one folder `all`.
    #[arg(long, value_delimiter = ',')]
    pub split: Vec<String>,
    /// Crop size in pixels (even).
    #[arg(long, default_value_t = sutureformer_core::observe::CROP)]
    pub crop: usize,
    /// Trajectories per shard.
    #[arg(long, default_value_t = 32)]
    pub shard_trajectories: usize,
    /// Keep observed frames 0, S, 2S, ... and always the last observed one (their crops,
    /// coordinates and frame indices); guidance and extrapolation still use every
    /// observed point.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub obs_stride: u32,
    /// Where crops come from: `auto` renders them for synthetic datasets and reads
    /// PNGs otherwise (`png`: the PNG files named in the labels; `render`: the generator
    /// recorded in dataset.json).
    #[arg(long, default_value = "auto", value_parser = args::choice::<FrameInput>(FrameInput::NAMES))]
    pub frames: FrameInput,
    /// Also write `guidance_kinematic`: the path of this fitted `kinematic` predictor
    /// (`baseline --method kinematic --save-weights`, fitted on train), out of fold
    /// for the train patients (5 folds by patient, λ on val); copied beside the shards.
    #[arg(long)]
    pub kinematic: Option<PathBuf>,
}

/// Writes the shards of every requested split.
pub fn run(args: &Args) -> Result<(), Error> {
    let dataset = args.dataset.open()?;
    let setting = args.setting;
    let guidance = args.guidance;
    let (source, _) = frame_source(&dataset, args.frames)?;
    let kinematic = match &args.kinematic {
        Some(path) => {
            let bytes =
                std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            let k = kinematic_guidance::fit(&dataset, setting, path, bytes)?;
            let r = k.record();
            eprintln!(
                "kinematic guidance: {} folds, fold λ {:?}, fold val ADE {:?} px",
                r.folds, r.fold_lambdas, r.fold_val_ade
            );
            Some(std::sync::Arc::new(k))
        }
        None => None,
    };
    let split_names: Vec<Option<String>> = if !args.split.is_empty() {
        args.split.iter().cloned().map(Some).collect()
    } else if dataset.has_splits() {
        ["train", "val", "test"].map(|s| Some(s.to_string())).into()
    } else {
        vec![None]
    };
    let options = Options {
        setting,
        guidance,
        crop: args.crop,
        shard_trajectories: args.shard_trajectories,
        obs_stride: args.obs_stride as usize,
        kinematic,
    };
    for name in &split_names {
        let n = dataset.select(name.as_deref())?.len() as u64;
        let bar = progress_bar(n, &format!("prepare {}", name.as_deref().unwrap_or("all")));
        let index = shards::prepare_split(
            &dataset,
            name.as_deref(),
            &options,
            source.as_ref(),
            &args.out,
            &|k| bar.inc(k as u64),
        )?;
        bar.finish_and_clear();
        eprintln!(
            "{} {setting}-{guidance}: {} trajectories ({} skipped), {} observed and {} predicted frames in {} shards",
            index.split,
            index.trajectories,
            index.skipped.len(),
            index.observed_frames,
            index.predicted_frames,
            index.shards.len()
        );
    }
    Ok(())
}
