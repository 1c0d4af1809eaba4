//! `sutureformer synth`: determinism, the annotation pipeline, resume, and the crop-only
//! rendering path against PNG frames.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use assert_cmd::Command;
use serde_json::Value;
use sutureformer_core::annotate::{Keyframe, densify_vec};
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::Dataset;
use sutureformer_data::frames::{PngFrames, SynthFrames};
use sutureformer_data::shards::{self as prepare, Options};
use sutureformer_data::synthetic::{self as synth, Frames, clip_labels, split_patients};
use sutureformer_synth::{CountInterval, Generator, SceneConfig};

fn small() -> SceneConfig {
    SceneConfig {
        width: 240,
        height: 180,
        frames: CountInterval::new(30, 45),
        ..SceneConfig::default()
    }
}

fn options(out: &Path, seed: u64, frames: Frames) -> synth::Options {
    synth::Options {
        out: out.to_path_buf(),
        patients: 3,
        trajectories_per_patient: 2,
        seed,
        config: small(),
        frames,
    }
}

/// Every file under `root`, relative path -> bytes.
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

#[test]
fn same_seed_same_bytes_and_other_seeds_differ() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    synth::generate(&options(a.path(), 11, Frames::Png), &|| {}).unwrap();
    synth::generate(&options(b.path(), 11, Frames::Png), &|| {}).unwrap();
    synth::generate(&options(c.path(), 12, Frames::None), &|| {}).unwrap();
    let (fa, fb, fc) = (files(a.path()), files(b.path()), files(c.path()));
    assert!(fa.len() > 6 * 30, "labels and PNG frames: {}", fa.len());
    assert_eq!(fa, fb);
    let labels = Path::new("000/000/000_000_labels.json");
    assert_ne!(fa[labels], fc[labels]);
    let scene = Path::new("000/000/scene.json");
    assert!(fa.contains_key(scene) && fc.contains_key(scene));
    assert_ne!(fa[scene], fc[scene]);
}

#[test]
fn labels_are_core_densified_expert_keyframes() {
    let d = tempfile::tempdir().unwrap();
    let opts = options(d.path(), 3, Frames::None);
    synth::generate(&opts, &|| {}).unwrap();
    let data = Dataset::open(d.path(), None).unwrap();
    assert_eq!(data.trajectories().len(), 6);
    let generator = Generator::new(small(), 3).unwrap();
    let frame = FrameSize::new(240, 180).unwrap();
    for r in data.trajectories() {
        let t = data.load(r, false).unwrap();
        let (p, k) = synth::parse_id(&t.id).unwrap();
        let clip = generator.clip(p, k);
        assert_eq!(t.labels.len() as u32, clip.n_frames());
        // Nine keyframes, at the clip's phase events.
        let keys = clip.keyframes();
        let flagged: Vec<u32> = t
            .labels
            .iter()
            .filter(|l| l.is_keyframe)
            .map(|l| l.frame_index.unwrap())
            .collect();
        assert_eq!(flagged, keys.iter().map(|k| k.frame).collect::<Vec<_>>());
        // Dense labels are exactly core's spline of the keyframes.
        let core_keys: Vec<Keyframe> = keys
            .iter()
            .map(|k| Keyframe {
                frame_index: k.frame,
                x: k.x,
                y: k.y,
            })
            .collect();
        let dense = densify_vec(&core_keys, frame).unwrap();
        for (l, want) in t.labels.iter().zip(&dense) {
            assert_eq!((l.x, l.y, l.confidence), (want.x, want.y, want.confidence));
            let f = l.frame_index.unwrap();
            assert_eq!(l.truth, clip.tip(f));
            assert_eq!(l.tip_visible, clip.tip_visible(f));
        }
        // Annotation noise: keyframes within 2 px (plus half a pixel of rounding per
        // axis) of the rendered tip.
        for k in &keys {
            let [x, y] = clip.tip(k.frame).unwrap();
            let d = ((k.x - x).powi(2) + (k.y - y).powi(2)).sqrt();
            assert!(d <= 2.0 + std::f64::consts::FRAC_1_SQRT_2 + 1e-9, "{d}");
        }
        assert_eq!(t.labels, clip_labels(&clip, frame).unwrap());
    }
    // dataset.json records the generator and the scaled split.
    let m: Value =
        serde_json::from_slice(&std::fs::read(d.path().join("dataset.json")).unwrap()).unwrap();
    assert_eq!(m["generator"]["name"], "sutureformer-synth");
    assert_eq!(m["generator"]["seed"], 3);
    assert_eq!(m["generator"]["config"]["width"], 240);
    assert_eq!(m["split"]["test"], serde_json::json!(["002"]));
}

