//! `sutureformer render`: the paper's overlays for one trajectory of a dataset, or a
//! contact sheet of a whole split — one thumbnail per trajectory, worst ADE of the first
//! method first, so a person sees where the model fails.
//!
//! Methods (`--methods`, comma-separated, drawn in order, the first red, the second blue,
//! then magenta, cyan, orange, white): `model` (the `--model` bundle, default the
//! embedded one, on the native runtime), an extrapolator name (`hold`,
//! `constant-velocity`, `quadratic`, `circle`), or `NAME=FILE` — predictions in the
//! `score` format (`{"<patient>/<trajectory>": [[x, y], ...]}`, e.g. from `baseline`).

use std::fmt::Write as _;
use std::path::PathBuf;

use image::RgbImage;
use rayon::prelude::*;
use serde::Serialize;
use sutureformer_bundle::Bundle;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::PixelPoint;
use sutureformer_core::metrics::{self, Protocol, Scores};
use sutureformer_core::split::Setting;

use sutureformer_data::dataset::TrajectoryRef;
use sutureformer_data::source::Source;
use sutureformer_eval::driver::{self as predict, Backend, PredictError};
use sutureformer_eval::score::Predictions;

use crate::args::{self, DatasetArgs};
use crate::draw::figure::{self, Layer, MORE_COLOURS};
use crate::draw::overlay::{self, BASELINE, OBSERVED, PREDICTION, TRUTH};
use crate::error::Error;

/// A method to draw.
#[derive(Debug, Clone)]
pub enum Method {
    /// The model bundle.
    Model,
    /// A non-learned extrapolator.
    Extrapolator(Extrapolator),
    /// Predictions read from a file.
    File {
        /// The legend name.
        name: String,
        /// The file.
        path: PathBuf,
    },
}

/// Parses one `--methods` entry.
pub fn parse_method(s: &str) -> Result<Method, String> {
    if s == "model" {
        return Ok(Method::Model);
    }
    if let Some((name, path)) = s.split_once('=') {
        if name.is_empty() || path.is_empty() {
            return Err(format!("{s:?}: expected NAME=FILE"));
        }
        return Ok(Method::File {
            name: name.to_string(),
            path: PathBuf::from(path),
        });
    }
    s.parse()
        .map(Method::Extrapolator)
        .map_err(|e: sutureformer_core::Error| {
            format!("{e}; a method is `model`, an extrapolator or NAME=FILE")
        })
}

/// The arguments of `sutureformer render`.
#[derive(Debug, Clone, clap::Args)]
#[command(group(clap::ArgGroup::new("what").required(true).args(["trajectory", "split"])))]
pub struct Args {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// One trajectory, <patient>/<trajectory>: its overlay.
    #[arg(long)]
    pub trajectory: Option<String>,
    /// A split (train, val or test): the contact sheet of its trajectories.
    #[arg(long)]
    pub split: Option<String>,
    /// Comma-separated methods, drawn in order (first red, second blue).
    #[arg(long, value_delimiter = ',', value_parser = parse_method, default_value = "model,quadratic")]
    pub methods: Vec<Method>,
    /// Model bundle folder for `model`; default: the embedded bundle.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Evaluation setting; default: the model's (kf6 without `model`).
    #[arg(long, value_parser = args::setting)]
    pub setting: Option<Setting>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Thumbnails per row of the contact sheet.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub columns: u32,
    /// Thumbnail width, pixels.
    #[arg(long, default_value_t = 320, value_parser = clap::value_parser!(u32).range(64..=2048))]
    pub thumb_width: u32,
}

/// The paths of one trajectory.
#[derive(Debug, Clone)]
pub struct Paths {
    /// The trajectory id.
    pub id: String,
    /// Observed pixels.
    pub observed: Vec<PixelPoint>,
    /// True pixels of the predicted frames.
    pub truth: Vec<PixelPoint>,
    /// Each method's prediction, in `--methods` order.
    pub methods: Vec<Vec<PixelPoint>>,
    /// Each method's keyframe-protocol scores.
    pub scores: Vec<Option<Scores>>,
}

/// A method with what it needs to run.
enum Ready {
    Model,
    Extrapolator(Extrapolator),
    File(Predictions, PathBuf),
}

