//! The observation input of one observed frame (method.md §4): the crop centred on the
//! tip and the guidance channel.
//!
//! - Crop: the `S×S` window (the paper's `S = 128`) of rows `y_t - S/2 .. y_t + S/2 - 1`
//!   and columns `x_t - S/2 .. x_t + S/2 - 1` of the full-resolution RGB frame, no
//!   resampling; the tip sits at crop pixel `(S/2, S/2)`; pixels outside the frame are 0.
//! - Guidance: zeros, then every drawn observation point `j` puts `conf_j` at local
//!   `(y_j - y_t + S/2, x_j - x_t + S/2)` when that is inside the crop (the maximum where
//!   points collide), then a 3×3 maximum filter whose window is clipped at the crop
//!   border. Mode [`GuidanceMode::Window`] draws every observed point `0..n_obs`;
//!   [`GuidanceMode::Causal`] only `j <= t`. Prediction-phase points are never drawn.
//!
//! A point's 3×3 maximum filter equals drawing it as a 3×3 square clipped at the border,
//! which is what the code does: no scratch image is needed.
//!
//! Layout: channels `[R, G, B, guidance]`, CHW. [`observation`] writes `f32` with RGB
//! divided by 255 and guidance `round(255 c) / 255`; [`observation_u8`] writes bytes with
//! guidance `round(255 c)` (the training-tensor format, data-format.md §4). Both paths
//! carry the same quantised value, so a model never sees a guidance value at inference
//! that it was not trained on.

use core::fmt;
use core::str::FromStr;

use crate::geometry::FrameSize;
use crate::{Error, Result};

/// The paper's crop size.
pub const CROP: usize = 128;
/// The largest crop size accepted (keeps every index computation far from overflow).
pub const MAX_CROP: usize = 1024;

/// Which observation points the guidance channel of frame `t` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum GuidanceMode {
    /// Every observation-phase point (the reference behaviour; the teacher's default).
    #[default]
    Window,
    /// Only points up to the current frame, so a frame's input never changes after it
    /// arrives (streaming).
    Causal,
}

impl GuidanceMode {
    /// The mode's name, `window` or `causal`.
    pub const fn name(self) -> &'static str {
        match self {
            GuidanceMode::Window => "window",
            GuidanceMode::Causal => "causal",
        }
    }

    /// How many leading observation points frame `t` draws, of `n_obs`.
    pub const fn drawn(self, t: usize, n_obs: usize) -> usize {
        match self {
            GuidanceMode::Window => n_obs,
            GuidanceMode::Causal => {
                if t + 1 < n_obs {
                    t + 1
                } else {
                    n_obs
                }
            }
        }
    }
}

impl fmt::Display for GuidanceMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for GuidanceMode {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "window" => Ok(GuidanceMode::Window),
            "causal" => Ok(GuidanceMode::Causal),
            _ => Err(Error::UnknownName {
                what: "guidance mode (expected window or causal)",
            }),
        }
    }
}

/// The observed track of a trajectory: integer tip pixels and confidences, aligned.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    /// Tip pixels `(x, y)` of the observed frames, in time order.
    pub points: &'a [(i64, i64)],
    /// Confidence of each observed frame, in `[0, 1]`.
    pub confidence: &'a [f32],
}

impl Track<'_> {
    fn check(&self) -> Result<()> {
        if self.points.len() != self.confidence.len() {
            return Err(Error::LengthMismatch {
                what: "track confidences vs points",
                expected: self.points.len(),
                found: self.confidence.len(),
            });
        }
        if let Some(index) = self
            .confidence
            .iter()
            .position(|c| !(0.0..=1.0).contains(c))
        {
            return Err(Error::OutOfRange {
                what: "track confidence",
                index,
                value: f64::from(self.confidence[index]),
            });
        }
        Ok(())
    }
}

