//! `sutureformer`: the command-line tool of SutureFormer.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sutureformer::baseline;
#[cfg(feature = "onnx")]
use sutureformer::bench;
#[cfg(feature = "onnx")]
use sutureformer::bundle::Bundle;
use sutureformer::dataset::Dataset;
use sutureformer::eval;
use sutureformer::kinematic;
use sutureformer::prepare;
use sutureformer::score::{self, Format};
use sutureformer::synth;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::metrics::Protocol;
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::split::Setting;

/// Needle-tip trajectory prediction for surgical suturing video.
#[derive(Debug, Parser)]
#[command(name = "sutureformer", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The main job: predict a clip's needle-tip path and write prediction.json,
    /// overlay.png and clip.gif. With no arguments: the embedded synthetic clip and the
    /// embedded model (the trained kf6 student, models/student-kf6).
    Predict(sutureformer::predict::Args),
    /// Overlays for one trajectory, or a contact sheet of a split, worst ADE first.
    Render(sutureformer::render::Args),
    /// Densify expert keyframes into a per-frame labels file (natural cubic spline).
    Densify {
        /// Input JSON: {"width": W, "height": H, "keyframes": [{"frame_index": i, "x": .., "y": ..}, ...]}.
        #[arg(long)]
        keyframes: PathBuf,
        /// Output labels file in the reference format.
        #[arg(long)]
        out: PathBuf,
    },
    /// Predict with an extrapolator or the fitted kinematic predictor; writes predictions in
    /// the `score` format.
    Baseline {
        /// Dataset root in the reference layout.
        #[arg(long)]
        data: PathBuf,
        /// Evaluation setting.
        #[arg(long, value_parser = parse_setting)]
        setting: Setting,
        /// The method: quadratic, circle, hold, constant-velocity, or kinematic (a ridge
        /// regression from the observed path, fitted on --fit-split, λ chosen on --val-split).
        #[arg(long)]
        method: baseline::Method,
        /// kinematic: dataset to fit on (default: --data).
        #[arg(long)]
        fit_data: Option<PathBuf>,
        /// kinematic: split of the fit dataset to fit on.
        #[arg(long, default_value = "train")]
        fit_split: String,
        /// kinematic: split of the fit dataset that chooses the ridge strength.
        #[arg(long, default_value = "val")]
        val_split: String,
        /// kinematic: also use every value of each trajectory's scene.json (the privileged
        /// probe).
        #[arg(long, conflicts_with = "weights")]
        scene_features: bool,
        /// kinematic: where the fitted weights go (default: --out with extension
        /// .safetensors).
        #[arg(long, conflicts_with = "weights")]
        save_weights: Option<PathBuf>,
        /// kinematic: predict with these weights instead of fitting.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Output predictions JSON.
        #[arg(long)]
        out: PathBuf,
        /// Predict only this split (train, val or test); default: every trajectory.
        #[arg(long)]
        split: Option<String>,
        /// Split file for datasets without dataset.json (or to override its split).
        #[arg(long)]
        splits: Option<PathBuf>,
        /// Frame size WxH for datasets that record it nowhere (no dataset.json, no
        /// width/height in the labels, no frames); must agree with any that do.
        #[arg(long, value_parser = sutureformer::dataset::parse_frame_size)]
        frame_size: Option<FrameSize>,
    },
    /// The results table (method.md §10): every method on every selected trajectory,
    /// ADE/FDE/FD under the keyframe and/or dense protocol, the best value per column marked.
    Eval {
        /// Dataset root in the reference layout.
        #[arg(long)]
        data: PathBuf,
        /// Evaluation setting.
        #[arg(long, value_parser = parse_setting)]
        setting: Setting,
        /// Evaluate only this split (train, val or test); default: every trajectory.
        #[arg(long)]
        split: Option<String>,
        /// Split file for datasets without dataset.json (or to override its split).
        #[arg(long)]
        splits: Option<PathBuf>,
        /// Methods, comma-separated: hold, constant-velocity, quadratic, circle, kinematic
        /// (fitted on the dataset's train split) and model bundles (a folder, or a name
        /// under --models).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "hold,constant-velocity,quadratic,circle,kinematic"
        )]
        methods: Vec<String>,
        /// Where bundle names are looked up.
        #[arg(long, default_value = "models")]
        models: PathBuf,
        /// Guidance for every bundle: its own extrapolator (`own`), another extrapolator,
        /// `kinematic` (fitted on the train split) or `oracle` (the true future points).
        #[arg(long, default_value = "own")]
        guidance: eval::Guidance,
        /// Protocols shown.
        #[arg(long, value_enum, default_value_t = eval::Protocols::Keyframe)]
        protocol: eval::Protocols,
        /// Output format.
        #[arg(long, value_enum, default_value_t = eval::Format::Table)]
        format: eval::Format,
        /// Also write every trajectory's scores by method (JSON).
        #[arg(long)]
        per_trajectory: Option<PathBuf>,
        /// Runtime for bundles.
        #[arg(long, value_enum, default_value_t = eval::Backend::Native)]
        backend: eval::Backend,
        /// Where bundles' crops come from (as for prepare).
        #[arg(long, value_enum, default_value_t = FrameInput::Auto)]
        frames: FrameInput,
        /// Frame size WxH for datasets that record it nowhere.
        #[arg(long, value_parser = sutureformer::dataset::parse_frame_size)]
        frame_size: Option<FrameSize>,
    },
    /// Generate a synthetic suturing dataset in the reference layout.
    Synth {
        /// Output root.
        #[arg(long, required_unless_present = "print_config")]
        out: Option<PathBuf>,
        /// Print the scene distribution (the defaults, or --config's) as TOML and exit: a
        /// starting point for new distributions.
        #[arg(long)]
        print_config: bool,
        /// Number of patients (each with its own tissue, needle and surgeon style).
        #[arg(long, default_value_t = 50)]
        patients: u32,
        /// Trajectories (stitches) per patient.
        #[arg(long, default_value_t = 23)]
        trajectories_per_patient: u32,
        /// Seed of every random choice.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Scene distribution (TOML or JSON; missing fields take their defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Whether to write PNG frames (without them, frames re-render from dataset.json).
        #[arg(long, value_enum, default_value_t = synth::Frames::None)]
        frames: synth::Frames,
        /// Also write this many annotated sample frames and a contact sheet to OUT/preview/.
        #[arg(long, default_value_t = 0)]
        preview: usize,
    },
    /// Write the training-tensor shards (crops, guidance, expert actions, rewards).
    Prepare {
        /// Dataset root in the reference layout.
        #[arg(long)]
        data: PathBuf,
        /// Evaluation setting.
        #[arg(long, value_parser = parse_setting)]
        setting: Setting,
        /// Output folder; shards go to OUT/<setting>-<guidance>/<split>/.
        #[arg(long)]
        out: PathBuf,
        /// Guidance-channel mode.
        #[arg(long, default_value = "window", value_parser = parse_guidance)]
        guidance: GuidanceMode,
        /// Comma-separated splits to write; default: train,val,test when the dataset
        /// defines a split, else every trajectory into one folder `all`.
        #[arg(long, value_delimiter = ',')]
        split: Vec<String>,
        /// Split file for datasets without dataset.json (or to override its split).
        #[arg(long)]
        splits: Option<PathBuf>,
        /// Crop size in pixels (even).
        #[arg(long, default_value_t = sutureformer_core::observe::CROP)]
        crop: usize,
        /// Trajectories per shard.
        #[arg(long, default_value_t = 32)]
        shard_trajectories: usize,
        /// Keep observed frames 0, S, 2S, ... and always the last observed one (their crops,
        /// coordinates and frame indices); guidance and extrapolation still use every
        /// observed point.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        obs_stride: u32,
        /// Frame size WxH for datasets that record it nowhere (no dataset.json, no
        /// width/height in the labels, no frames); must agree with any that do.
        #[arg(long, value_parser = sutureformer::dataset::parse_frame_size)]
        frame_size: Option<FrameSize>,
        /// Where crops come from: `auto` renders them for synthetic datasets and reads
        /// PNGs otherwise.
        #[arg(long, value_enum, default_value_t = FrameInput::Auto)]
        frames: FrameInput,
        /// Also write `guidance_kinematic`: the path of this fitted `kinematic` predictor
        /// (`baseline --method kinematic --save-weights`, fitted on train), out of fold
        /// for the train patients (5 folds by patient, λ on val); copied beside the shards.
        #[arg(long)]
        kinematic: Option<PathBuf>,
    },
    /// Time the native runtime against tract on one bundle (median latencies, ratios).
    #[cfg(feature = "onnx")]
    Bench {
        /// Model bundle folder (model.json, weights.safetensors, encoder.onnx, policy.onnx).
        #[arg(long)]
        model: PathBuf,
        /// Observed frames T per clip.
        #[arg(long, default_value_t = 16)]
        frames: usize,
        /// Predicted steps P of the whole-clip prediction.
        #[arg(long, default_value_t = 16)]
        predict: usize,
        /// Timed runs per figure.
        #[arg(long, default_value_t = 9)]
        repeats: usize,
        /// Output format.
        #[arg(long, value_enum, default_value_t = BenchFormat::Table)]
        format: BenchFormat,
    },
    /// Stream a causal bundle frame by frame and check every `z_ctx` equals the full
    /// recompute bit for bit; print its deployment sizes (JSON). Fails on a mismatch.
    StreamCheck {
        /// Model bundle folder (a `causal` model).
        #[arg(long)]
        model: PathBuf,
        /// safetensors file: `images` f32 [T,4,S,S], `coords` f32 [T,2], optionally
        /// `z_frames` f32 [T,D] (a reference z_ctx of every prefix).
        #[arg(long)]
        inputs: PathBuf,
        /// Clip length the reported stream memory is sized for.
        #[arg(long, default_value_t = 256)]
        budget_frames: usize,
        /// Largest accepted `max |native - z_frames| / max |z_frames|`.
        #[arg(long, default_value_t = 1e-4)]
        tolerance: f64,
    },
    /// Score predictions on a dataset: ADE, FDE and discrete Fréchet distance in pixels.
    Score {
        /// Dataset root in the reference layout.
        #[arg(long)]
        data: PathBuf,
        /// Evaluation setting.
        #[arg(long, value_parser = parse_setting)]
        setting: Setting,
        /// Predictions JSON: {"<patient>/<trajectory>": [[x, y], ...]}, pixels.
        #[arg(long)]
        pred: PathBuf,
        /// Score only this split (train, val or test); default: every trajectory.
        #[arg(long)]
        split: Option<String>,
        /// Split file {"train": [...], "val": [...], "test": [...]} for datasets without
        /// dataset.json (or to override its split).
        #[arg(long)]
        splits: Option<PathBuf>,
        /// Which predicted frames are scored.
        #[arg(long, default_value = "keyframe", value_parser = parse_protocol)]
        protocol: Protocol,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
        /// Frame size WxH for datasets that record it nowhere (no dataset.json, no
        /// width/height in the labels, no frames); must agree with any that do.
        #[arg(long, value_parser = sutureformer::dataset::parse_frame_size)]
        frame_size: Option<FrameSize>,
    },
}

