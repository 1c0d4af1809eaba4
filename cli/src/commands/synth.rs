//! `sutureformer synth`: a synthetic suturing dataset in the reference layout
//! (`sutureformer-data`'s `synthetic` module), with optional preview frames.

use std::path::PathBuf;

use image::RgbImage;
use rayon::prelude::*;
use sutureformer_core::geometry::{FrameSize, PixelPoint};
use sutureformer_data::synthetic::{self as synth, Frames, Options, SynthError};
use sutureformer_synth::Generator;

use crate::args::{self, progress_bar};
use crate::draw::overlay;
use crate::error::Error;

/// The arguments of `sutureformer synth`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Output root.
    #[arg(long, required_unless_present = "print_config")]
    pub out: Option<PathBuf>,
    /// Print the scene distribution (the defaults, or --config's) as TOML and exit: a
    /// starting point for new distributions.
    #[arg(long)]
    pub print_config: bool,
    /// Number of patients (each with its own tissue, needle and surgeon style).
    #[arg(long, default_value_t = 50)]
    pub patients: u32,
    /// Trajectories (stitches) per patient.
    #[arg(long, default_value_t = 23)]
    pub trajectories_per_patient: u32,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scene distribution (TOML or JSON; missing fields take their defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Whether to write PNG frames (without them, frames re-render from dataset.json):
    /// `none` (labels only; frames are re-rendered on demand from dataset.json) or `png`
    /// (real PNG frames next to the labels).
    #[arg(long, default_value = "none", value_parser = args::choice::<Frames>(Frames::NAMES))]
    pub frames: Frames,
    /// Also write this many annotated sample frames and a contact sheet to OUT/preview/.
    #[arg(long, default_value_t = 0)]
    pub preview: usize,
}

/// Generates (or resumes) the dataset, or prints the configuration.
pub fn run(args: &Args) -> Result<(), Error> {
    let config = match &args.config {
        Some(path) => synth::read_config(path)?,
        None => sutureformer_synth::SceneConfig::default(),
    };
    if args.print_config {
        print!("{}", toml::to_string(&config)?);
        return Ok(());
    }
    let Some(out) = &args.out else {
        return Err("--out is required".into());
    };
    let options = Options {
        out: out.clone(),
        patients: args.patients,
        trajectories_per_patient: args.trajectories_per_patient,
        seed: args.seed,
        config,
        frames: args.frames,
    };
    let bar = progress_bar(
        u64::from(args.patients) * u64::from(args.trajectories_per_patient),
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
    if args.preview > 0 {
        let sheet = preview(&options, args.preview)?;
        eprintln!("preview: {}", sheet.display());
    }
    Ok(())
}

/// Writes `n` preview frames with the annotated paths drawn (dense labels green, true tip
/// path white, keyframes yellow, current tip red) and a contact sheet of them into
/// `<out>/preview/`; returns the contact sheet's path.
fn preview(options: &Options, n: usize) -> Result<PathBuf, SynthError> {
    let generator = Generator::new(options.config, options.seed)
        .map_err(|e| SynthError::Config(e.to_string()))?;
    let frame = FrameSize::new(options.config.width, options.config.height)
        .map_err(|e| SynthError::Config(e.to_string()))?;
    let dir = options.out.join("preview");
    let total = (options.patients * options.trajectories_per_patient) as usize;
    let n = n.min(total);
    let picks: Vec<(u32, u32, usize)> = (0..n)
        .map(|i| {
            let k = (i * total / n.max(1)) as u32;
            (
                k / options.trajectories_per_patient,
                k % options.trajectories_per_patient,
                i,
            )
        })
        .collect();
    let images = picks
        .par_iter()
        .map(|&(p, t, i)| {
            let clip = generator.clip(p, t);
            let err = |message: String| SynthError::Generate {
                trajectory: format!("{}/{}", synth::patient_id(p), synth::trajectory_id(t)),
                message,
            };
            let labels = synth::clip_labels(&clip, frame).map_err(|e| err(e.to_string()))?;
            // Show a frame a little after the middle keyframe: the needle in the bite.
            let keys = clip.keyframes();
            let f = keys[3 + i % 3].frame;
            let mut img = synth::render_image(&clip, f).map_err(|e| err(e.to_string()))?;
            let dense: Vec<PixelPoint> = labels
                .iter()
                .map(|l| PixelPoint::new(l.x as f64, l.y as f64))
                .collect();
            let truth: Vec<PixelPoint> = labels
                .iter()
                .filter_map(|l| l.truth.map(|[x, y]| PixelPoint::new(x, y)))
                .collect();
            overlay::path(&mut img, &truth, image::Rgb([240, 240, 240]), 1);
            overlay::path(&mut img, &dense, overlay::TRUTH, 3);
            for k in &keys {
                overlay::dot(&mut img, PixelPoint::new(k.x, k.y), overlay::OBSERVED, 6);
            }
            if let Some([x, y]) = clip.tip(f) {
                overlay::dot(&mut img, PixelPoint::new(x, y), overlay::PREDICTION, 4);
            }
            synth::write_png(&dir.join(format!("sample-{i:02}.png")), &img)?;
            Ok(img)
        })
        .collect::<Result<Vec<RgbImage>, SynthError>>()?;
    let cols = 4.min(n.max(1)) as u32;
    let rows = n.div_ceil(cols as usize).max(1) as u32;
    let (tw, th) = (frame.width() / 4, frame.height() / 4);
    let mut sheet = RgbImage::new(cols * tw, rows * th);
    for (i, img) in images.iter().enumerate() {
        let small = image::imageops::resize(img, tw, th, image::imageops::FilterType::Triangle);
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        image::imageops::replace(&mut sheet, &small, i64::from(c * tw), i64::from(r * th));
    }
    let sheet_path = dir.join("contact-sheet.png");
    synth::write_png(&sheet_path, &sheet)?;
    Ok(sheet_path)
}