fn check_crop(size: usize) -> Result<()> {
    if size == 0 || !size.is_multiple_of(2) || size > MAX_CROP {
        return Err(Error::OutOfRange {
            what: "crop size (even, 2..=1024)",
            index: 0,
            value: size as f64,
        });
    }
    Ok(())
}

fn check_len(what: &'static str, len: usize, needed: usize) -> Result<()> {
    if len < needed {
        return Err(Error::BufferTooSmall {
            what,
            needed,
            available: len,
        });
    }
    Ok(())
}

/// Copies the crop centred on `(cx, cy)` out of an RGB frame (`H×W×3` bytes, row-major)
/// into `out` as CHW bytes (`3×S×S`); pixels outside the frame are 0.
pub fn crop_rgb(
    frame: &[u8],
    size: FrameSize,
    cx: i64,
    cy: i64,
    crop: usize,
    out: &mut [u8],
) -> Result<()> {
    check_crop(crop)?;
    let (w, h) = (size.width() as usize, size.height() as usize);
    // Checked: W*H*3 of a large frame size overflows `usize` (fuzz finding); no slice can
    // be that long, so the frame is refused.
    let expected = w.checked_mul(h).and_then(|n| n.checked_mul(3));
    if expected != Some(frame.len()) {
        return Err(Error::LengthMismatch {
            what: "RGB frame bytes vs W*H*3",
            expected: expected.unwrap_or(usize::MAX),
            found: frame.len(),
        });
    }
    let plane = crop * crop;
    check_len("RGB crop", out.len(), 3 * plane)?;
    let half = (crop / 2) as i64;
    let out = &mut out[..3 * plane];
    out.fill(0);
    // Saturating arithmetic: absurd centres only move the window off the frame.
    let (x0, y0) = (cx.saturating_sub(half), cy.saturating_sub(half));
    // Columns of a crop row that fall inside the frame.
    let c_lo = x0.saturating_neg().clamp(0, crop as i64) as usize;
    let c_hi = (w as i64).saturating_sub(x0).clamp(0, crop as i64) as usize;
    for r in 0..crop {
        let y = y0.saturating_add(r as i64);
        if y < 0 || y >= h as i64 {
            continue;
        }
        for c in c_lo..c_hi {
            let src = (y as usize * w + (x0 + c as i64) as usize) * 3;
            for ch in 0..3 {
                out[ch * plane + r * crop + c] = frame[src + ch];
            }
        }
    }
    Ok(())
}

/// The most pixels of one row that [`crop_rgba_rows`] reads at a time (a crop of the
/// paper's size reads each of its rows at once).
pub const RGBA_RUN: usize = CROP;

/// Copies the crop centred on `(cx, cy)` out of an RGBA frame (`H×W×4` bytes, row-major,
/// as a canvas's `ImageData` holds it) into `out` as CHW RGB bytes (`3×S×S`): the same
/// bytes [`crop_rgb`] cuts from the frame's RGB. Alpha is dropped; pixels outside the
/// frame are 0.
pub fn crop_rgba(
    frame: &[u8],
    size: FrameSize,
    cx: i64,
    cy: i64,
    crop: usize,
    out: &mut [u8],
) -> Result<()> {
    crop_rgba_rows(frame.len(), size, cx, cy, crop, out, |at, bytes| {
        // `crop_rgba_rows` checked `frame.len()` against the frame size and reads inside.
        if let Some(src) = frame.get(at..at + bytes.len()) {
            bytes.copy_from_slice(src);
        }
    })
}

