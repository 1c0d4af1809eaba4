//! A model's observation of a trajectory, built in one place for every front end that
//! runs a bundle on a dataset or a clip (`predict`, `render`, `eval`): each observed
//! frame's crop around its tip and its guidance channel drawn from the observed points in
//! the model's guidance mode (method.md §4), in the `[T, 4, S, S]` layout the runtimes
//! take.

use sutureformer_core::geometry::{PixelPoint, Point};
use sutureformer_core::observe::{GuidanceMode, Track, observation};
use sutureformer_data::dataset::Trajectory;

/// The labelled track of a trajectory: integer pixels, confidences, normalised points and
/// keyframe flags, one per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Labelled {
    /// Tip pixels.
    pub pixels: Vec<(i64, i64)>,
    /// Annotation confidences.
    pub confidence: Vec<f32>,
    /// Tip points, normalised.
    pub normalized: Vec<Point>,
    /// Keyframe flags.
    pub is_keyframe: Vec<bool>,
}

impl Labelled {
    /// The track of every frame of `t`.
    pub fn of(t: &Trajectory) -> Self {
        let pixels: Vec<(i64, i64)> = t.labels.iter().map(|l| (l.x, l.y)).collect();
        Self {
            confidence: t.labels.iter().map(|l| l.confidence as f32).collect(),
            is_keyframe: t.labels.iter().map(|l| l.is_keyframe).collect(),
            normalized: pixels
                .iter()
                .map(|&(x, y)| t.frame.to_normalized(PixelPoint::new(x as f64, y as f64)))
                .collect(),
            pixels,
        }
    }
}

/// The `[n_obs, 4, S, S]` observation of frames `0..n_obs` of `track`: only the
/// `frames` listed are filled (the rest stay zero: the frames a model's stride drops,
/// which no runtime reads), each with the `3×S×S` CHW RGB crop `rgb_crop(k, tip, out)`
/// writes and its guidance channel drawn from the points `0..n_obs` in `mode`. `core`
/// wraps the core's refusals in the caller's error type.
pub fn observations<E>(
    track: &Labelled,
    n_obs: usize,
    frames: &[usize],
    mode: GuidanceMode,
    crop: usize,
    mut rgb_crop: impl FnMut(usize, (i64, i64), &mut [u8]) -> Result<(), E>,
    core: impl Fn(sutureformer_core::Error) -> E,
) -> Result<Vec<f32>, E> {
    let plane = 4 * crop * crop;
    let n_obs = n_obs.min(track.pixels.len()).min(track.confidence.len());
    let mut images = vec![0.0f32; n_obs * plane];
    let t = Track {
        points: &track.pixels[..n_obs],
        confidence: &track.confidence[..n_obs],
    };
    let mut rgb = vec![0u8; 3 * crop * crop];
    for (k, out) in images.chunks_exact_mut(plane).enumerate() {
        if !frames.contains(&k) {
            continue;
        }
        rgb_crop(k, track.pixels[k], &mut rgb)?;
        observation(&rgb, t, k, mode, crop, out).map_err(&core)?;
    }
    Ok(images)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sutureformer_core::geometry::FrameSize;
    use sutureformer_data::dataset::{Label, TrajectoryId};

    fn trajectory(n: usize) -> Trajectory {
        Trajectory {
            id: TrajectoryId {
                patient: "000".into(),
                trajectory: "000".into(),
            },
            dir: Default::default(),
            frame: FrameSize::new(64, 48).unwrap(),
            labels: (0..n)
                .map(|i| Label {
                    frame_file: format!("{i}.png"),
                    x: 10 + i as i64,
                    y: 20,
                    is_keyframe: i % 3 == 0,
                    confidence: if i % 3 == 0 { 1.0 } else { 0.5 },
                    frame_index: None,
                    truth: None,
                    tip_visible: None,
                })
                .collect(),
        }
    }

    #[test]
    fn only_the_listed_frames_are_filled_with_their_crop_and_guidance() {
        let t = trajectory(5);
        let track = Labelled::of(&t);
        assert_eq!(track.pixels[4], (14, 20));
        assert_eq!(track.is_keyframe, [true, false, false, true, false]);
        let crop = 8;
        let mut asked = Vec::new();
        let images = observations(
            &track,
            4,
            &[0, 3],
            GuidanceMode::Causal,
            crop,
            |k, tip, out: &mut [u8]| -> Result<(), String> {
                asked.push((k, tip));
                out.fill(255);
                Ok(())
            },
            |e| e.to_string(),
        )
        .unwrap();
        assert_eq!(asked, [(0, (10, 20)), (3, (13, 20))]);
        let plane = 4 * crop * crop;
        assert_eq!(images.len(), 4 * plane);
        // Frame 1 and 2 are untouched; frames 0 and 3 hold RGB 255 → 1.0.
        assert!(images[plane..3 * plane].iter().all(|&v| v == 0.0));
        assert!(images[..3 * crop * crop].iter().all(|&v| v == 1.0));
        assert!(
            images[3 * plane..3 * plane + 3 * crop * crop]
                .iter()
                .all(|&v| v == 1.0)
        );
        // A crop error is the caller's.
        let e = observations(
            &track,
            4,
            &[1],
            GuidanceMode::Window,
            crop,
            |_, _, _| Err("no frame"),
            |_| "core",
        )
        .unwrap_err();
        assert_eq!(e, "no frame");
    }
}
