//! `sutureformer densify`: expert keyframes in, a labels file in the reference format out
//! (method.md §3, data-format.md §1).

use std::path::PathBuf;

use sutureformer_data::dataset::{DatasetError, write_labels};
use sutureformer_data::keyframes::{KeyframesFile, densify_labels};

use crate::error::Error;

/// The arguments of `sutureformer densify`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Input JSON: {"width": W, "height": H, "keyframes": [{"frame_index": i, "x": .., "y": ..}, ...]}.
    #[arg(long)]
    pub keyframes: PathBuf,
    /// Output labels file in the reference format.
    #[arg(long)]
    pub out: PathBuf,
}

/// Reads the keyframes file and writes its labels file.
pub fn run(args: &Args) -> Result<(), Error> {
    let input = &args.keyframes;
    let bytes = std::fs::read(input).map_err(|source| DatasetError::Io {
        path: input.clone(),
        source,
    })?;
    let invalid = |message: String| DatasetError::Invalid {
        path: input.clone(),
        message,
    };
    let (frame, keys) = KeyframesFile::parse(&bytes).map_err(invalid)?;
    let labels = densify_labels(frame, &keys).map_err(|e| invalid(e.to_string()))?;
    write_labels(&args.out, frame, &labels)?;
    eprintln!("wrote {} labels to {}", labels.len(), args.out.display());
    Ok(())
}
