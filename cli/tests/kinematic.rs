//! The `kinematic` baseline on small generated datasets: deterministic fits and
//! predictions, better than `hold`, the weights file readable by an independent reader,
//! the privileged scene probe, and its errors.

use std::path::Path;

use assert_cmd::Command;
use serde_json::Value;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::kinematic::{Kinematic, TENSORS};
use sutureformer_core::metrics::Protocol;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::Dataset;
use sutureformer_data::synthetic::{self as synth, Frames, SCENE_FILE};
use sutureformer_eval::kinematic;
use sutureformer_eval::score::{self, read_predictions};
use sutureformer_synth::{CountInterval, SceneConfig};

/// 10 patients (7 train, 2 val, 1 test... as `split_patients` decides) of 8 small clips.
fn generate(out: &Path) {
    let options = synth::Options {
        out: out.to_path_buf(),
        patients: 10,
        trajectories_per_patient: 8,
        seed: 5,
        config: SceneConfig {
            width: 320,
            height: 240,
            frames: CountInterval::new(40, 90),
            ..SceneConfig::default()
        },
        frames: Frames::None,
    };
    synth::generate(&options, &|| {}).unwrap();
}

fn bin() -> Command {
    Command::cargo_bin("sutureformer").unwrap()
}

fn run_ok(args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn run_err(args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    assert!(!out.status.success(), "{args:?} should fail");
    String::from_utf8(out.stderr).unwrap()
}

fn test_ade(data: &Path, setting: Setting, pred: &Path) -> f64 {
    let ds = Dataset::open(data, None).unwrap();
    let p = read_predictions(pred).unwrap();
    score::score(&ds, Some("test"), setting, Protocol::Keyframe, &p)
        .unwrap()
        .scores
        .ade
}

#[test]
fn deterministic_and_better_than_hold() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    generate(&data);
    let ds = data.to_str().unwrap();
    for setting in Setting::ALL {
        let s = setting.name();
        let p = |name: &str| d.path().join(format!("{s}-{name}"));
        let (k1, k2, hold) = (p("k1.json"), p("k2.json"), p("hold.json"));
        let w2 = p("w2.bin");
        let common = ["baseline", "--data", ds, "--setting", s, "--split", "test"];
        run_ok(
            &[
                &common[..],
                &["--method", "kinematic", "--out", k1.to_str().unwrap()],
            ]
            .concat(),
        );
        run_ok(
            &[
                &common[..],
                &[
                    "--method",
                    "kinematic",
                    "--out",
                    k2.to_str().unwrap(),
                    "--save-weights",
                    w2.to_str().unwrap(),
                ],
            ]
            .concat(),
        );
        run_ok(
            &[
                &common[..],
                &["--method", "hold", "--out", hold.to_str().unwrap()],
            ]
            .concat(),
        );
        // Fit and prediction are deterministic to the byte.
        let w1 = k1.with_extension("safetensors");
        assert_eq!(std::fs::read(&w1).unwrap(), std::fs::read(&w2).unwrap());
        assert_eq!(std::fs::read(&k1).unwrap(), std::fs::read(&k2).unwrap());
        // Predicting with the saved weights gives the same predictions.
        let k3 = p("k3.json");
        run_ok(
            &[
                &common[..],
                &[
                    "--method",
                    "kinematic",
                    "--weights",
                    w1.to_str().unwrap(),
                    "--out",
                    k3.to_str().unwrap(),
                ],
            ]
            .concat(),
        );
        assert_eq!(std::fs::read(&k1).unwrap(), std::fs::read(&k3).unwrap());
        let (ak, ah) = (
            test_ade(&data, setting, &k1),
            test_ade(&data, setting, &hold),
        );
        assert!(ak < ah, "{s}: kinematic {ak:.2} px vs hold {ah:.2} px");
        // The weights file is valid safetensors for an independent reader.
        let bytes = std::fs::read(&w1).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
        names.sort();
        let mut want: Vec<String> = TENSORS.iter().map(|t| t.to_string()).collect();
        want.sort();
        assert_eq!(names, want);
        let model = Kinematic::from_safetensors(&bytes).unwrap();
        let nf = model.layout().n_features();
        assert_eq!(st.tensor("weight").unwrap().shape(), &[24, nf]);
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let fit: Value = serde_json::from_str(&meta.metadata().as_ref().unwrap()["fit"]).unwrap();
        assert_eq!(fit["setting"], s);
        assert_eq!(
            fit["val_keyframe_ade"].as_array().unwrap().len(),
            kinematic::LAMBDAS.len()
        );
        // A kf6 file refuses kf3 and vice versa.
        let other = if setting == Setting::Kf6 {
            "kf3"
        } else {
            "kf6"
        };
        let e = run_err(&[
            "baseline",
            "--data",
            ds,
            "--setting",
            other,
            "--method",
            "kinematic",
            "--weights",
            w1.to_str().unwrap(),
            "--out",
            p("x.json").to_str().unwrap(),
        ]);
        assert!(e.contains("observed keyframes"), "{e}");
    }
}

