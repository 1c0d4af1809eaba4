//! The paper's figure for a prediction — the last observed frame with the observed path
//! yellow, ground truth green, the prediction red and the baseline blue, with a legend —
//! and the animated clip with the paths growing frame by frame.

use std::path::Path;

use image::{Rgb, RgbImage};
use rayon::prelude::*;
use sutureformer_core::geometry::PixelPoint;
use sutureformer_core::metrics::Protocol;

use sutureformer_data::atomic;
use sutureformer_data::source::{Source, SourceError};
use sutureformer_eval::driver::{BASELINE as BASELINE_METHOD, Prediction};

use crate::draw::overlay::{self, BASELINE, OBSERVED, PREDICTION, TRUTH};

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
pub const GIF_WIDTH: u32 = 480;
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

/// Bits per channel kept in animation frames.
pub const GIF_BITS: u32 = 4;

/// The animation's frame size for a clip's, and the scale factor (at most 1).
pub fn gif_size(frame: sutureformer_core::geometry::FrameSize) -> (u32, u32, f64) {
    let (w, h) = (f64::from(frame.width()), f64::from(frame.height()));
    let f = (f64::from(GIF_WIDTH) / w).min(1.0);
    (
        ((w * f).round() as u32).max(1),
        ((h * f).round() as u32).max(1),
        f,
    )
}

/// Animation frame `t`, scaled to at most [`GIF_WIDTH`] wide.
fn gif_frame(
    source: &Source,
    p: &Prediction,
    t: usize,
    legend: &[Layer],
) -> Result<RgbImage, FigureError> {
    let full = source.frame(t)?;
    let (w, h, f) = gif_size(source.frame_size());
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

/// Colours every animation frame keeps exactly: the paths', the text's and the dots' rim.
const EXACT: [Rgb<u8>; 6] = [
    OBSERVED,
    TRUTH,
    BASELINE,
    PREDICTION,
    Rgb([240, 240, 240]),
    Rgb([20, 20, 20]),
];

/// An animation frame's palette (RGB triplets, at most 256) and pixel indices: the
/// [`EXACT`] colours, then the most frequent colours at [`GIF_BITS`] bits per channel
/// (the middle of each bin); every other pixel takes its bin's nearest palette entry.
/// Sensor noise in the low bits would otherwise defeat the GIF's LZW compression, and a
/// quantiser trained on the whole frame would drop the thin paths' colours.
pub fn quantize(img: &RgbImage) -> (Vec<u8>, Vec<u8>) {
    const SHIFT: u32 = 8 - GIF_BITS;
    const BINS: usize = 1 << (3 * GIF_BITS);
    let bin = |p: &Rgb<u8>| -> usize {
        let [r, g, b] = p.0.map(|c| usize::from(c >> SHIFT));
        (r << (2 * GIF_BITS)) | (g << GIF_BITS) | b
    };
    let centre = |k: usize| -> [u8; 3] {
        let m = (1usize << GIF_BITS) - 1;
        let half = 1u8 << (SHIFT - 1);
        [k >> (2 * GIF_BITS), k >> GIF_BITS, k].map(|c| (((c & m) as u8) << SHIFT) | half)
    };
    let exact = |p: &Rgb<u8>| EXACT.iter().position(|e| e == p);
    let mut counts = vec![0u32; BINS];
    for p in img.pixels() {
        if exact(p).is_none() {
            counts[bin(p)] += 1;
        }
    }
    let mut used: Vec<usize> = (0..BINS).filter(|&k| counts[k] > 0).collect();
    used.sort_by(|&a, &b| counts[b].cmp(&counts[a]).then(a.cmp(&b)));
    let mut palette: Vec<[u8; 3]> = EXACT.iter().map(|c| c.0).collect();
    palette.extend(used.iter().take(256 - EXACT.len()).map(|&k| centre(k)));
    let mut table = vec![0u8; BINS];
    for &k in &used {
        let c = centre(k);
        let d = |q: &[u8; 3]| -> u32 {
            q.iter()
                .zip(c)
                .map(|(&a, b)| (i32::from(a) - i32::from(b)).unsigned_abs().pow(2))
                .sum()
        };
        let (i, _) = palette
            .iter()
            .enumerate()
            .skip(EXACT.len())
            .min_by_key(|(i, q)| (d(q), *i))
            .unwrap_or((0, &palette[0]));
        table[k] = i as u8;
    }
    let indices = img
        .pixels()
        .map(|p| exact(p).map_or(table[bin(p)], |i| i as u8))
        .collect();
    (palette.concat(), indices)
}

/// Frames rendered at once (bounds memory: each is a whole frame while it is drawn).
const GIF_BATCH: usize = 16;

/// Writes the animated clip: every frame, the paths growing (or, in live mode, the
/// prediction moving) frame by frame, the last frame held.
pub fn write_gif(path: &Path, source: &Source, p: &Prediction) -> Result<(), FigureError> {
    let encode_err = |e: gif::EncodingError| FigureError::Encode {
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
    let n = source.len();
    let (w, h, _) = gif_size(source.frame_size());
    let too_big = |_| FigureError::Encode {
        path: path.to_path_buf(),
        message: format!("frame {w}x{h} is too large for a GIF"),
    };
    let (w16, h16) = (
        u16::try_from(w).map_err(too_big)?,
        u16::try_from(h).map_err(too_big)?,
    );
    let mut bytes = Vec::new();
    let mut enc = gif::Encoder::new(&mut bytes, w16, h16, &[]).map_err(encode_err)?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(encode_err)?;
    for start in (0..n).step_by(GIF_BATCH) {
        let frames = (start..(start + GIF_BATCH).min(n))
            .into_par_iter()
            .map(|t| Ok(quantize(&gif_frame(source, p, t, &legend)?)))
            .collect::<Result<Vec<_>, FigureError>>()?;
        for (i, (palette, indices)) in frames.into_iter().enumerate() {
            let ms = if start + i + 1 == n {
                GIF_LAST_FRAME_MS
            } else {
                GIF_FRAME_MS
            };
            let frame = gif::Frame {
                width: w16,
                height: h16,
                delay: (ms / 10) as u16,
                palette: Some(palette),
                buffer: std::borrow::Cow::Owned(indices),
                ..gif::Frame::default()
            };
            enc.write_frame(&frame).map_err(encode_err)?;
        }
    }
    drop(enc);
    atomic::write_atomic(path, &bytes)?;
    Ok(())
}
