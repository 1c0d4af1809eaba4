//! The paper's figure for a prediction — the last observed frame with the observed path
//! yellow, ground truth green, the prediction red and the baseline blue, with a legend —
//! and the animated clip with the paths growing frame by frame.

use std::path::Path;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, Rgb, RgbImage};
use rayon::prelude::*;
use sutureformer_core::geometry::PixelPoint;
use sutureformer_core::metrics::Protocol;

use crate::atomic;
use crate::overlay::{self, BASELINE, OBSERVED, PREDICTION, TRUTH};
use crate::predict::{BASELINE as BASELINE_METHOD, Prediction};
use crate::source::{Source, SourceError};

/// A figure or animation that cannot be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FigureError {
    /// A frame could not be produced.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// Encoding failed.
    #[error("cannot encode {}: {message}", path.display())]
    Encode {
        /// The output file.
        path: std::path::PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// Writing failed.
    #[error(transparent)]
    Write(#[from] atomic::WriteError),
}

/// One path of a figure.
#[derive(Debug, Clone)]
pub struct Layer {
    /// Its colour.
    pub colour: Rgb<u8>,
    /// Its legend entry (`None`: not in the legend).
    pub label: Option<String>,
    /// Its points, pixels.
    pub points: Vec<PixelPoint>,
}

/// Colours for further methods after the paper's red and blue.
pub const MORE_COLOURS: [Rgb<u8>; 4] = [
    Rgb([230, 60, 230]),
    Rgb([40, 220, 230]),
    Rgb([255, 150, 30]),
    Rgb([245, 245, 245]),
];

/// Line width and text scale for a frame: about 1 px of line per 400 px of width.
pub fn scale_for(width: u32) -> u32 {
    (width / 500).clamp(1, 4)
}

/// Draws `layers` in order (later on top), a dot at the end of each, and the legend of
/// the labelled ones; `footer` goes in the bottom-left corner.
pub fn draw(img: &mut RgbImage, layers: &[Layer], footer: &[String]) {
    let s = scale_for(img.width());
    for l in layers {
        overlay::path(img, &l.points, l.colour, 2 * s);
        if let Some(&last) = l.points.last() {
            overlay::dot(img, last, l.colour, 2 * s as i32 + 1);
        }
    }
    let entries: Vec<(Rgb<u8>, String)> = layers
        .iter()
        .filter_map(|l| l.label.clone().map(|t| (l.colour, t)))
        .collect();
    if !entries.is_empty() {
        overlay::legend(img, &entries, s);
    }
    let line = overlay::text_height(s) + 2 * s;
    let h = footer.len() as u32 * line + 2 * s;
    let w = footer
        .iter()
        .map(|t| overlay::text_width(t, s))
        .max()
        .unwrap_or(0)
        + 4 * s;
    if !footer.is_empty() {
        let y0 = img.height().saturating_sub(h);
        overlay::shade(img, 0, y0, w, h, 0.65);
        for (i, t) in footer.iter().enumerate() {
            let y = i64::from(y0 + s + i as u32 * line);
            overlay::text(img, i64::from(2 * s), y, t, Rgb([240, 240, 240]), s);
        }
    }
}

/// The path from the last observed point through `points`.
fn from_last(prediction: &Prediction, points: &[PixelPoint]) -> Vec<PixelPoint> {
    prediction
        .observed
        .last()
        .into_iter()
        .chain(points)
        .copied()
        .collect()
}

fn ade_label(prediction: &Prediction, points: &[PixelPoint]) -> String {
    match prediction.score(points, Protocol::Keyframe) {
        Some(s) => format!(" (ADE {:.1} px)", s.ade),
        None => String::new(),
    }
}

/// The four layers of the paper's figure for a prediction made at the K-th keyframe.
pub fn layers(prediction: &Prediction) -> Vec<Layer> {
    let p = prediction;
    vec![
        Layer {
            colour: OBSERVED,
            label: Some(format!("observed ({} frames)", p.n_obs())),
            points: p.observed.clone(),
        },
        Layer {
            colour: TRUTH,
            label: Some("ground truth".to_string()),
            points: from_last(p, &p.truth),
        },
        Layer {
            colour: BASELINE,
            label: Some(format!(
                "{BASELINE_METHOD} baseline{}",
                ade_label(p, &p.baseline)
            )),
            points: from_last(p, &p.baseline),
        },
        Layer {
            colour: PREDICTION,
            label: Some(format!(
                "prediction: {}{}",
                p.model.name,
                ade_label(p, &p.predicted)
            )),
            points: from_last(p, &p.predicted),
        },
    ]
}

/// The overlay: the last observed frame with [`layers`] and `footer`.
pub fn overlay_image(
    source: &Source,
    prediction: &Prediction,
    footer: &[String],
) -> Result<RgbImage, FigureError> {
    let mut img = source.frame(prediction.n_obs() - 1)?;
    draw(&mut img, &layers(prediction), footer);
    Ok(img)
}

/// Writes an image as PNG, atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<(), FigureError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| FigureError::Encode {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    atomic::write_atomic(path, &bytes)?;
    Ok(())
}

