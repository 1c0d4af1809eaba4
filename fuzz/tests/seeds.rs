//! The committed seeds still reach past the readers' front doors: if a format change made
//! them invalid, the fuzz targets would silently stop exploring the code behind them.

use std::path::{Path, PathBuf};

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::model::{Model, Runtime};
use sutureformer_core::rollout::predict;
use sutureformer_data::dataset::{Label, Trajectory, TrajectoryId};
use sutureformer_data::frames::{FrameSource, PngFrames};
use sutureformer_fuzz::Input;

fn seed(target: &str, name: &str) -> Vec<u8> {
    let path: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(target)
        .join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn weights_seed_loads() {
    let s = seed("weights", "student-raw");
    assert_eq!(s[0] & 1, 0, "raw mode");
    // The run the target makes of a model that loads: crop 2 (mode >> 2 & 15 + 1), 3 frames.
    let crop = 2 * (usize::from(s[0] >> 2 & 15) + 1);
    let model = Model::from_safetensors(&s[1..], 0.07)
        .unwrap()
        .with_crop(crop)
        .unwrap();
    let mut scratch = vec![0f32; model.scratch_len(3)];
    let images = vec![0.5f32; 3 * model.frame_len()];
    let observed = [
        Point::new(0.4, 0.5),
        Point::new(0.45, 0.52),
        Point::new(0.5, 0.55),
    ];
    let (mut goals, mut positions) = ([Point::default(); 4], [Point::default(); 4]);
    let mut z = vec![0f32; model.d_model()];
    predict(
        &mut Runtime::new(&model, &mut scratch),
        &images,
        &observed,
        &[true, false, true],
        FrameSize::new(64, 48).unwrap(),
        &Guide::Extrapolator(Extrapolator::Quadratic),
        &mut z,
        &mut goals,
        &mut positions,
    )
    .unwrap();
    assert!(positions.iter().all(|p| p.x.is_finite() && p.y.is_finite()));
}

#[test]
fn consistent_bundle_seeds_verify() {
    for name in ["student-window", "student-causal-s3"] {
        let s = seed("bundle", name);
        let mut r = Input::new(&s);
        assert_eq!(r.u8() & 1, 1, "{name}: keeps its manifest");
        let manifest = r.section(1 << 20).to_vec();
        let files = [r.section(1 << 20), r.section(1 << 20), r.section(1 << 20)];
        let b = sutureformer_bundle::Bundle::verify(&manifest, |f| {
            let k = sutureformer_bundle::FILES.iter().position(|&n| n == f)?;
            Some(files[k].to_vec())
        })
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(b.native().is_ok());
    }
}

#[test]
fn png_seed_crops() {
    let s = seed("png_frames", "rgb8");
    let mut r = Input::new(&s);
    let (_mode, _w, _h) = (r.u8(), r.u32(), r.u32());
    let crop = usize::from(r.u16());
    let (cx, cy) = (r.i64(), r.i64());
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("f.png"), r.rest()).unwrap();
    let t = Trajectory {
        id: TrajectoryId {
            patient: "p".into(),
            trajectory: "t".into(),
        },
        dir: dir.path().to_path_buf(),
        frame: FrameSize::new(64, 48).unwrap(),
        labels: vec![Label {
            frame_file: "f.png".into(),
            x: 0,
            y: 0,
            is_keyframe: true,
            confidence: 1.0,
            frame_index: None,
            truth: None,
            tip_visible: None,
        }],
    };
    let mut out = vec![0u8; 3 * crop * crop];
    PngFrames
        .open(&t)
        .unwrap()
        .rgb_crop(0, cx, cy, crop, &mut out)
        .unwrap();
    // Crop pixel (0, 0) is frame pixel (cx - S/2, cy - S/2); the seed's red is 4x mod 256.
    let x = cx - crop as i64 / 2;
    assert_eq!(i64::from(out[0]), (4 * x) % 256);
}

#[test]
fn labels_seeds_load() {
    for name in ["synth-full", "own-size"] {
        let s = seed("labels", name);
        assert_eq!(s[0] & 3, 0, "{name}: no dataset.json, no frames");
        let root = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(root.path().join("p/t")).unwrap();
        std::fs::write(root.path().join("p/t/p_t_labels.json"), &s[1..]).unwrap();
        let d = sutureformer_data::dataset::Dataset::open(root.path(), None).unwrap();
        let t = d
            .load(&d.trajectories()[0], false)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(t.labels.len() >= 16, "{name}");
    }
}

#[test]
fn architecture_seeds_parse_and_validate() {
    use sutureformer_core::model::Architecture;
    for name in [
        "student-causal",
        "student-causal-metadata",
        "teacher-window",
        "teacher-window-metadata",
    ] {
        let a = Architecture::from_json(&seed("architecture", name), 0)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        a.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            a.tensor_count() > 0 && a.tensor(a.tensor_count()).is_none(),
            "{name}"
        );
    }
}

