//! Core's annotation, extrapolation and metrics on pixel paths, for the page: densifying
//! clicked keyframes, the non-learned baselines, and ADE / FDE / discrete Fréchet.

use sutureformer_core::annotate::{self, Keyframe, Label};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::metrics;

use crate::Error;
use crate::error::During;
use crate::predictor::MAX_PREDICT;

/// Densifies clicked keyframes (frame index, pixel x, pixel y; strictly increasing
/// frames, at least two) into one label per frame from the first to the last keyframe
/// (core's natural cubic spline, method.md §3).
pub fn densify(keyframes: &[Keyframe], frame: FrameSize) -> Result<Vec<Label>, Error> {
    annotate::densify_vec(keyframes, frame).during("densifying keyframes")
}

/// The extrapolator `method` continued `n_pred` frames past the observed pixel path
/// (method.md §7), in pixels.
pub fn extrapolate(
    method: Extrapolator,
    observed: &[PixelPoint],
    frame: FrameSize,
    n_pred: usize,
) -> Result<Vec<PixelPoint>, Error> {
    if n_pred == 0 || n_pred > MAX_PREDICT {
        return Err(Error::argument(
            "frames to extrapolate",
            format!("{n_pred} (1..={MAX_PREDICT})"),
        ));
    }
    let norm: Vec<Point> = observed.iter().map(|&p| frame.to_normalized(p)).collect();
    let mut out = vec![Point::default(); n_pred];
    method
        .extrapolate(&norm, frame, &mut out)
        .during("extrapolating")?;
    Ok(out.into_iter().map(|p| frame.to_pixels(p)).collect())
}

/// ADE, FDE and discrete Fréchet distance of one predicted path against the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathScores {
    /// Mean distance, pixels.
    pub ade: f64,
    /// Final distance, pixels.
    pub fde: f64,
    /// Discrete Fréchet distance, pixels.
    pub frechet: f64,
}

/// Scores `pred` against `truth` (equal lengths, at least one point) over every frame.
pub fn score(pred: &[PixelPoint], truth: &[PixelPoint]) -> Result<PathScores, Error> {
    let mut row = vec![0.0; pred.len().min(truth.len())];
    Ok(PathScores {
        ade: metrics::ade(pred, truth).during("ADE")?,
        fde: metrics::fde(pred, truth).during("FDE")?,
        frechet: metrics::frechet(pred, truth, &mut row).during("Fréchet distance")?,
    })
}

/// Pixel points from interleaved `[x0, y0, x1, y1, ...]`.
pub fn points(xy: &[f64]) -> Result<Vec<PixelPoint>, Error> {
    if !xy.len().is_multiple_of(2) {
        return Err(Error::argument(
            "points",
            format!("{} values; interleaved x, y pairs expected", xy.len()),
        ));
    }
    Ok(xy
        .chunks_exact(2)
        .map(|p| PixelPoint::new(p[0], p[1]))
        .collect())
}

/// Interleaved `[x0, y0, x1, y1, ...]` from pixel points.
pub fn interleave(points: &[PixelPoint]) -> Vec<f64> {
    points.iter().flat_map(|p| [p.x, p.y]).collect()
}
