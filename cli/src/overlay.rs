//! Drawing trajectories over frames in the paper's colours: observed yellow, ground truth
//! green, prediction red, a baseline blue.

use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_hollow_circle_mut, draw_line_segment_mut};
use sutureformer_core::geometry::PixelPoint;

/// Observed path colour.
pub const OBSERVED: Rgb<u8> = Rgb([255, 221, 0]);
/// Ground-truth colour.
pub const TRUTH: Rgb<u8> = Rgb([40, 220, 60]);
/// Prediction colour.
pub const PREDICTION: Rgb<u8> = Rgb([235, 40, 40]);
/// Baseline colour.
pub const BASELINE: Rgb<u8> = Rgb([40, 120, 255]);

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
