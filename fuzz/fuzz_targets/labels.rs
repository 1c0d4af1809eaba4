//! The dataset labels reader (`Dataset::open` + `Dataset::load`, data-format.md §1) on an
//! arbitrary `<patient>_<trajectory>_labels.json`, then everything downstream of a loaded
//! trajectory that needs no frames: the split of both settings (`score::target`), a
//! baseline extrapolation, and a write/read round trip that must give the same trajectory.
//!
//! Input: one mode byte, then the labels file. Bit 0: the dataset has a `dataset.json`
//! (64×48 frames); bit 1: frames are needed (the trajectory folder holds one 64×48 PNG,
//! `frame.png`); bits 2..3: the baseline's extrapolator; bit 4: its setting.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::{Dataset, labels_file_name, write_labels};
use sutureformer_eval::baseline;
use sutureformer_eval::score;
use sutureformer_fuzz::{scratch_dir, write_scratch};

const MANIFEST: &[u8] = br#"{"format_version": 1, "name": "fuzz", "width": 64, "height": 48,
"split": {"train": ["p"], "val": [], "test": []}}"#;

/// The dataset root, with one trajectory folder `p/t` holding a 64×48 `frame.png`.
fn root() -> &'static PathBuf {
    static ROOT: OnceLock<PathBuf> = OnceLock::new();
    ROOT.get_or_init(|| {
        let root = scratch_dir().join("data");
        std::fs::create_dir_all(root.join("p/t")).expect("dataset folders");
        image::RgbImage::from_pixel(64, 48, image::Rgb([10, 20, 30]))
            .save(root.join("p/t/frame.png"))
            .expect("writing frame.png");
        root
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, labels)) = data.split_first() else {
        return;
    };
    let root = root();
    let manifest = root.join("dataset.json");
    if mode & 1 == 1 {
        write_scratch("data/dataset.json", MANIFEST);
    } else if manifest.exists() {
        std::fs::remove_file(&manifest).expect("removing dataset.json");
    }
    let labels_path = write_scratch("data/p/t/p_t_labels.json", labels);
    let dataset = Dataset::open(root, None).expect("the fixed dataset layout opens");
    let [r] = dataset.trajectories() else {
        panic!(
            "one trajectory expected, found {}",
            dataset.trajectories().len()
        );
    };
    assert_eq!(labels_file_name(&r.id), "p_t_labels.json");
    let t = match dataset.load(r, mode & 2 == 2) {
        Ok(t) => t,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    for setting in Setting::ALL {
        if let Ok(target) = score::target(&t, setting) {
            assert!(!target.truth.is_empty());
            assert_eq!(target.truth.len(), target.is_keyframe.len());
        }
    }
    let method = [
        Extrapolator::Quadratic,
        Extrapolator::Circle,
        Extrapolator::Hold,
        Extrapolator::ConstantVelocity,
    ][usize::from(mode >> 2 & 3)];
    let setting = if mode & 16 == 0 {
        Setting::Kf6
    } else {
        Setting::Kf3
    };
    match baseline::predict(&dataset, None, setting, method) {
        Ok(out) => {
            for p in out.predictions.values().flatten() {
                assert!(p[0].is_finite() && p[1].is_finite(), "prediction {p:?}");
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
    // Round trip: what the reader accepted, written back, reads as the same trajectory.
    write_labels(&labels_path, t.frame, &t.labels).expect("writing the labels back");
    let again = dataset
        .load(r, mode & 2 == 2)
        .expect("a written labels file reads back");
    assert_eq!(again, t);
});