/// Writes a scene.json into every trajectory: `hint` is the true displacement from the
/// last observed point to the end (kf6), `seed` an uninformative number.
fn write_scenes(data: &Path, extra_key_in: Option<&str>) {
    let ds = Dataset::open(data, None).unwrap();
    for (i, r) in ds.trajectories().iter().enumerate() {
        let t = ds.load(r, false).unwrap();
        let s = t.split(Setting::Kf6).unwrap();
        let (a, b) = (&t.labels[s.n_obs - 1], &t.labels[s.len() - 1]);
        let mut obj = serde_json::json!({
            "hint_dx": (b.x - a.x) as f64 / 320.0,
            "hint_dy": (b.y - a.y) as f64 / 240.0,
            "seed": (i * 7919 % 13) as f64,
        });
        if extra_key_in == Some(&r.id.to_string()) {
            obj["extra"] = 1.0.into();
        }
        std::fs::write(r.dir.join(SCENE_FILE), obj.to_string()).unwrap();
    }
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn scene_features_are_used_and_checked() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    generate(&data);
    let ds_path = data.to_str().unwrap();
    let out = d.path().join("k.json");
    let args = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = [
            "baseline",
            "--data",
            ds_path,
            "--setting",
            "kf6",
            "--split",
            "test",
            "--method",
            "kinematic",
            "--out",
            out.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    // Without scene files.
    let ds = Dataset::open(&data, None).unwrap();
    for r in ds.trajectories() {
        std::fs::remove_file(r.dir.join(SCENE_FILE)).unwrap();
    }
    let e = run_err(&refs(&args(&["--scene-features"])));
    assert!(e.contains(SCENE_FILE), "{e}");
    write_scenes(&data, None);
    run_ok(&refs(&args(&[])));
    let plain = test_ade(&data, Setting::Kf6, &out);
    run_ok(&refs(&args(&["--scene-features"])));
    let probe = test_ade(&data, Setting::Kf6, &out);
    assert!(
        probe < plain,
        "the end-point hint must help: {probe:.2} vs {plain:.2} px"
    );
    let bytes = std::fs::read(out.with_extension("safetensors")).unwrap();
    let names = kinematic::scene_names(Path::new("w"), &bytes).unwrap();
    assert_eq!(names, ["hint_dx", "hint_dy", "seed"]);
    // A trajectory with another key set, or a value that is not a number.
    write_scenes(&data, Some("004/003"));
    let e = run_err(&refs(&args(&["--scene-features"])));
    assert!(e.contains("004/003") && e.contains("extra"), "{e}");
    write_scenes(&data, None);
    std::fs::write(data.join("001/002").join(SCENE_FILE), r#"{"hint_dx": "x"}"#).unwrap();
    let e = run_err(&refs(&args(&["--scene-features"])));
    assert!(e.contains("001/002") && e.contains("hint_dx"), "{e}");
    // Kinematic-only options with an extrapolator.
    let e = run_err(&[
        "baseline",
        "--data",
        ds_path,
        "--setting",
        "kf6",
        "--method",
        Extrapolator::Hold.name(),
        "--scene-features",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("--method kinematic"), "{e}");
}

#[test]
fn fit_needs_train_and_val() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    generate(&data);
    let ds = Dataset::open(&data, None).unwrap();
    // A validation split with no trajectory the setting predicts: the test split stands
    // in for an empty one by naming a split without patients.
    let splits = d.path().join("splits.json");
    std::fs::write(
        &splits,
        r#"{"train": ["000", "001", "002"], "val": [], "test": ["009"]}"#,
    )
    .unwrap();
    let no_val = Dataset::open(&data, Some(&splits)).unwrap();
    let e = kinematic::fit(&no_val, "train", "val", Setting::Kf6, false).unwrap_err();
    assert!(e.to_string().contains("λ cannot be chosen"), "{e}");
    assert!(kinematic::fit(&ds, "nope", "val", Setting::Kf6, false).is_err());
    // The library fit is what the command line writes.
    let a = kinematic::fit(&ds, "train", "val", Setting::Kf3, false).unwrap();
    let b = kinematic::fit(&ds, "train", "val", Setting::Kf3, false).unwrap();
    assert_eq!(a.bytes, b.bytes);
    assert!(kinematic::LAMBDAS.contains(&a.lambda));
    assert!(a.n_train > a.n_val && a.n_val > 0);
}