/// [`crop_rgba`] of a frame of `len` bytes that is not in this memory (a JS typed
/// array): `read(at, bytes)` must fill `bytes` with the frame's bytes
/// `at .. at + bytes.len()`. Only the crop's pixels are read, in runs of at most
/// [`RGBA_RUN`] pixels of one row (64 KB for a 128-pixel crop, not a 4.5 MB frame).
pub fn crop_rgba_rows(
    len: usize,
    size: FrameSize,
    cx: i64,
    cy: i64,
    crop: usize,
    out: &mut [u8],
    mut read: impl FnMut(usize, &mut [u8]),
) -> Result<()> {
    check_crop(crop)?;
    let (w, h) = (size.width() as usize, size.height() as usize);
    let expected = w.checked_mul(h).and_then(|n| n.checked_mul(4));
    if expected != Some(len) {
        return Err(Error::LengthMismatch {
            what: "RGBA frame bytes vs W*H*4",
            expected: expected.unwrap_or(usize::MAX),
            found: len,
        });
    }
    let plane = crop * crop;
    check_len("RGB crop", out.len(), 3 * plane)?;
    let half = (crop / 2) as i64;
    let out = &mut out[..3 * plane];
    out.fill(0);
    // As in `crop_rgb`: saturating arithmetic, the columns inside the frame.
    let (x0, y0) = (cx.saturating_sub(half), cy.saturating_sub(half));
    let c_lo = x0.saturating_neg().clamp(0, crop as i64) as usize;
    let c_hi = (w as i64).saturating_sub(x0).clamp(0, crop as i64) as usize;
    let mut run = [0u8; 4 * RGBA_RUN];
    for r in 0..crop {
        let y = y0.saturating_add(r as i64);
        if y < 0 || y >= h as i64 {
            continue;
        }
        let mut c = c_lo;
        while c < c_hi {
            let n = (c_hi - c).min(RGBA_RUN);
            let bytes = &mut run[..4 * n];
            read((y as usize * w + (x0 + c as i64) as usize) * 4, bytes);
            for (i, px) in bytes.chunks_exact(4).enumerate() {
                for ch in 0..3 {
                    out[ch * plane + r * crop + c + i] = px[ch];
                }
            }
            c += n;
        }
    }
    Ok(())
}

/// Rearranges an already-cropped `S×S×3` (HWC) window, e.g. from a renderer that draws
/// only the crop, into CHW bytes.
pub fn window_to_chw(window: &[u8], crop: usize, out: &mut [u8]) -> Result<()> {
    hwc_to_chw(window, 3, "window bytes vs S*S*3", crop, out)
}

/// [`window_to_chw`] of an `S×S×4` RGBA window (e.g. a canvas's `getImageData` of the
/// crop, whose pixels outside the canvas are transparent black, as a crop's are 0);
/// alpha is dropped.
pub fn rgba_window_to_chw(window: &[u8], crop: usize, out: &mut [u8]) -> Result<()> {
    hwc_to_chw(window, 4, "RGBA window bytes vs S*S*4", crop, out)
}

/// The RGB of an `S×S×channels` HWC window as CHW bytes.
fn hwc_to_chw(
    window: &[u8],
    channels: usize,
    what: &'static str,
    crop: usize,
    out: &mut [u8],
) -> Result<()> {
    check_crop(crop)?;
    let plane = crop * crop;
    if window.len() != channels * plane {
        return Err(Error::LengthMismatch {
            what,
            expected: channels * plane,
            found: window.len(),
        });
    }
    check_len("RGB crop", out.len(), 3 * plane)?;
    for (i, px) in window.chunks_exact(channels).enumerate() {
        for ch in 0..3 {
            out[ch * plane + i] = px[ch];
        }
    }
    Ok(())
}

