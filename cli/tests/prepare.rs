//! `prepare` round trip: shards read back with the safetensors crate equal an independent
//! recomputation from the labels and frames.

use std::path::Path;

use safetensors::SafeTensors;
use serde_json::json;
use sutureformer::dataset::{Dataset, Label, TrajectoryId, labels_file_name, write_labels};
use sutureformer::densify::densify_labels;
use sutureformer::prepare::{self, META_KEY, Options, PngFrames, ShardMeta};
use sutureformer_core::annotate::Keyframe;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::split::Setting;

const W: u32 = 200;
const H: u32 = 150;

fn pixel(x: u32, y: u32, seed: u32) -> [u8; 3] {
    [
        (x * 7 + seed) as u8,
        (y * 5 + seed) as u8,
        (x + y + 3 * seed) as u8,
    ]
}

fn write_trajectory(
    root: &Path,
    patient: &str,
    trajectory: &str,
    seed: u32,
    n_keys: usize,
) -> Vec<Label> {
    let frame = FrameSize::new(W, H).unwrap();
    let keys: Vec<Keyframe> = (0..n_keys)
        .map(|i| Keyframe {
            frame_index: 3 * i as u32,
            x: 10.0 + 21.0 * i as f64 + seed as f64,
            y: 140.0 - 15.0 * i as f64,
        })
        .collect();
    let labels = densify_labels(frame, &keys).unwrap();
    let id = TrajectoryId {
        patient: patient.into(),
        trajectory: trajectory.into(),
    };
    let dir = root.join(patient).join(trajectory);
    write_labels(&dir.join(labels_file_name(&id)), frame, &labels).unwrap();
    for (i, l) in labels.iter().enumerate() {
        let img = image::RgbImage::from_fn(W, H, |x, y| image::Rgb(pixel(x, y, seed + i as u32)));
        img.save(dir.join(&l.frame_file)).unwrap();
    }
    labels
}

