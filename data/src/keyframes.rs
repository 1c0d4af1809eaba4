//! Expert keyframes and their labels: the keyframes file that `sutureformer densify`
//! reads, the mapping of a synthetic clip's keyframes, and their densification into
//! labels in the reference format (method.md §3, data-format.md §1) — one mapping, used
//! by `synth`, `densify`, the CLI's embedded clip and the browser's.

use serde::Deserialize;
use sutureformer_core::annotate::{self, Keyframe};
use sutureformer_core::geometry::FrameSize;
use sutureformer_synth::Clip;

use crate::labels::Label;

/// The input: `{"width": W, "height": H, "keyframes": [{"frame_index": i, "x": .., "y": ..}]}`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframesFile {
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// The keyframes, in time order.
    pub keyframes: Vec<KeyframeIn>,
}

/// One keyframe of the input.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframeIn {
    /// Video frame number.
    pub frame_index: u32,
    /// Tip column in pixels.
    pub x: f64,
    /// Tip row in pixels.
    pub y: f64,
}

impl KeyframesFile {
    /// Parses a keyframes file (unknown fields refused) into its frame size and keyframes.
    pub fn parse(bytes: &[u8]) -> Result<(FrameSize, Vec<Keyframe>), String> {
        let file: KeyframesFile =
            serde_json::from_slice(bytes).map_err(|e| format!("invalid JSON: {e}"))?;
        let frame = FrameSize::new(file.width, file.height).map_err(|e| e.to_string())?;
        let keys = file
            .keyframes
            .iter()
            .map(|k| Keyframe {
                frame_index: k.frame_index,
                x: k.x,
                y: k.y,
            })
            .collect();
        Ok((frame, keys))
    }
}

/// A synthetic clip's expert-style keyframes (integer pixels, as an annotator clicks).
pub fn clip_keyframes(clip: &Clip) -> Vec<Keyframe> {
    clip.keyframes()
        .iter()
        .map(|k| Keyframe {
            frame_index: k.frame,
            x: k.x,
            y: k.y,
        })
        .collect()
}

/// The labels of a synthetic clip: core's densification of its keyframes
/// ([`densify_labels`]) plus the rendered truth (`true_x/true_y`, `tip_visible`).
pub fn clip_labels(clip: &Clip, frame: FrameSize) -> Result<Vec<Label>, sutureformer_core::Error> {
    let mut labels = densify_labels(frame, &clip_keyframes(clip))?;
    for l in &mut labels {
        let f = l.frame_index.unwrap_or(0);
        l.truth = clip.tip(f);
        l.tip_visible = clip.tip_visible(f);
    }
    Ok(labels)
}

/// The frame file name the labels use for a video frame: `{frame_index:06}.png`.
pub fn frame_file_name(frame_index: u32) -> String {
    format!("{frame_index:06}.png")
}

/// Densifies keyframes into labels (frame files named by [`frame_file_name`]).
pub fn densify_labels(
    frame: FrameSize,
    keyframes: &[Keyframe],
) -> Result<Vec<Label>, sutureformer_core::Error> {
    Ok(annotate::densify_vec(keyframes, frame)?
        .into_iter()
        .map(|l| Label {
            frame_file: frame_file_name(l.frame_index),
            x: l.x,
            y: l.y,
            is_keyframe: l.is_keyframe,
            confidence: l.confidence,
            frame_index: Some(l.frame_index),
            truth: None,
            tip_visible: None,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_keyframes_file_densifies_to_integer_labels_at_every_frame() {
        let (frame, keys) = KeyframesFile::parse(
            br#"{"width": 64, "height": 48, "keyframes": [
                {"frame_index": 0, "x": 10, "y": 10}, {"frame_index": 4, "x": 30, "y": 20}]}"#,
        )
        .unwrap();
        let labels = densify_labels(frame, &keys).unwrap();
        assert_eq!(labels.len(), 5);
        assert_eq!(labels[0].frame_file, "000000.png");
        assert_eq!(labels[4].frame_index, Some(4));
        // Two keyframes: a straight line, so frame 2 is the midpoint.
        assert_eq!((labels[2].x, labels[2].y), (20, 15));
        assert!(labels[0].is_keyframe && labels[4].is_keyframe && !labels[2].is_keyframe);
        assert!(
            KeyframesFile::parse(br#"{"width": 64, "height": 48, "keyframes": [], "x": 1}"#)
                .is_err()
        );
    }

    #[test]
    fn a_clips_labels_are_the_densified_keyframes_with_the_rendered_truth() {
        let g = sutureformer_synth::Generator::new(sutureformer_synth::SceneConfig::default(), 3)
            .unwrap();
        let clip = g.clip(0, 0);
        let [w, h] = clip.frame_size();
        let frame = FrameSize::new(w, h).unwrap();
        let labels = clip_labels(&clip, frame).unwrap();
        let keys = clip_keyframes(&clip);
        assert_eq!(labels.iter().filter(|l| l.is_keyframe).count(), keys.len());
        for k in &keys {
            let l = &labels[k.frame_index as usize - keys[0].frame_index as usize];
            assert_eq!((l.x as f64, l.y as f64), (k.x, k.y));
        }
        assert!(
            labels
                .iter()
                .all(|l| l.truth.is_some() && l.tip_visible.is_some())
        );
    }
}
