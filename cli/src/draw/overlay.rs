//! Drawing trajectories over frames in the paper's colours: observed yellow, ground truth
//! green, prediction red, a baseline blue.

use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_hollow_circle_mut, draw_line_segment_mut};
use sutureformer_core::geometry::PixelPoint;

use sutureformer_assets::PathKind;

/// Observed path colour (the palette of `sutureformer-assets`, which the page shares).
pub const OBSERVED: Rgb<u8> = Rgb(PathKind::Observed.rgb());
/// Ground-truth colour.
pub const TRUTH: Rgb<u8> = Rgb(PathKind::Truth.rgb());
/// Prediction colour.
pub const PREDICTION: Rgb<u8> = Rgb(PathKind::Prediction.rgb());
/// Baseline colour.
pub const BASELINE: Rgb<u8> = Rgb(PathKind::Baseline.rgb());

/// Draws a polyline `width` pixels thick (approximately: parallel offsets).
pub fn path(img: &mut RgbImage, points: &[PixelPoint], colour: Rgb<u8>, width: u32) {
    let half = width as f32 / 2.0;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let steps = width.max(1);
        for i in 0..steps {
            let o = i as f32 - half + 0.5;
            for (dx, dy) in [(o, 0.0), (0.0, o)] {
                draw_line_segment_mut(
                    img,
                    (a.x as f32 + dx, a.y as f32 + dy),
                    (b.x as f32 + dx, b.y as f32 + dy),
                    colour,
                );
            }
        }
    }
}

/// Draws a filled dot with a dark rim (keyframes, the current tip).
pub fn dot(img: &mut RgbImage, p: PixelPoint, colour: Rgb<u8>, radius: i32) {
    let c = (p.x.round() as i32, p.y.round() as i32);
    draw_filled_circle_mut(img, c, radius, colour);
    draw_hollow_circle_mut(img, c, radius + 1, Rgb([20, 20, 20]));
}

/// Height in pixels of one line of [`text`] at `scale`.
pub const fn text_height(scale: u32) -> u32 {
    8 * scale
}

/// Width in pixels of `s` drawn by [`text`] at `scale`.
pub fn text_width(s: &str, scale: u32) -> u32 {
    s.chars().count() as u32 * 8 * scale
}

/// Draws `s` with its top-left corner at `(x, y)` in an 8×8 bitmap font magnified
/// `scale` times (characters outside ASCII are drawn as `?`); pixels outside the image are
/// skipped.
pub fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, colour: Rgb<u8>, scale: u32) {
    let scale = i64::from(scale.max(1));
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    for (i, c) in s.chars().enumerate() {
        let code = if c.is_ascii() {
            c as usize
        } else {
            '?' as usize
        };
        let glyph = font8x8::legacy::BASIC_LEGACY[code];
        let x0 = x + i as i64 * 8 * scale;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (px, py) = (x0 + col * scale + dx, y + row as i64 * scale + dy);
                        if (0..w).contains(&px) && (0..h).contains(&py) {
                            img.put_pixel(px as u32, py as u32, colour);
                        }
                    }
                }
            }
        }
    }
}

/// Darkens the rectangle `(x, y, w, h)` (clipped to the image) to `1 - alpha` of its
/// brightness: a backdrop that keeps text legible over any frame.
pub fn shade(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, alpha: f32) {
    let keep = (1.0 - alpha).clamp(0.0, 1.0);
    for py in y..(y.saturating_add(h)).min(img.height()) {
        for px in x..(x.saturating_add(w)).min(img.width()) {
            let p = img.get_pixel_mut(px, py);
            for c in &mut p.0 {
                *c = (f32::from(*c) * keep).round() as u8;
            }
        }
    }
}

/// Draws a legend in the top-left corner: one line per entry, a colour swatch then the
/// label, on a shaded backdrop. Returns the legend's height.
pub fn legend(img: &mut RgbImage, entries: &[(Rgb<u8>, String)], scale: u32) -> u32 {
    let line = text_height(scale) + 4 * scale;
    let pad = 4 * scale;
    let swatch = 16 * scale;
    let width = entries
        .iter()
        .map(|(_, s)| text_width(s, scale))
        .max()
        .unwrap_or(0)
        + swatch
        + 4 * pad;
    let height = entries.len() as u32 * line + 2 * pad;
    shade(img, 0, 0, width, height, 0.65);
    for (i, (colour, label)) in entries.iter().enumerate() {
        let y = pad + i as u32 * line;
        let mid = (y + text_height(scale) / 2) as f64;
        let x0 = f64::from(pad);
        path(
            img,
            &[
                PixelPoint::new(x0, mid),
                PixelPoint::new(x0 + f64::from(swatch), mid),
            ],
            *colour,
            3 * scale,
        );
        text(
            img,
            i64::from(pad * 2 + swatch),
            i64::from(y),
            label,
            Rgb([240, 240, 240]),
            scale,
        );
    }
    height
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_draws_the_glyph_bits_scaled() {
        let mut img = RgbImage::new(20, 20);
        text(&mut img, 1, 2, "|", Rgb([255, 0, 0]), 2);
        let lit: Vec<(u32, u32)> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0[0] == 255)
            .map(|(x, y, _)| (x, y))
            .collect();
        // Every set bit (bit 0 = leftmost column) becomes a 2×2 block at (1, 2) + 2 (col, row).
        let glyph = font8x8::legacy::BASIC_LEGACY['|' as usize];
        let mut want = Vec::new();
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8u32 {
                if bits & (1 << col) != 0 {
                    for dy in 0..2 {
                        for dx in 0..2 {
                            want.push((1 + col * 2 + dx, 2 + row as u32 * 2 + dy));
                        }
                    }
                }
            }
        }
        want.sort_by_key(|&(x, y)| (y, x));
        assert!(!want.is_empty());
        assert_eq!(lit, want);
        assert_eq!(text_width("abc", 2), 48);
    }

    #[test]
    fn text_and_legend_clip_at_the_border() {
        let mut img = RgbImage::new(10, 6);
        text(&mut img, -20, -3, "hello, world", Rgb([255, 255, 255]), 3);
        let h = legend(&mut img, &[(PREDICTION, "prediction".to_string())], 1);
        assert_eq!(h, 12 + 8);
    }
}
