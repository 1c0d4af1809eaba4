//! Argument groups and value parsers that several commands share, declared once.

use std::path::PathBuf;

use sutureformer_core::geometry::FrameSize;
use sutureformer_core::metrics::Protocol;
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::{Dataset, DatasetError};

/// A dataset on disk: its root, an optional split file and a declared frame size.
#[derive(Debug, Clone, clap::Args)]
pub struct DatasetArgs {
    /// Dataset root in the reference layout.
    #[arg(long)]
    pub data: PathBuf,
    /// Split file {"train": [...], "val": [...], "test": [...]} for datasets without
    /// dataset.json (or to override its split).
    #[arg(long)]
    pub splits: Option<PathBuf>,
    /// Frame size WxH for datasets that record it nowhere (no dataset.json, no
    /// width/height in the labels, no frames); must agree with any that do.
    #[arg(long, value_parser = frame_size)]
    pub frame_size: Option<FrameSize>,
}

impl DatasetArgs {
    /// Opens the dataset, with the split file and declared frame size if given.
    pub fn open(&self) -> Result<Dataset, DatasetError> {
        let dataset = Dataset::open(&self.data, self.splits.as_deref())?;
        match self.frame_size {
            Some(f) => dataset.with_frame_size(f),
            None => Ok(dataset),
        }
    }
}

/// An evaluation setting (kf6 or kf3).
pub fn setting(s: &str) -> Result<Setting, String> {
    s.parse()
        .map_err(|e: sutureformer_core::Error| e.to_string())
}

/// A guidance-channel mode (window or causal).
pub fn guidance(s: &str) -> Result<GuidanceMode, String> {
    s.parse()
        .map_err(|e: sutureformer_core::Error| e.to_string())
}

/// A scoring protocol (keyframe or dense).
pub fn protocol(s: &str) -> Result<Protocol, String> {
    s.parse()
        .map_err(|e: sutureformer_core::Error| e.to_string())
}

/// A frame size written `WxH` (e.g. `1264x902`).
pub fn frame_size(s: &str) -> Result<FrameSize, String> {
    sutureformer_data::dataset::parse_frame_size(s)
}

/// A parser for a library enum with `NAMES` and `FromStr`: the help lists the names.
pub fn choice<T>(names: &'static [&'static str]) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: std::str::FromStr<Err = String> + Clone + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(names).try_map(|s| s.parse::<T>())
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    bar
}