/// Output formats of `bench`.
#[cfg(feature = "onnx")]
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum BenchFormat {
    /// A Markdown table.
    Table,
    /// One JSON object.
    Json,
}

/// Where `prepare` takes its crops from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum FrameInput {
    /// Render for synthetic datasets, read PNG files otherwise.
    Auto,
    /// Read the PNG files named in the labels.
    Png,
    /// Render with the generator recorded in dataset.json.
    Render,
}

fn parse_setting(s: &str) -> Result<Setting, String> {
    s.parse()
        .map_err(|e: sutureformer_core::Error| e.to_string())
}

fn parse_guidance(s: &str) -> Result<GuidanceMode, String> {
    s.parse()
        .map_err(|e: sutureformer_core::Error| e.to_string())
}

fn parse_protocol(s: &str) -> Result<Protocol, String> {
    s.parse()
        .map_err(|e: sutureformer_core::Error| e.to_string())
}

/// Opens a dataset, with the user's split file and declared frame size if given.
fn open_dataset(
    root: &std::path::Path,
    splits: Option<&std::path::Path>,
    frame_size: Option<FrameSize>,
) -> Result<Dataset, sutureformer::dataset::DatasetError> {
    let dataset = Dataset::open(root, splits)?;
    match frame_size {
        Some(f) => dataset.with_frame_size(f),
        None => Ok(dataset),
    }
}