fn colour(i: usize) -> image::Rgb<u8> {
    match i {
        0 => PREDICTION,
        1 => BASELINE,
        k => MORE_COLOURS[(k - 2) % MORE_COLOURS.len()],
    }
}

fn method_name(m: &Method, bundle: &Bundle) -> String {
    match m {
        Method::Model => bundle.manifest().name.clone(),
        Method::Extrapolator(e) => e.to_string(),
        Method::File { name, .. } => name.clone(),
    }
}

/// Predicts one trajectory with every method.
fn paths(
    source: &Source,
    methods: &[Ready],
    bundle: &Bundle,
    setting: Setting,
) -> Result<Paths, Box<dyn std::error::Error + Send + Sync>> {
    let t = &source.trajectory;
    let split = t.split(setting).map_err(|reason| PredictError::Skipped {
        trajectory: t.id.to_string(),
        setting,
        reason: reason.to_string(),
    })?;
    let pixels = t.pixels(0..t.labels.len());
    let observed = pixels[..split.n_obs].to_vec();
    let truth = pixels[split.n_obs..].to_vec();
    let is_keyframe: Vec<bool> = t.labels[split.n_obs..]
        .iter()
        .map(|l| l.is_keyframe)
        .collect();
    let id = t.id.to_string();
    let mut out = Vec::with_capacity(methods.len());
    for m in methods {
        out.push(match m {
            Ready::Model => {
                let options = predict::Options {
                    setting: Some(setting),
                    backend: Backend::Native,
                    live: false,
                };
                predict::predict(source, bundle, &options)?.predicted
            }
            Ready::Extrapolator(e) => {
                let obs: Vec<_> = observed.iter().map(|&p| t.frame.to_normalized(p)).collect();
                let mut g = vec![Default::default(); split.n_pred];
                e.extrapolate(&obs, t.frame, &mut g)?;
                g.iter().map(|&p| t.frame.to_pixels(p)).collect()
            }
            Ready::File(preds, path) => {
                let p = preds.get(&id).ok_or_else(|| {
                    format!("{}: no prediction for trajectory {id}", path.display())
                })?;
                if p.len() != split.n_pred {
                    return Err(format!(
                        "{}: trajectory {id}: {} points, the setting predicts {}",
                        path.display(),
                        p.len(),
                        split.n_pred
                    )
                    .into());
                }
                p.clone()
            }
        });
    }
    let scores = out
        .iter()
        .map(|p| {
            let mut row = vec![0.0; p.len().max(1)];
            metrics::score(p, &truth, &is_keyframe, Protocol::Keyframe, &mut row).ok()
        })
        .collect();
    Ok(Paths {
        id,
        observed,
        truth,
        methods: out,
        scores,
    })
}

fn layers(p: &Paths, names: &[String], scale: f64, labels: bool) -> Vec<Layer> {
    let s = |v: &[PixelPoint]| -> Vec<PixelPoint> {
        v.iter()
            .map(|q| PixelPoint::new(q.x * scale, q.y * scale))
            .collect()
    };
    let from_last = |v: &[PixelPoint]| -> Vec<PixelPoint> {
        let all: Vec<PixelPoint> = p.observed.last().into_iter().chain(v).copied().collect();
        s(&all)
    };
    let label = |t: String| labels.then_some(t);
    let mut out = vec![
        Layer {
            colour: OBSERVED,
            label: label("observed".to_string()),
            points: s(&p.observed),
        },
        Layer {
            colour: TRUTH,
            label: label("ground truth".to_string()),
            points: from_last(&p.truth),
        },
    ];
    // The first method on top: draw in reverse.
    for (i, m) in p.methods.iter().enumerate().rev() {
        let ade = p.scores[i].map_or(String::new(), |sc| format!(" (ADE {:.1} px)", sc.ade));
        out.push(Layer {
            colour: colour(i),
            label: label(format!("{}{ade}", names[i])),
            points: from_last(m),
        });
    }
    out
}

