//! The clip the firmware example (`tests/cortex-m/examples/firmware.rs`) streams, defined
//! once so that its predicted path can be checked against the native one: a drawn
//! 320×240 clip of a moving tip with a keyframe every third frame, run through the
//! golden kinematic-guided student (`tests/golden/student-causal-kinematic`), 16 frames
//! observed and 8 predicted; [`path_hash`] of the predicted and guidance points is
//! committed in `tests/golden/firmware-hash.txt`. The firmware on the emulated
//! Cortex-M7 (by hand: `StreamState`, `observation`, `rollout`) and a native test (core's
//! `Session`, `tests/tests/golden.rs`) must both print it.

use sutureformer_core::geometry::Point;

/// The golden bundle the firmware runs.
pub const BUNDLE: &str = "student-causal-kinematic";
/// The frames streamed.
pub const MAX_T: usize = 16;
/// The frames predicted.
pub const N_PRED: usize = 8;
/// The camera's frame width.
pub const WIDTH: usize = 320;
/// The camera's frame height.
pub const HEIGHT: usize = 240;

/// The tip's pixel in camera frame `t` (a stand-in for the tracker or the annotation).
pub fn tip(t: usize) -> (i64, i64) {
    let t = t as i64;
    (90 + 7 * t, 150 - 4 * t + (t * t) / 8)
}

/// Whether camera frame `t` is a keyframe (an expert-annotated point, confidence 1; the
/// frames between carry a densified point of lower confidence, method.md §3).
pub fn is_keyframe(t: usize) -> bool {
    t.is_multiple_of(3)
}

/// The annotation confidence of frame `t`.
pub fn confidence(t: usize) -> f32 {
    if is_keyframe(t) { 1.0 } else { 0.75 }
}

/// Draws camera frame `t` (`WIDTH × HEIGHT × 3` RGB bytes): a shaded background and a
/// dark needle tip.
pub fn capture(t: usize, frame: &mut [u8]) {
    let (tx, ty) = tip(t);
    for (i, px) in frame.chunks_exact_mut(3).enumerate() {
        let (x, y) = ((i % WIDTH) as i64, (i / WIDTH) as i64);
        let near = (x - tx).abs() <= 2 && (y - ty).abs() <= 2;
        let base = if near { 20 } else { 120 + (x + y) % 90 };
        px.copy_from_slice(&[base as u8, (base / 2) as u8, (base / 3) as u8]);
    }
}

/// FNV-1a 64 of the predicted positions then the guidance points (normalised, the `f32`
/// bits of x and y, little-endian).
pub fn path_hash(positions: &[Point], goals: &[Point]) -> u64 {
    crate::fnv1a(
        positions
            .iter()
            .chain(goals)
            .flat_map(|p| [p.x.to_le_bytes(), p.y.to_le_bytes()])
            .flatten(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clip_is_what_the_firmware_draws() {
        assert_eq!(tip(0), (90, 150));
        assert_eq!(tip(8), (146, 126));
        assert!(is_keyframe(0) && is_keyframe(15) && !is_keyframe(16));
        let mut frame = vec![0u8; WIDTH * HEIGHT * 3];
        capture(0, &mut frame);
        assert_eq!(&frame[(150 * WIDTH + 90) * 3..][..3], &[20, 10, 6]);
        assert_eq!(&frame[..3], &[120, 60, 40]);
        assert_eq!(path_hash(&[], &[]), crate::fnv1a([]));
    }
}
