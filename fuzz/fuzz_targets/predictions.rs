//! `score`'s predictions reader (`score::read_predictions`) on an arbitrary file, then
//! `score::score` of what it accepts against a fixed one-trajectory dataset (`p/t`, 20
//! frames of a 64×48 video, every other one a keyframe) under both settings and both
//! protocols: any finite prediction must score (or be refused) without panicking.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::metrics::Protocol;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::{Dataset, Label, write_labels};
use sutureformer_eval::score::{self, Format};
use sutureformer_fuzz::{scratch_dir, write_scratch};

fn dataset() -> &'static Dataset {
    static DATA: OnceLock<Dataset> = OnceLock::new();
    DATA.get_or_init(|| {
        let root: PathBuf = scratch_dir().join("data");
        std::fs::create_dir_all(root.join("p/t")).expect("dataset folders");
        let labels: Vec<Label> = (0..20u32)
            .map(|i| Label {
                frame_file: format!("{i:06}.png"),
                x: i64::from(3 + 2 * i),
                y: i64::from(40 - i),
                is_keyframe: i % 2 == 0,
                confidence: if i % 2 == 0 { 1.0 } else { 0.6 },
                frame_index: Some(i),
                truth: None,
                tip_visible: None,
            })
            .collect();
        let frame = FrameSize::new(64, 48).expect("valid frame size");
        write_labels(&root.join("p/t/p_t_labels.json"), frame, &labels).expect("labels");
        Dataset::open(&root, None).expect("the fixed dataset opens")
    })
}

fuzz_target!(|data: &[u8]| {
    let dataset = dataset();
    let path = write_scratch("predictions.json", data);
    let predictions = match score::read_predictions(&path) {
        Ok(p) => p,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    for p in predictions.values().flatten() {
        assert!(p.x.is_finite() && p.y.is_finite(), "accepted {p:?}");
    }
    for setting in Setting::ALL {
        for protocol in [Protocol::Keyframe, Protocol::Dense] {
            match score::score(dataset, None, setting, protocol, &predictions) {
                Ok(report) => {
                    assert_eq!(report.scores.n, 1);
                    for format in [Format::Table, Format::Json, Format::Csv] {
                        let _ = report.render(format, setting, protocol);
                    }
                }
                Err(e) => {
                    let _ = e.to_string();
                }
            }
        }
    }
});