/// The pixels of one frame, in a form some source gives them; [`crop`](Self::crop)
/// turns any of them into the CHW RGB crop that [`observation`] takes.
#[derive(Debug, Clone, Copy)]
pub enum Pixels<'p> {
    /// The crop itself: `3×S×S` CHW bytes (from [`crop_rgb`], or a reader that crops).
    Crop(&'p [u8]),
    /// The `S×S` RGB window centred on the tip, HWC (`S×S×3`; a renderer that draws only
    /// the window).
    RgbWindow(&'p [u8]),
    /// The `S×S` RGBA window centred on the tip, HWC (`S×S×4`; a canvas's
    /// `getImageData(x - S/2, y - S/2, S, S)`).
    RgbaWindow(&'p [u8]),
    /// The whole RGB frame, HWC (`H×W×3`).
    Rgb(&'p [u8]),
    /// The whole RGBA frame, HWC (`H×W×4`, as `ImageData` holds it).
    Rgba(&'p [u8]),
}

impl Pixels<'_> {
    /// Writes the CHW RGB crop (`3×S×S` bytes) centred on tip pixel `(cx, cy)` of a frame
    /// of `size` into `out`. The windows and the crop are taken as centred on the tip
    /// already (only their lengths are checked); the whole frames are cropped.
    pub fn crop(
        self,
        size: FrameSize,
        cx: i64,
        cy: i64,
        crop: usize,
        out: &mut [u8],
    ) -> Result<()> {
        match self {
            Pixels::Crop(chw) => {
                check_crop(crop)?;
                let n = 3 * crop * crop;
                if chw.len() != n {
                    return Err(Error::LengthMismatch {
                        what: "crop bytes vs 3*S*S",
                        expected: n,
                        found: chw.len(),
                    });
                }
                check_len("RGB crop", out.len(), n)?;
                out[..n].copy_from_slice(chw);
                Ok(())
            }
            Pixels::RgbWindow(w) => window_to_chw(w, crop, out),
            Pixels::RgbaWindow(w) => rgba_window_to_chw(w, crop, out),
            Pixels::Rgb(f) => crop_rgb(f, size, cx, cy, crop, out),
            Pixels::Rgba(f) => crop_rgba(f, size, cx, cy, crop, out),
        }
    }
}

/// Draws the guidance channel of observed frame `t` into `out` (`S×S`), each point as
/// `value(conf)` with the 3×3 maximum filter applied; `zero` is the background.
fn draw_guidance<T: Copy + PartialOrd>(
    track: Track<'_>,
    t: usize,
    mode: GuidanceMode,
    crop: usize,
    zero: T,
    value: impl Fn(f32) -> T,
    out: &mut [T],
) -> Result<()> {
    check_crop(crop)?;
    track.check()?;
    let n_obs = track.points.len();
    if t >= n_obs {
        return Err(Error::OutOfRange {
            what: "observed frame index",
            index: t,
            value: t as f64,
        });
    }
    check_len("guidance channel", out.len(), crop * crop)?;
    let out = &mut out[..crop * crop];
    out.fill(zero);
    let (xt, yt) = track.points[t];
    let half = (crop / 2) as i64;
    let n = crop as i64;
    for j in 0..mode.drawn(t, n_obs) {
        let (xj, yj) = track.points[j];
        // Saturating differences: far-away points (or absurd inputs) just fall outside.
        let row = yj.saturating_sub(yt).saturating_add(half);
        let col = xj.saturating_sub(xt).saturating_add(half);
        if !(0..n).contains(&row) || !(0..n).contains(&col) {
            continue;
        }
        let v = value(track.confidence[j]);
        for r in (row - 1).max(0)..=(row + 1).min(n - 1) {
            for c in (col - 1).max(0)..=(col + 1).min(n - 1) {
                let cell = &mut out[r as usize * crop + c as usize];
                if v > *cell {
                    *cell = v;
                }
            }
        }
    }
    Ok(())
}

/// `round(255 c)`: a confidence as the training tensors store it (method.md §4).
fn quantise(c: f32) -> u8 {
    // `c` is checked to lie in [0, 1], so the value fits a byte.
    libm::roundf(255.0 * c) as u8
}

/// The `f32` guidance channel (`S×S`) of observed frame `t`: every drawn value is
/// quantised as the training tensors store it, `round(255 c) / 255` (method.md §4), so
/// it equals [`guidance_u8`] divided by 255 bit for bit.
pub fn guidance(
    track: Track<'_>,
    t: usize,
    mode: GuidanceMode,
    crop: usize,
    out: &mut [f32],
) -> Result<()> {
    draw_guidance(
        track,
        t,
        mode,
        crop,
        0.0,
        |c| f32::from(quantise(c)) / 255.0,
        out,
    )
}

/// The byte guidance channel (`S×S`) of observed frame `t`: `round(255 c)`.
pub fn guidance_u8(
    track: Track<'_>,
    t: usize,
    mode: GuidanceMode,
    crop: usize,
    out: &mut [u8],
) -> Result<()> {
    draw_guidance(track, t, mode, crop, 0, quantise, out)
}

/// Checks the sizes of an observation and splits `out` into its RGB and guidance parts.
fn split_observation<'o, T>(
    rgb_chw: &[u8],
    crop: usize,
    out: &'o mut [T],
) -> Result<(&'o mut [T], &'o mut [T])> {
    check_crop(crop)?;
    let plane = crop * crop;
    check_len("RGB crop", rgb_chw.len(), 3 * plane)?;
    check_len("observation", out.len(), 4 * plane)?;
    Ok(out[..4 * plane].split_at_mut(3 * plane))
}

/// The full `f32` input (`4×S×S`, CHW, RGB / 255 then guidance) of observed frame `t`
/// from its RGB crop (`3×S×S` CHW bytes, from [`crop_rgb`] or [`window_to_chw`]).
pub fn observation(
    rgb_chw: &[u8],
    track: Track<'_>,
    t: usize,
    mode: GuidanceMode,
    crop: usize,
    out: &mut [f32],
) -> Result<()> {
    let (rgb, g) = split_observation(rgb_chw, crop, out)?;
    guidance(track, t, mode, crop, g)?;
    for (o, &b) in rgb.iter_mut().zip(rgb_chw) {
        *o = f32::from(b) / 255.0;
    }
    Ok(())
}

/// The byte input (`4×S×S`, CHW, RGB then `round(255 c)` guidance) of observed frame `t`,
/// as stored in the training tensors.
pub fn observation_u8(
    rgb_chw: &[u8],
    track: Track<'_>,
    t: usize,
    mode: GuidanceMode,
    crop: usize,
    out: &mut [u8],
) -> Result<()> {
    let (rgb, g) = split_observation(rgb_chw, crop, out)?;
    let n = rgb.len();
    rgb.copy_from_slice(&rgb_chw[..n]);
    guidance_u8(track, t, mode, crop, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    /// A 10x6 frame whose pixel (x, y) is (x, y, x + 10 y).
    fn frame() -> (Vec<u8>, FrameSize) {
        let (w, h) = (10, 6);
        let mut f = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) * 3;
                f[i] = x as u8;
                f[i + 1] = y as u8;
                f[i + 2] = (x + 10 * y) as u8;
            }
        }
        (f, FrameSize::new(w as u32, h as u32).unwrap())
    }

    #[test]
    fn crop_centres_the_tip_and_zeroes_outside() {
        let (f, size) = frame();
        let s = 4; // rows cy-2..cy+1, cols cx-2..cx+1
        let mut out = vec![9u8; 3 * s * s];
        crop_rgb(&f, size, 1, 1, s, &mut out).unwrap();
        // Tip (1, 1) sits at crop (2, 2).
        let px = |out: &[u8], r: usize, c: usize| {
            (
                out[r * s + c],
                out[s * s + r * s + c],
                out[2 * s * s + r * s + c],
            )
        };
        assert_eq!(px(&out, 2, 2), (1, 1, 11));
        // Row 0 is y = -1 and column 0 is x = -1: outside, zero.
        assert_eq!(px(&out, 0, 3), (0, 0, 0));
        assert_eq!(px(&out, 3, 0), (0, 0, 0));
        assert_eq!(px(&out, 1, 1), (0, 0, 0));
        assert_eq!(px(&out, 3, 3), (2, 2, 22));
        // Bottom-right corner: tip (9, 5); rows 3..=6 (6 is outside), cols 7..=10.
        crop_rgb(&f, size, 9, 5, s, &mut out).unwrap();
        assert_eq!(px(&out, 2, 2), (9, 5, 59));
        assert_eq!(px(&out, 3, 2), (0, 0, 0));
        assert_eq!(px(&out, 2, 3), (0, 0, 0));
        assert_eq!(px(&out, 0, 0), (7, 3, 37));
        // Entirely outside the frame.
        crop_rgb(&f, size, 100, -100, s, &mut out).unwrap();
        assert!(out.iter().all(|&b| b == 0));
    }

    #[test]
    fn rgba_crops_equal_rgb_crops_anywhere() {
        // Wider than a run of `RGBA_RUN` pixels, so rows are read in several runs.
        let (w, h) = (2 * RGBA_RUN as u32 + 37, 23);
        let size = FrameSize::new(w, h).unwrap();
        let n = (w * h) as usize;
        let rgba: Vec<u8> = (0..n * 4).map(|i| (i * 31 % 251) as u8).collect();
        let rgb: Vec<u8> = rgba
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        for s in [16, 2 * RGBA_RUN + 2] {
            let centres = [
                (0, 0),
                (18, 11),
                (w as i64 - 1, 22),
                (-40, 5),
                (600, 60),
                (3, -7),
                (i64::MAX, i64::MIN),
            ];
            for (cx, cy) in centres {
                let mut want = vec![0u8; 3 * s * s];
                crop_rgb(&rgb, size, cx, cy, s, &mut want).unwrap();
                let mut got = vec![7u8; 3 * s * s];
                crop_rgba(&rgba, size, cx, cy, s, &mut got).unwrap();
                assert_eq!(got, want, "crop {s}, centre ({cx}, {cy})");
                let mut reads = 0;
                crop_rgba_rows(rgba.len(), size, cx, cy, s, &mut got, |at, b| {
                    reads += 1;
                    assert!(b.len() <= 4 * RGBA_RUN);
                    b.copy_from_slice(&rgba[at..at + b.len()]);
                })
                .unwrap();
                assert_eq!(got, want, "crop {s}, centre ({cx}, {cy}), by rows");
                assert!(reads <= s * s.div_ceil(RGBA_RUN));
            }
        }
        let mut out = vec![0u8; 3 * 16 * 16];
        assert!(crop_rgba(&rgba[1..], size, 0, 0, 16, &mut out).is_err());
        assert!(crop_rgba(&rgba, size, 0, 0, 16, &mut out[1..]).is_err());
        assert!(crop_rgba(&rgba, size, 0, 0, 15, &mut out).is_err());
    }

    #[test]
    fn every_form_of_pixels_gives_the_same_crop() {
        let (f, size) = frame();
        let s = 4;
        let rgba: Vec<u8> = f
            .chunks_exact(3)
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect();
        for (cx, cy) in [(1i64, 1i64), (9, 5), (5, 3)] {
            let mut want = vec![0u8; 3 * s * s];
            crop_rgb(&f, size, cx, cy, s, &mut want).unwrap();
            // The HWC windows of that crop, as a renderer or a canvas gives them.
            let mut rgb_win = vec![0u8; 3 * s * s];
            let mut rgba_win = vec![0u8; 4 * s * s];
            for i in 0..s * s {
                for ch in 0..3 {
                    rgb_win[3 * i + ch] = want[ch * s * s + i];
                    rgba_win[4 * i + ch] = want[ch * s * s + i];
                }
                rgba_win[4 * i + 3] = 255;
            }
            let forms = [
                Pixels::Crop(&want),
                Pixels::RgbWindow(&rgb_win),
                Pixels::RgbaWindow(&rgba_win),
                Pixels::Rgb(&f),
                Pixels::Rgba(&rgba),
            ];
            for p in forms {
                let mut got = vec![9u8; 3 * s * s];
                p.crop(size, cx, cy, s, &mut got).unwrap();
                assert_eq!(got, want, "{p:?}");
                assert!(p.crop(size, cx, cy, s, &mut got[1..]).is_err());
                assert!(p.crop(size, cx, cy, s + 2, &mut got).is_err());
            }
        }
        let mut out = vec![0u8; 3 * s * s];
        assert!(
            Pixels::Crop(&[0; 47])
                .crop(size, 0, 0, s, &mut out)
                .is_err()
        );
        assert!(
            Pixels::RgbaWindow(&[0; 48])
                .crop(size, 0, 0, s, &mut out)
                .is_err()
        );
    }

    #[test]
    fn window_path_equals_full_frame_path() {
        let (f, size) = frame();
        let s = 4;
        let (cx, cy) = (8i64, 1i64);
        let mut win = vec![0u8; s * s * 3];
        for r in 0..s {
            for c in 0..s {
                let (x, y) = (cx - 2 + c as i64, cy - 2 + r as i64);
                if (0..10).contains(&x) && (0..6).contains(&y) {
                    let i = ((y * 10 + x) * 3) as usize;
                    win[(r * s + c) * 3..][..3].copy_from_slice(&f[i..i + 3]);
                }
            }
        }
        let (mut a, mut b) = (vec![0u8; 3 * s * s], vec![0u8; 3 * s * s]);
        crop_rgb(&f, size, cx, cy, s, &mut a).unwrap();
        window_to_chw(&win, s, &mut b).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn guidance_window_mode_with_border_and_collisions() {
        let s = 8; // tip at local (4, 4)
        // t = 1 at (10, 10). Points: (7, 10) -> local (4, 1); (10, 10) -> (4, 4);
        // (10, 10) again with lower confidence (collision keeps the max);
        // (13, 6) -> local row 0, col 7: the 3x3 square is clipped at the corner;
        // (20, 20) -> outside, not drawn.
        let points = [(7, 10), (10, 10), (10, 10), (13, 6), (20, 20)];
        let conf = [0.5, 0.9, 0.45, 1.0, 1.0];
        let track = Track {
            points: &points,
            confidence: &conf,
        };
        let mut g = vec![0.0f32; s * s];
        guidance(track, 1, GuidanceMode::Window, s, &mut g).unwrap();
        let at = |r: usize, c: usize| g[r * s + c];
        // Values are quantised: 0.9 -> round(229.5) = 230 -> 230/255; 0.5 -> round(127.5)
        // = 128 -> 128/255 (round half away from zero).
        let (q09, q05) = (230.0f32 / 255.0, 128.0f32 / 255.0);
        assert_eq!(at(4, 4), q09);
        assert_eq!(at(3, 5), q09);
        assert_eq!(at(5, 3), q09);
        assert_eq!(at(4, 1), q05);
        assert_eq!(at(4, 0), q05);
        assert_eq!(at(4, 2), q05);
        // Column 3 belongs to the tip's square only.
        assert_eq!(at(4, 3), q09);
        assert_eq!(at(0, 7), 1.0);
        assert_eq!(at(1, 6), 1.0);
        assert_eq!(at(2, 7), 0.0);
        assert_eq!(at(7, 7), 0.0);
        let nonzero = g.iter().filter(|&&v| v > 0.0).count();
        // Tip square 9 + left square 9 (cols 0..=2, rows 3..=5) minus overlap 0 + corner 4.
        assert_eq!(nonzero, 9 + 9 + 4);
    }

    #[test]
    fn guidance_causal_mode_draws_only_the_past() {
        let s = 8;
        let points = [(10, 10), (11, 10), (12, 10)];
        let conf = [1.0, 0.5, 0.7];
        let track = Track {
            points: &points,
            confidence: &conf,
        };
        let (mut w, mut c) = (vec![0.0f32; s * s], vec![0.0f32; s * s]);
        guidance(track, 0, GuidanceMode::Window, s, &mut w).unwrap();
        guidance(track, 0, GuidanceMode::Causal, s, &mut c).unwrap();
        // Window at t = 0 sees (12, 10) at local (4, 6); causal does not.
        // 0.7 * 255 = 178.5 -> 179.
        assert_eq!(w[4 * s + 7], 179.0 / 255.0);
        assert_eq!(c[4 * s + 7], 0.0);
        assert_eq!(c[4 * s + 5], 1.0);
        // At the last observed frame both modes agree.
        guidance(track, 2, GuidanceMode::Window, s, &mut w).unwrap();
        guidance(track, 2, GuidanceMode::Causal, s, &mut c).unwrap();
        assert_eq!(w, c);
    }

    #[test]
    fn byte_and_float_observations_agree() {
        let (f, size) = frame();
        let s = 4;
        let points = [(3, 2), (4, 3)];
        let conf = [1.0, 0.45];
        let track = Track {
            points: &points,
            confidence: &conf,
        };
        let mut rgb = vec![0u8; 3 * s * s];
        crop_rgb(&f, size, 4, 3, s, &mut rgb).unwrap();
        let mut obs = vec![0.0f32; 4 * s * s];
        let mut obs8 = vec![0u8; 4 * s * s];
        observation(&rgb, track, 1, GuidanceMode::Window, s, &mut obs).unwrap();
        observation_u8(&rgb, track, 1, GuidanceMode::Window, s, &mut obs8).unwrap();
        for i in 0..3 * s * s {
            assert_eq!(obs[i], f32::from(obs8[i]) / 255.0);
        }
        // The f32 guidance is the stored byte / 255, bit for bit (method.md §4).
        for i in 3 * s * s..4 * s * s {
            assert_eq!(obs[i].to_bits(), (f32::from(obs8[i]) / 255.0).to_bits());
        }
        // 0.45 * 255 = 114.75 -> 115.
        assert!(obs8[3 * s * s..].contains(&115));
        assert!(obs8[3 * s * s..].contains(&255));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let (f, size) = frame();
        let mut out = vec![0u8; 3 * 16];
        assert!(crop_rgb(&f[1..], size, 0, 0, 4, &mut out).is_err());
        assert!(crop_rgb(&f, size, 0, 0, 3, &mut out).is_err());
        assert!(crop_rgb(&f, size, 0, 0, 8, &mut out).is_err());
        assert!(crop_rgb(&f, size, i64::MAX, i64::MIN, 4, &mut out).is_ok());
        let points = [(0, 0)];
        let mut g = vec![0.0f32; 16];
        let bad_conf = Track {
            points: &points,
            confidence: &[1.5],
        };
        assert!(guidance(bad_conf, 0, GuidanceMode::Window, 4, &mut g).is_err());
        let ok = Track {
            points: &points,
            confidence: &[1.0],
        };
        assert!(guidance(ok, 1, GuidanceMode::Window, 4, &mut g).is_err());
        let far = [(i64::MIN, i64::MAX), (i64::MAX, i64::MIN)];
        let t = Track {
            points: &far,
            confidence: &[1.0, 1.0],
        };
        assert!(guidance(t, 0, GuidanceMode::Window, 4, &mut g).is_ok());
        assert_eq!("causal".parse::<GuidanceMode>(), Ok(GuidanceMode::Causal));
        assert!("both".parse::<GuidanceMode>().is_err());
    }

    /// Fuzz finding (fuzz/ target `observe`): `W*H*3` overflowed for huge frame sizes
    /// instead of refusing the frame.
    #[test]
    fn huge_frame_sizes_are_refused_not_overflowed() {
        let mut out = vec![0u8; 3 * 16];
        for (w, h) in [(u32::MAX, u32::MAX), (u32::MAX, 2), (1 << 31, 1 << 31)] {
            let size = FrameSize::new(w, h).unwrap();
            let e = crop_rgb(&[0; 300], size, 0, 0, 4, &mut out).unwrap_err();
            assert!(
                matches!(e, Error::LengthMismatch { found: 300, .. }),
                "{w}x{h}: {e:?}"
            );
        }
    }
}