#[test]
fn prediction_seeds_read_and_the_bad_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let read = |name: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, seed("predictions", name)).unwrap();
        sutureformer_eval::score::read_predictions(&path)
    };
    for name in ["kf3", "kf6"] {
        let p = read(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(!p.is_empty(), "{name}");
    }
    assert!(read("bad-point").is_err());
}

/// The observe target's reading of a seed: the frame and crop it asks for, and whether
/// `crop_rgb` and `guidance` accept them (as the target computes them).
fn observe_seed(name: &str) -> (bool, bool) {
    use sutureformer_core::observe::{GuidanceMode, Track, crop_rgb, guidance};
    let s = seed("observe", name);
    let mut r = Input::new(&s);
    let case = sutureformer_fuzz::ObserveCase::read(&mut r);
    let ((w, h), crop, (cx, cy), t, short) =
        (case.size, case.crop, case.centre, case.t, case.short);
    let mode = if case.causal {
        GuidanceMode::Causal
    } else {
        GuidanceMode::Window
    };
    let (points, conf) = (case.points, case.confidence);
    let c = if crop <= sutureformer_core::observe::MAX_CROP {
        crop
    } else {
        4
    };
    let mut out = vec![0u8; (3 * c * c).saturating_sub(short)];
    let cropped = match FrameSize::new(w, h) {
        Ok(size) => {
            let bytes = (u64::from(w) * u64::from(h)).saturating_mul(3);
            let frame: Vec<u8> = if bytes <= 4 << 20 {
                (0..bytes as usize).map(|i| (i % 251) as u8).collect()
            } else {
                vec![0; usize::from(r.u16())]
            };
            crop_rgb(&frame, size, cx, cy, crop, &mut out).is_ok()
        }
        Err(_) => false,
    };
    let track = Track {
        points: &points,
        confidence: &conf,
    };
    let mut g = vec![0f32; (c * c).saturating_sub(short)];
    (cropped, guidance(track, t, mode, crop, &mut g).is_ok())
}

#[test]
fn observe_seeds_reach_the_crop_and_the_guidance() {
    assert_eq!(observe_seed("small"), (true, true), "small");
    assert_eq!(observe_seed("causal-edge"), (true, true), "causal-edge");
    assert!(!observe_seed("huge-frame").0, "a huge frame is refused");
    assert!(!observe_seed("bad-crop").0, "a bad crop is refused");
}

#[test]
fn labels_parse_seeds_parse_and_validate() {
    use sutureformer_data::labels::Document;
    for name in ["synth-full", "own-size", "reference-style"] {
        let s = seed("labels_parse", name);
        let doc = Document::parse(&s[1..]).unwrap_or_else(|e| panic!("{name}: {e}"));
        let frame = doc
            .frame_size()
            .unwrap()
            .unwrap_or_else(|| FrameSize::new(64 * (u32::from(s[0] % 32) + 1), 48).unwrap());
        let labels = doc.labels(frame).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(labels.len() >= 16, "{name}");
    }
}

#[test]
fn predictions_parse_seeds_parse_and_the_bad_one_is_refused() {
    use sutureformer_eval::score::parse_predictions;
    let path = Path::new("p.json");
    for name in ["kf3", "kf6"] {
        let p = parse_predictions(&seed("predictions_parse", name), path)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(!p.is_empty(), "{name}");
    }
    let e = parse_predictions(&seed("predictions_parse", "bad-point"), path).unwrap_err();
    assert!(e.to_string().contains("p.json"), "{e}");
}

#[test]
fn weights_header_seeds_load() {
    let raw = seed("weights_header", "student-raw");
    assert_eq!(raw[0] & 1, 0, "raw mode");
    assert!(Model::from_safetensors(&raw[1..], 0.07).is_ok());
    assert!(Model::from_safetensors(&seed("weights_header", "truncated")[1..], 0.07).is_err());
}

#[test]
fn png_header_seeds_give_their_sizes() {
    use sutureformer_data::dataset::image_size;
    let s = seed("png_header", "rgb8");
    assert_eq!(s[0] & 1, 0, "CRCs repaired");
    assert_eq!(image_size(&s[1..], Path::new("f.png")).unwrap(), (64, 48));
    for name in ["gray8-edge", "graya8", "palette", "rgba16"] {
        let s = seed("png_header", name);
        let (w, h) =
            image_size(&s[1..], Path::new("f.png")).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(w > 0 && h > 0, "{name}");
    }
}

#[test]
fn bundle_manifest_seeds_parse() {
    use sutureformer_bundle::Manifest;
    for name in [
        "student-kf6",
        "teacher-kf3",
        "paper-kf6",
        "golden-student-causal-kinematic",
        "student-window",
    ] {
        Manifest::parse(&seed("bundle_manifest", name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}