/// The widest frame of the animation, pixels (larger clips are scaled down).
pub const GIF_WIDTH: u32 = 640;
/// Display time of one animation frame.
pub const GIF_FRAME_MS: u32 = 50;
/// Display time of the last animation frame.
pub const GIF_LAST_FRAME_MS: u32 = 2000;

fn scaled(points: &[PixelPoint], f: f64) -> Vec<PixelPoint> {
    points
        .iter()
        .map(|p| PixelPoint::new(p.x * f, p.y * f))
        .collect()
}

/// The layers of animation frame `t`: the observed path up to `t`, then (after the
/// observation) truth, baseline and prediction up to `t`; in live mode the prediction made
/// at `t` and the truth to the end.
fn frame_layers(p: &Prediction, t: usize) -> Vec<Layer> {
    let all: Vec<PixelPoint> = p.observed.iter().chain(&p.truth).copied().collect();
    let n_obs = p.n_obs();
    let layer = |colour, points: Vec<PixelPoint>| Layer {
        colour,
        label: None,
        points,
    };
    if !p.live.is_empty() {
        let mut out = vec![layer(OBSERVED, all[..=t].to_vec())];
        if let Some(step) = p.live.iter().find(|s| s.frame == t) {
            let from =
                |pts: &[PixelPoint]| std::iter::once(all[t]).chain(pts.iter().copied()).collect();
            out.push(layer(TRUTH, all[t..].to_vec()));
            out.push(layer(BASELINE, from(&step.baseline)));
            out.push(layer(PREDICTION, from(&step.predicted)));
        }
        return out;
    }
    let mut out = vec![layer(OBSERVED, all[..=t.min(n_obs - 1)].to_vec())];
    if t >= n_obs {
        let k = t - n_obs + 1;
        out.push(layer(TRUTH, from_last(p, &p.truth[..k])));
        out.push(layer(BASELINE, from_last(p, &p.baseline[..k])));
        out.push(layer(PREDICTION, from_last(p, &p.predicted[..k])));
    }
    out
}

/// Animation frame `t`, scaled to at most [`GIF_WIDTH`] wide.
fn gif_frame(
    source: &Source,
    p: &Prediction,
    t: usize,
    legend: &[Layer],
) -> Result<RgbImage, FigureError> {
    let full = source.frame(t)?;
    let f = (f64::from(GIF_WIDTH) / f64::from(full.width())).min(1.0);
    let (w, h) = (
        ((f64::from(full.width()) * f).round() as u32).max(1),
        ((f64::from(full.height()) * f).round() as u32).max(1),
    );
    let mut img = if f < 1.0 {
        image::imageops::resize(&full, w, h, image::imageops::FilterType::Triangle)
    } else {
        full
    };
    let mut layers: Vec<Layer> = frame_layers(p, t)
        .into_iter()
        .map(|l| Layer {
            points: scaled(&l.points, f),
            ..l
        })
        .collect();
    // Empty-path legend entries so every frame shows the same legend.
    layers.extend(legend.iter().map(|l| Layer {
        points: Vec::new(),
        ..l.clone()
    }));
    let phase = if !p.live.is_empty() {
        "live"
    } else if t < p.n_obs() {
        "observing"
    } else {
        "predicting"
    };
    draw(
        &mut img,
        &layers,
        &[format!("frame {}/{}  {phase}", t + 1, source.len())],
    );
    Ok(img)
}

/// Frames rendered at once (bounds memory: each is a whole frame while it is drawn).
const GIF_BATCH: usize = 16;

/// Writes the animated clip: every frame, the paths growing (or, in live mode, the
/// prediction moving) frame by frame, the last frame held.
pub fn write_gif(path: &Path, source: &Source, p: &Prediction) -> Result<(), FigureError> {
    let encode_err = |e: image::ImageError| FigureError::Encode {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let legend: Vec<Layer> = layers(p)
        .into_iter()
        .map(|l| Layer {
            label: l
                .label
                .map(|s| s.split(" (").next().unwrap_or_default().to_string()),
            ..l
        })
        .collect();
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 30);
        enc.set_repeat(Repeat::Infinite).map_err(encode_err)?;
        let n = source.len();
        for start in (0..n).step_by(GIF_BATCH) {
            let frames = (start..(start + GIF_BATCH).min(n))
                .into_par_iter()
                .map(|t| gif_frame(source, p, t, &legend))
                .collect::<Result<Vec<_>, _>>()?;
            for (i, img) in frames.into_iter().enumerate() {
                let ms = if start + i + 1 == n {
                    GIF_LAST_FRAME_MS
                } else {
                    GIF_FRAME_MS
                };
                let rgba = image::DynamicImage::ImageRgb8(img).into_rgba8();
                enc.encode_frame(Frame::from_parts(
                    rgba,
                    0,
                    0,
                    Delay::from_numer_denom_ms(ms, 1),
                ))
                .map_err(encode_err)?;
            }
        }
    }
    atomic::write_atomic(path, &bytes)?;
    Ok(())
}