#[test]
fn interrupted_runs_resume_and_mismatches_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let opts = options(d.path(), 5, Frames::None);
    synth::generate(&opts, &|| {}).unwrap();
    let before = files(d.path());
    std::fs::remove_file(d.path().join("001/001/001_001_labels.json")).unwrap();
    let s = synth::generate(&opts, &|| {}).unwrap();
    assert_eq!((s.generated, s.resumed), (1, 5));
    assert_eq!(files(d.path()), before);
    let other = options(d.path(), 6, Frames::None);
    let err = synth::generate(&other, &|| {}).unwrap_err().to_string();
    assert!(err.contains("different dataset"), "{err}");
}

#[test]
fn rendered_crops_equal_png_crops() {
    let d = tempfile::tempdir().unwrap();
    synth::generate(&options(d.path(), 9, Frames::Png), &|| {}).unwrap();
    let data = Dataset::open(d.path(), None).unwrap();
    let generator = synth::generator_of(data.manifest().unwrap())
        .unwrap()
        .unwrap();
    let opts = Options {
        setting: Setting::Kf3,
        guidance: GuidanceMode::Causal,
        crop: 128,
        shard_trajectories: 4,
        obs_stride: 1,
        kinematic: None,
    };
    let (a, b) = (d.path().join("png"), d.path().join("render"));
    prepare::prepare_split(&data, Some("train"), &opts, &PngFrames, &a, &|_| {}).unwrap();
    prepare::prepare_split(
        &data,
        Some("train"),
        &opts,
        &SynthFrames::new(generator),
        &b,
        &|_| {},
    )
    .unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert!(!fa.is_empty());
    assert_eq!(fa, fb);
}

#[test]
fn split_scales_the_papers_35_8_7() {
    let s = split_patients(50);
    assert_eq!((s.train.len(), s.val.len(), s.test.len()), (35, 8, 7));
    assert_eq!(s.val[0], "035");
    let s = split_patients(10);
    assert_eq!((s.train.len(), s.val.len(), s.test.len()), (7, 2, 1));
    let s = split_patients(1);
    assert_eq!((s.train.len(), s.val.len(), s.test.len()), (0, 0, 1));
}