/// One thumbnail of the contact sheet: the last observed frame scaled to `width`, the
/// paths, and a caption (rank, id, the first method's ADE).
fn thumbnail(
    source: &Source,
    p: &Paths,
    names: &[String],
    rank: usize,
    width: u32,
) -> Result<RgbImage, Box<dyn std::error::Error + Send + Sync>> {
    let full = source.frame(p.observed.len() - 1)?;
    let f = f64::from(width) / f64::from(full.width());
    let h = ((f64::from(full.height()) * f).round() as u32).max(1);
    let mut img = image::imageops::resize(&full, width, h, image::imageops::FilterType::Triangle);
    let ade = p
        .scores
        .first()
        .copied()
        .flatten()
        .map_or("-".to_string(), |s| format!("{:.1}", s.ade));
    figure::draw(
        &mut img,
        &layers(p, names, f, false),
        &[format!("#{} {} ADE {ade}", rank + 1, p.id)],
    );
    Ok(img)
}

/// One row of the split's score table.
#[derive(Debug, Clone, Serialize)]
struct Row {
    id: String,
    ade: Vec<Option<f64>>,
    fde: Vec<Option<f64>>,
}

/// Runs `sutureformer render` and prints its report.
pub fn run(args: &Args) -> Result<(), Error> {
    print!("{}", render(args)?);
    Ok(())
}

/// Renders what `args` asks for; returns what `render` prints.
pub fn render(args: &Args) -> Result<String, Error> {
    let dataset = args.dataset.open()?;
    let folder;
    let embedded;
    let bundle: &Bundle = match &args.model {
        Some(dir) => {
            folder = sutureformer_eval::bundle::Bundle::open(dir)?;
            &folder
        }
        None => {
            embedded = sutureformer_assets::default_model()?;
            &embedded
        }
    };
    let uses_model = args.methods.iter().any(|m| matches!(m, Method::Model));
    let setting = match args.setting {
        Some(s) => s,
        None if uses_model => bundle.setting(),
        None => Setting::Kf6,
    };
    if uses_model && setting != bundle.setting() {
        return Err(PredictError::SettingMismatch {
            model: bundle.manifest().name.clone(),
            trained: bundle.setting(),
            requested: setting,
        }
        .into());
    }
    let mut ready = Vec::with_capacity(args.methods.len());
    for m in &args.methods {
        ready.push(match m {
            Method::Model => Ready::Model,
            Method::Extrapolator(e) => Ready::Extrapolator(*e),
            Method::File { path, .. } => Ready::File(
                sutureformer_eval::score::read_predictions(path)?,
                path.clone(),
            ),
        });
    }
    let names: Vec<String> = args
        .methods
        .iter()
        .map(|m| method_name(m, bundle))
        .collect();
    let stand_in = uses_model && sutureformer_assets::is_stand_in(bundle);
    let mut report = String::new();
    if stand_in {
        let _ = writeln!(
            report,
            "note: model {} is a random-weight stand-in until the trained student is bundled",
            bundle.manifest().name
        );
    }
    if let Some(id) = &args.trajectory {
        let source = Source::from_dataset(&dataset, id)?;
        let p = paths(&source, &ready, bundle, setting).map_err(|e| e.to_string())?;
        let mut img = source.frame(p.observed.len() - 1)?;
        figure::draw(
            &mut img,
            &layers(&p, &names, 1.0, true),
            &[format!("{} | {setting} | frame {}", p.id, p.observed.len())],
        );
        let file = args.out.join(format!("{}.png", p.id.replace('/', "_")));
        figure::write_png(&file, &img)?;
        for (n, s) in names.iter().zip(&p.scores) {
            if let Some(s) = s {
                let _ = writeln!(report, "{n}: ADE {:.1} px, FDE {:.1} px", s.ade, s.fde);
            }
        }
        let _ = writeln!(report, "wrote {}", file.display());
        return Ok(report);
    }
    let split = args.split.as_deref().unwrap_or_default();
    let refs: Vec<&TrajectoryRef> = dataset.select(Some(split))?;
    let results: Vec<Result<Option<(Source, Paths)>, String>> = refs
        .par_iter()
        .map(|r| {
            let source = Source::from_ref(&dataset, r).map_err(|e| e.to_string())?;
            if source.trajectory.split(setting).is_err() {
                return Ok(None);
            }
            let p = paths(&source, &ready, bundle, setting).map_err(|e| e.to_string())?;
            Ok(Some((source, p)))
        })
        .collect();
    let mut done = Vec::new();
    for r in results {
        if let Some(x) = r? {
            done.push(x);
        }
    }
    let skipped = refs.len() - done.len();
    let key = |p: &Paths| {
        p.scores
            .first()
            .copied()
            .flatten()
            .map_or(f64::INFINITY, |s| s.ade)
    };
    done.sort_by(|a, b| {
        key(&b.1)
            .total_cmp(&key(&a.1))
            .then_with(|| a.1.id.cmp(&b.1.id))
    });
    let thumbs = done
        .par_iter()
        .enumerate()
        .map(|(i, (s, p))| thumbnail(s, p, &names, i, args.thumb_width).map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, String>>()?;
    let sheet = contact_sheet(&thumbs, &names, args, setting, split, stand_in);
    let file = args.out.join(format!("contact-sheet-{split}.png"));
    figure::write_png(&file, &sheet)?;
    let rows: Vec<Row> = done
        .iter()
        .map(|(_, p)| Row {
            id: p.id.clone(),
            ade: p.scores.iter().map(|s| s.map(|s| s.ade)).collect(),
            fde: p.scores.iter().map(|s| s.map(|s| s.fde)).collect(),
        })
        .collect();
    let table = args.out.join(format!("scores-{split}.json"));
    #[derive(Serialize)]
    struct Table<'a> {
        split: &'a str,
        setting: String,
        protocol: &'static str,
        methods: &'a [String],
        skipped: usize,
        trajectories: Vec<Row>,
    }
    sutureformer_data::dataset::write_json(
        &table,
        &Table {
            split,
            setting: setting.to_string(),
            protocol: Protocol::Keyframe.name(),
            methods: &names,
            skipped,
            trajectories: rows,
        },
    )?;
    let _ = writeln!(
        report,
        "{} trajectories of split {split} ({skipped} skipped by {setting}), worst {} ADE first",
        done.len(),
        names.first().map_or("", String::as_str)
    );
    let _ = writeln!(report, "wrote {} and {}", file.display(), table.display());
    Ok(report)
}