fn dataset() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    let m = json!({"format_version": 1, "name": "prep", "width": W, "height": H,
        "split": {"train": ["001", "002"], "val": [], "test": ["003"]}});
    std::fs::write(d.path().join("dataset.json"), m.to_string()).unwrap();
    write_trajectory(d.path(), "001", "001", 0, 9);
    write_trajectory(d.path(), "001", "002", 1, 9);
    write_trajectory(d.path(), "002", "001", 2, 5); // skipped by kf6
    write_trajectory(d.path(), "002", "002", 3, 9);
    write_trajectory(d.path(), "003", "001", 4, 9);
    d
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn i64s(b: &[u8]) -> Vec<i64> {
    b.chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn shards_round_trip_and_resume() {
    let d = dataset();
    let out = d.path().join("tensors");
    let data = Dataset::open(d.path(), None).unwrap();
    let options = Options {
        setting: Setting::Kf6,
        guidance: GuidanceMode::Window,
        crop: 16,
        shard_trajectories: 2,
    };
    let index =
        prepare::prepare_split(&data, Some("train"), &options, &PngFrames, &out, &|_| {}).unwrap();
    assert_eq!(index.trajectories, 3);
    assert_eq!(index.skipped.len(), 1);
    assert_eq!(
        index.shards,
        ["shard-00000.safetensors", "shard-00001.safetensors"]
    );
    let dir = out.join("kf6-window/train");
    assert!(dir.join("index.json").is_file());

    let bytes = std::fs::read(dir.join("shard-00000.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta: ShardMeta =
        serde_json::from_str(&header.metadata().as_ref().unwrap()[META_KEY]).unwrap();
    assert_eq!(meta.trajectories, ["001/001", "001/002"]);
    assert_eq!(
        (meta.setting.as_str(), meta.guidance.as_str(), meta.crop),
        ("kf6", "window", 16)
    );

    // 9 keyframes every 3 frames: 25 frames, kf6 observes 16 and predicts 9.
    let obs_off = i64s(st.tensor("obs_offsets").unwrap().data());
    let pred_off = i64s(st.tensor("pred_offsets").unwrap().data());
    assert_eq!(obs_off, [0, 16, 32]);
    assert_eq!(pred_off, [0, 9, 18]);
    let crops = st.tensor("obs_crops").unwrap();
    assert_eq!(crops.shape(), [32, 4, 16, 16]);
    assert_eq!(st.tensor("test_guidance").unwrap().shape(), [18, 2]);

    // Independent recomputation of the second trajectory from its labels and PNGs.
    let t = data.load(&data.trajectories()[1], true).unwrap();
    let plane = 4 * 16 * 16;
    let obs_coords = f32s(st.tensor("obs_coords").unwrap().data());
    for i in 0..16 {
        let row = 16 + i;
        let crop = &crops.data()[row * plane..(row + 1) * plane];
        let (x, y) = (t.labels[i].x, t.labels[i].y);
        // RGB: pixel (cx - 8 + c, cy - 8 + r) of frame i, zero outside.
        for r in 0..16i64 {
            for c in 0..16i64 {
                let (px, py) = (x - 8 + c, y - 8 + r);
                let want = if (0..W as i64).contains(&px) && (0..H as i64).contains(&py) {
                    pixel(px as u32, py as u32, 1 + i as u32)
                } else {
                    [0, 0, 0]
                };
                for ch in 0..3 {
                    assert_eq!(
                        crop[ch as usize * 256 + (r * 16 + c) as usize],
                        want[ch as usize]
                    );
                }
            }
        }
        // The tip's own guidance pixel is at least round(255 conf_i).
        let g = crop[3 * 256 + 8 * 16 + 8];
        assert!(g >= (255.0 * t.labels[i].confidence).round() as u8);
        assert_eq!(obs_coords[2 * row], x as f32 / (W - 1) as f32);
        assert_eq!(obs_coords[2 * row + 1], y as f32 / (H - 1) as f32);
    }
    let pred = f32s(st.tensor("pred_coords").unwrap().data());
    let done = st.tensor("done").unwrap().data().to_vec();
    let is_kf = st.tensor("pred_is_kf").unwrap().data().to_vec();
    for k in 0..9 {
        let l = &t.labels[16 + k];
        assert_eq!(pred[2 * (9 + k)], l.x as f32 / (W - 1) as f32);
        assert_eq!(is_kf[9 + k], u8::from(l.is_keyframe));
        assert_eq!(done[9 + k], u8::from(k == 8));
    }
    // Rewards and actions equal core's, recomputed here.
    let rec = prepare::record(&t, &options, &PngFrames).unwrap().unwrap();
    let reward = f32s(st.tensor("reward").unwrap().data());
    let action = st.tensor("expert_action").unwrap().data();
    for k in 0..9 {
        assert_eq!(reward[9 + k], rec.transitions[k].reward);
        assert_eq!(action[9 + k], rec.transitions[k].action);
    }
    assert_eq!(&crops.data()[16 * plane..32 * plane], &rec.obs_crops[..]);

    // Resume: a deleted shard is rewritten with the same bytes; the other is kept.
    let second = dir.join("shard-00001.safetensors");
    let before = std::fs::read(&second).unwrap();
    let kept_mtime = std::fs::metadata(dir.join("shard-00000.safetensors"))
        .unwrap()
        .modified()
        .unwrap();
    std::fs::remove_file(&second).unwrap();
    prepare::prepare_split(&data, Some("train"), &options, &PngFrames, &out, &|_| {}).unwrap();
    assert_eq!(std::fs::read(&second).unwrap(), before);
    let mtime = std::fs::metadata(dir.join("shard-00000.safetensors"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(kept_mtime, mtime);
    // Other options are not mistaken for finished work.
    let causal = Options {
        guidance: GuidanceMode::Causal,
        ..options.clone()
    };
    prepare::prepare_split(&data, Some("train"), &causal, &PngFrames, &out, &|_| {}).unwrap();
    assert!(
        out.join("kf6-causal/train/shard-00001.safetensors")
            .is_file()
    );
}

#[test]
fn missing_frames_are_reported() {
    let d = dataset();
    std::fs::remove_file(d.path().join("003/001/000004.png")).unwrap();
    let data = Dataset::open(d.path(), None).unwrap();
    let options = Options {
        setting: Setting::Kf3,
        guidance: GuidanceMode::Causal,
        crop: 8,
        shard_trajectories: 4,
    };
    let err = prepare::prepare_split(
        &data,
        Some("test"),
        &options,
        &PngFrames,
        &d.path().join("o"),
        &|_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("003/001") && err.contains("frame 4") && err.contains("000004.png"),
        "{err}"
    );
}