#[test]
fn cli_reads_toml_configs_and_writes_previews() {
    let d = tempfile::tempdir().unwrap();
    let cfg = d.path().join("scene.toml");
    std::fs::write(
        &cfg,
        "width = 200\nheight = 160\n[frames]\nmin = 25\nmax = 30\n",
    )
    .unwrap();
    let out = d.path().join("data");
    Command::cargo_bin("sutureformer")
        .unwrap()
        .args([
            "synth",
            "--patients",
            "2",
            "--trajectories-per-patient",
            "2",
            "--seed",
            "4",
            "--preview",
            "3",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let m: Value =
        serde_json::from_slice(&std::fs::read(out.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(
        (m["width"].clone(), m["height"].clone()),
        (200.into(), 160.into())
    );
    assert_eq!(m["generator"]["config"]["frames"]["max"], 30);
    let sheet = image::open(out.join("preview/contact-sheet.png")).unwrap();
    assert_eq!((sheet.width(), sheet.height()), (3 * 50, 40));
    assert!(out.join("preview/sample-02.png").is_file());
    // The preview folder is not mistaken for a patient.
    assert_eq!(Dataset::open(&out, None).unwrap().trajectories().len(), 4);
    std::fs::write(&cfg, "width = 1\n").unwrap();
    let o = Command::cargo_bin("sutureformer")
        .unwrap()
        .args(["synth", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(d.path().join("bad"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("scene.toml"));
}

#[test]
fn documented_defaults_match_the_code() {
    // docs/scene-default.toml is `sutureformer synth --print-config > docs/scene-default.toml`.
    let doc = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/scene-default.toml");
    let text = std::fs::read_to_string(&doc).unwrap();
    let out = Command::cargo_bin("sutureformer")
        .unwrap()
        .args(["synth", "--print-config"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        text,
        "regenerate docs/scene-default.toml"
    );
    assert_eq!(synth::read_config(&doc).unwrap(), SceneConfig::default());
}

#[test]
fn labels_equal_densify_of_their_own_keyframes() {
    // Issue 7: the dense labels are exactly what `densify` makes of the keyframes as the
    // file holds them (integer pixels, as an annotator clicks them).
    {
        let seed = 17;
        let d = tempfile::tempdir().unwrap();
        let mut opts = options(d.path(), seed, Frames::None);
        opts.patients = 4;
        opts.trajectories_per_patient = 5;
        opts.config = SceneConfig {
            frames: CountInterval::new(30, 120),
            ..SceneConfig::default()
        };
        synth::generate(&opts, &|| {}).unwrap();
        let data = Dataset::open(d.path(), None).unwrap();
        assert_eq!(data.trajectories().len(), 20);
        for r in data.trajectories() {
            let t = data.load(r, false).unwrap();
            let keys: Vec<Keyframe> = t
                .labels
                .iter()
                .filter(|l| l.is_keyframe)
                .map(|l| Keyframe {
                    frame_index: l.frame_index.unwrap(),
                    x: l.x as f64,
                    y: l.y as f64,
                })
                .collect();
            assert_eq!(keys.len(), 9);
            let dense = densify_vec(&keys, t.frame).unwrap();
            assert_eq!(dense.len(), t.labels.len(), "{}", t.id);
            for (l, want) in t.labels.iter().zip(&dense) {
                assert_eq!(
                    (l.frame_index, l.x, l.y, l.is_keyframe, l.confidence),
                    (
                        Some(want.frame_index),
                        want.x,
                        want.y,
                        want.is_keyframe,
                        want.confidence
                    ),
                    "{} frame {}",
                    t.id,
                    want.frame_index
                );
            }
        }
    }
}

#[test]
fn scene_json_holds_the_clips_scene_parameters() {
    let d = tempfile::tempdir().unwrap();
    let opts = options(d.path(), 8, Frames::None);
    synth::generate(&opts, &|| {}).unwrap();
    let generator = Generator::new(small(), 8).unwrap();
    for p in 0..3 {
        for t in 0..2 {
            let path = d
                .path()
                .join(synth::patient_id(p))
                .join(synth::trajectory_id(t))
                .join(synth::SCENE_FILE);
            let text = std::fs::read_to_string(&path).unwrap();
            let v: Value = serde_json::from_str(&text).unwrap();
            let obj = v.as_object().unwrap();
            let want = generator.clip(p, t).scene_parameters();
            assert_eq!(obj.len(), want.len());
            // keys in the documented order, values exact (float round trip)
            let mut at = 0;
            for (name, value) in want {
                assert_eq!(obj[name].as_f64(), Some(value), "{name}");
                let pos = text.find(&format!("\"{name}\"")).unwrap();
                assert!(pos >= at, "{name} out of order");
                at = pos;
            }
            assert_eq!(
                want.iter().map(|(n, _)| *n).collect::<Vec<_>>(),
                sutureformer_synth::SCENE_PARAMETERS
            );
        }
    }
    // a second run writes the same bytes
    let again = tempfile::tempdir().unwrap();
    synth::generate(&options(again.path(), 8, Frames::None), &|| {}).unwrap();
    assert_eq!(files(d.path()), files(again.path()));
}
