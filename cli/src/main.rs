//! `sutureformer`: the command-line tool of SutureFormer — the front end only. The
//! formats live in `sutureformer-data`, the methods, the prediction driver and the
//! tables in `sutureformer-eval`, the embedded model and clip in `sutureformer-assets`;
//! here: the arguments ([`args`], one module per command in [`commands`]), drawing
//! ([`draw`]) and the error report ([`error`]).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod args;
mod commands;
mod draw;
mod error;

use commands::*;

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
    Predict(predict::Args),
    /// Overlays for one trajectory, or a contact sheet of a split, worst ADE first.
    Render(render::Args),
    /// Densify expert keyframes into a per-frame labels file (natural cubic spline).
    Densify(densify::Args),
    /// Predict with an extrapolator or the fitted kinematic predictor; writes predictions in
    /// the `score` format.
    Baseline(baseline::Args),
    /// The results table (method.md §10): every method on every selected trajectory,
    /// ADE/FDE/FD under the keyframe and/or dense protocol, the best value per column marked.
    Eval(eval::Args),
    /// Generate a synthetic suturing dataset in the reference layout.
    Synth(synth::Args),
    /// Write the training-tensor shards (crops, guidance, expert actions, rewards).
    Prepare(prepare::Args),
    /// Time the native runtime against tract on one bundle (median latencies, ratios).
    #[cfg(feature = "onnx")]
    Bench(bench::Args),
    /// Stream a causal bundle frame by frame and check every `z_ctx` equals the full
    /// recompute bit for bit; print its deployment sizes (JSON). Fails on a mismatch.
    StreamCheck(stream_check::Args),
    /// Score predictions on a dataset: ADE, FDE and discrete Fréchet distance in pixels.
    Score(score::Args),
}

fn run(command: &Command) -> Result<(), error::Error> {
    match command {
        Command::Predict(a) => predict::run(a),
        Command::Render(a) => render::run(a),
        Command::Densify(a) => densify::run(a),
        Command::Baseline(a) => baseline::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Prepare(a) => prepare::run(a),
        #[cfg(feature = "onnx")]
        Command::Bench(a) => bench::run(a),
        Command::StreamCheck(a) => stream_check::run(a),
        Command::Score(a) => score::run(a),
    }
}

fn main() -> ExitCode {
    match run(&Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            for line in error::report(e.as_ref()) {
                eprintln!("{line}");
            }
            ExitCode::FAILURE
        }
    }
}