/// The crop source `frames` asks for on `dataset`, and whether it reads frame files.
fn frame_source(
    dataset: &Dataset,
    frames: FrameInput,
    root: &std::path::Path,
) -> Result<(Box<dyn prepare::FrameSource>, bool), Box<dyn std::error::Error>> {
    let generator = dataset.manifest().and_then(synth::generator_of);
    Ok(match (frames, generator) {
        (FrameInput::Png, _) | (FrameInput::Auto, None) => (Box::new(prepare::PngFrames), true),
        (_, Some(g)) => (Box::new(prepare::SynthFrames::new(g?)), false),
        (FrameInput::Render, None) => {
            return Err(format!(
                "{}: not a synthetic dataset (no generator in dataset.json); use --frames png",
                root.display()
            )
            .into());
        }
    })
}

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    match cli.command {
        Command::Predict(args) => {
            let summary = sutureformer::predict::run(&args)?;
            match args.format {
                sutureformer::predict::SummaryFormat::Text => print!("{}", summary.text()),
                sutureformer::predict::SummaryFormat::Json => {
                    println!("{}", serde_json::to_string(&summary)?)
                }
            }
        }
        Command::Render(args) => print!("{}", sutureformer::render::run(&args)?),
        Command::Densify { keyframes, out } => {
            let n = sutureformer::densify::run(&keyframes, &out)?;
            eprintln!("wrote {n} labels to {}", out.display());
        }
        Command::Baseline {
            data,
            setting,
            method,
            fit_data,
            fit_split,
            val_split,
            scene_features,
            save_weights,
            weights,
            out,
            split,
            splits,
            frame_size,
        } => {
            let dataset = open_dataset(&data, splits.as_deref(), frame_size)?;
            let result = match method {
                baseline::Method::Extrapolator(e) => {
                    if fit_data.is_some()
                        || scene_features
                        || save_weights.is_some()
                        || weights.is_some()
                    {
                        return Err(format!(
                            "--fit-data, --scene-features, --save-weights and --weights are for --method kinematic, not {e}"
                        )
                        .into());
                    }
                    baseline::predict(&dataset, split.as_deref(), setting, e)?
                }
                baseline::Method::Kinematic => {
                    let opts = KinematicRun {
                        setting,
                        fit_data,
                        fit_split,
                        val_split,
                        scene_features,
                        save_weights,
                        weights,
                    };
                    run_kinematic(&dataset, split.as_deref(), &out, opts)?
                }
            };
            for (id, reason) in &result.skipped {
                eprintln!("skipped {id}: {reason}");
            }
            baseline::write_predictions(&out, &result.predictions)?;
            eprintln!(
                "wrote {method} predictions for {} trajectories ({} skipped) to {}",
                result.predictions.len(),
                result.skipped.len(),
                out.display()
            );
        }
        Command::Eval {
            data,
            setting,
            split,
            splits,
            methods,
            models,
            guidance,
            protocol,
            format,
            per_trajectory,
            backend,
            frames,
            frame_size,
        } => {
            let dataset = open_dataset(&data, splits.as_deref(), frame_size)?;
            let (source, check_frames) = frame_source(&dataset, frames, &data)?;
            let methods = methods
                .iter()
                .map(|m| Ok((m.clone(), eval::resolve(m, &models, &dataset, setting)?)))
                .collect::<Result<Vec<_>, eval::EvalError>>()?;
            let kinematic = match guidance {
                eval::Guidance::Kinematic => Some(eval::fit_kinematic(&dataset, setting)?),
                _ => None,
            };
            let options = eval::Options {
                setting,
                split: split.as_deref(),
                guidance,
                backend,
                frames: source.as_ref(),
                check_frames,
                kinematic: kinematic.as_deref(),
            };
            let total = dataset.select(split.as_deref())?.len() * methods.len();
            let bar = progress_bar(total as u64, "eval");
            let report = eval::evaluate(&dataset, &methods, &options, &|| bar.inc(1))?;
            bar.finish_and_clear();
            for (id, reason) in &report.skipped {
                eprintln!("skipped {id}: {reason}");
            }
            if let Some(path) = per_trajectory {
                sutureformer::atomic::write_atomic(&path, report.per_trajectory_json().as_bytes())?;
            }
            println!("{}", report.render(format, protocol, setting).trim_end());
        }
        Command::Synth {
            out,
            print_config,
            patients,
            trajectories_per_patient,
            seed,
            config,
            frames,
            preview,
        } => {
            let config = match config {
                Some(path) => synth::read_config(&path)?,
                None => sutureformer_synth::SceneConfig::default(),
            };
            if print_config {
                print!("{}", toml::to_string(&config)?);
                return Ok(());
            }
            let Some(out) = out else {
                return Err("--out is required".into());
            };
            let options = synth::Options {
                out: out.clone(),
                patients,
                trajectories_per_patient,
                seed,
                config,
                frames,
            };
            let bar = progress_bar(
                u64::from(patients) * u64::from(trajectories_per_patient),
                "synth",
            );
            let summary = synth::generate(&options, &|| bar.inc(1))?;
            bar.finish_and_clear();
            eprintln!(
                "{}: {} trajectories generated, {} already present",
                out.display(),
                summary.generated,
                summary.resumed
            );
            if preview > 0 {
                let sheet = synth::preview(&options, preview)?;
                eprintln!("preview: {}", sheet.display());
            }
        }
        Command::Prepare {
            data,
            setting,
            out,
            guidance,
            split,
            splits,
            crop,
            shard_trajectories,
            obs_stride,
            frame_size,
            frames,
            kinematic,
        } => {
            let dataset = open_dataset(&data, splits.as_deref(), frame_size)?;
            let (source, _) = frame_source(&dataset, frames, &data)?;
            let kinematic = match kinematic {
                Some(path) => {
                    let bytes = std::fs::read(&path)
                        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
                    let k = sutureformer::kinematic_guidance::KinematicGuidance::new(
                        &dataset, setting, &path, bytes,
                    )?;
                    let r = k.record();
                    eprintln!(
                        "kinematic guidance: {} folds, fold λ {:?}, fold val ADE {:?} px",
                        r.folds, r.fold_lambdas, r.fold_val_ade
                    );
                    Some(std::sync::Arc::new(k))
                }
                None => None,
            };
            let split_names: Vec<Option<String>> = if !split.is_empty() {
                split.into_iter().map(Some).collect()
            } else if dataset.has_splits() {
                ["train", "val", "test"].map(|s| Some(s.to_string())).into()
            } else {
                vec![None]
            };
            let options = prepare::Options {
                setting,
                guidance,
                crop,
                shard_trajectories,
                obs_stride: obs_stride as usize,
                kinematic,
            };
            for name in &split_names {
                let n = dataset.select(name.as_deref())?.len() as u64;
                let bar = progress_bar(n, &format!("prepare {}", name.as_deref().unwrap_or("all")));
                let index = prepare::prepare_split(
                    &dataset,
                    name.as_deref(),
                    &options,
                    source.as_ref(),
                    &out,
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
        }
        #[cfg(feature = "onnx")]
        Command::Bench {
            model,
            frames,
            predict,
            repeats,
            format,
        } => {
            let bundle = Bundle::open(&model)?;
            let report = bench::run(
                &bundle,
                bench::Options {
                    frames,
                    predict,
                    repeats,
                },
            )?;
            match format {
                BenchFormat::Table => print!("{}", report.table()),
                BenchFormat::Json => println!("{}", serde_json::to_string(&report)?),
            }
        }
        Command::StreamCheck {
            model,
            inputs,
            budget_frames,
            tolerance,
        } => {
            let bundle = sutureformer::bundle::Bundle::open(&model)?;
            let report = sutureformer::streamcheck::run(&bundle, &inputs, budget_frames)?;
            println!("{}", serde_json::to_string(&report)?);
            if !report.bit_identical {
                return Err(format!(
                    "{}: streamed z_ctx differs from the full recompute at frames {:?}",
                    model.display(),
                    report.mismatched_frames
                )
                .into());
            }
            if let Some(err) = report.reference_max_rel
                && (err.is_nan() || err > tolerance)
            {
                return Err(format!(
                    "{}: z_ctx differs from the reference z_frames (max_rel {err:e} > {tolerance:e})",
                    model.display()
                )
                .into());
            }
        }
        Command::Score {
            data,
            setting,
            pred,
            split,
            splits,
            protocol,
            format,
            frame_size,
        } => {
            let dataset = open_dataset(&data, splits.as_deref(), frame_size)?;
            let predictions = score::read_predictions(&pred)?;
            let report = score::score(&dataset, split.as_deref(), setting, protocol, &predictions)?;
            for (id, reason) in &report.skipped {
                eprintln!("skipped {id}: {reason}");
            }
            if report.unused_predictions > 0 {
                eprintln!(
                    "note: {} predictions belong to trajectories that were not scored",
                    report.unused_predictions
                );
            }
            print!("{}", report.render(format, setting, protocol));
        }
    }
    Ok(())
}

/// The kinematic-only options of `baseline`.
struct KinematicRun {
    setting: Setting,
    fit_data: Option<PathBuf>,
    fit_split: String,
    val_split: String,
    scene_features: bool,
    save_weights: Option<PathBuf>,
    weights: Option<PathBuf>,
}

/// Fits (or loads) the kinematic predictor and predicts the selected trajectories.
fn run_kinematic(
    dataset: &Dataset,
    split: Option<&str>,
    out: &std::path::Path,
    o: KinematicRun,
) -> Result<baseline::BaselineOutput, Box<dyn std::error::Error>> {
    let (path, bytes) = match o.weights {
        Some(path) => {
            let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            (path, bytes)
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
                .unwrap_or_else(|| out.with_extension("safetensors"));
            sutureformer::atomic::write_atomic(&path, &fit.bytes)?;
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
        dataset, split, o.setting, &model, &names,
    )?)
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            let mut source = e.source();
            while let Some(s) = source {
                eprintln!("  caused by: {s}");
                source = s.source();
            }
            ExitCode::FAILURE
        }
    }
}