/// The grid of thumbnails under a header with the legend.
fn contact_sheet(
    thumbs: &[RgbImage],
    names: &[String],
    args: &Args,
    setting: Setting,
    split: &str,
    stand_in: bool,
) -> RgbImage {
    let cols = args.columns.min(thumbs.len().max(1) as u32);
    let (tw, th) = thumbs
        .first()
        .map_or((args.thumb_width, args.thumb_width), |t| t.dimensions());
    let rows = (thumbs.len() as u32).div_ceil(cols).max(1);
    let s = 2;
    let line = overlay::text_height(s) + 4 * s;
    let header_lines = 2 + u32::from(stand_in);
    let header = header_lines * line + 2 * s;
    let gap = 4;
    let width = (cols * (tw + gap)).max(640);
    let mut sheet =
        RgbImage::from_pixel(width, header + rows * (th + gap), image::Rgb([24, 24, 24]));
    overlay::text(
        &mut sheet,
        8,
        i64::from(2 * s),
        &format!(
            "{} split {split}, {setting}: {} trajectories, worst {} ADE first",
            args.dataset.data.display(),
            thumbs.len(),
            names.first().map_or("", String::as_str)
        ),
        image::Rgb([240, 240, 240]),
        s,
    );
    let mut x = 8i64;
    let y = i64::from(2 * s + line);
    let mut legend: Vec<(image::Rgb<u8>, String)> =
        vec![(OBSERVED, "observed".into()), (TRUTH, "truth".into())];
    legend.extend(
        names
            .iter()
            .enumerate()
            .map(|(i, n)| (colour(i), n.clone())),
    );
    for (c, n) in legend {
        let mid = (y + i64::from(overlay::text_height(s) / 2)) as f64;
        overlay::path(
            &mut sheet,
            &[
                PixelPoint::new(x as f64, mid),
                PixelPoint::new(x as f64 + 24.0, mid),
            ],
            c,
            6,
        );
        overlay::text(&mut sheet, x + 32, y, &n, image::Rgb([240, 240, 240]), s);
        x += 48 + i64::from(overlay::text_width(&n, s));
    }
    if stand_in {
        overlay::text(
            &mut sheet,
            8,
            y + i64::from(line),
            "model: random-weight stand-in (not trained)",
            image::Rgb([255, 120, 120]),
            s,
        );
    }
    for (i, t) in thumbs.iter().enumerate() {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        image::imageops::replace(
            &mut sheet,
            t,
            i64::from(c * (tw + gap)),
            i64::from(header + r * (th + gap)),
        );
    }
    sheet
}
