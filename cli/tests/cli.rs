//! End-to-end tests of `sutureformer densify` and `sutureformer score` on small datasets
//! written by the tests themselves.

use std::path::Path;

use assert_cmd::Command;
use serde_json::{Value, json};
use sutureformer_core::annotate::Keyframe;
use sutureformer_core::geometry::FrameSize;
use sutureformer_data::dataset::{
    Dataset, DatasetError, Label, TrajectoryId, labels_file_name, write_labels,
};
use sutureformer_data::keyframes::densify_labels;

const W: u32 = 640;
const H: u32 = 480;

fn frame() -> FrameSize {
    FrameSize::new(W, H).unwrap()
}

/// Nine keyframes every 4 frames (33 frames) on a gentle curve, offset per trajectory.
fn labels(offset: f64, n_keyframes: usize) -> Vec<Label> {
    let keys: Vec<Keyframe> = (0..n_keyframes)
        .map(|i| Keyframe {
            frame_index: 4 * i as u32,
            x: 100.0 + offset + 20.0 * i as f64,
            y: 200.0 + 3.0 * (i * i) as f64,
        })
        .collect();
    densify_labels(frame(), &keys).unwrap()
}

fn write_trajectory(root: &Path, patient: &str, trajectory: &str, labels: &[Label]) {
    let id = TrajectoryId {
        patient: patient.into(),
        trajectory: trajectory.into(),
    };
    let path = root
        .join(patient)
        .join(trajectory)
        .join(labels_file_name(&id));
    write_labels(&path, frame(), labels).unwrap();
}

fn write_manifest(root: &Path) {
    let m = json!({
        "format_version": 1, "name": "test", "width": W, "height": H,
        "split": {"train": ["001"], "val": [], "test": ["002"]}
    });
    std::fs::write(root.join("dataset.json"), m.to_string()).unwrap();
}

/// Two patients, three trajectories with 9 keyframes, one with only 6 keyframes.
fn dataset() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    write_manifest(dir.path());
    write_trajectory(dir.path(), "001", "010", &labels(0.0, 9));
    write_trajectory(dir.path(), "001", "011", &labels(10.0, 9));
    write_trajectory(dir.path(), "002", "020", &labels(30.0, 9));
    write_trajectory(dir.path(), "002", "021", &labels(40.0, 6));
    dir
}

/// Predictions = ground truth of the predicted frames shifted by (dx, dy).
fn predictions(root: &Path, k: usize, dx: f64, dy: f64) -> Value {
    let data = Dataset::open(root, None).unwrap();
    let mut out = serde_json::Map::new();
    for r in data.trajectories() {
        let t = data.load(r, false).unwrap();
        let mut seen = 0;
        let s = t.labels.iter().position(|l| {
            seen += l.is_keyframe as usize;
            seen == k
        });
        let Some(s) = s else { continue };
        let pts: Vec<Value> = t.labels[s + 1..]
            .iter()
            .map(|l| json!([l.x as f64 + dx, l.y as f64 + dy]))
            .collect();
        out.insert(t.id.to_string(), Value::Array(pts));
    }
    Value::Object(out)
}

fn score_json(root: &Path, pred: &Value, args: &[&str]) -> Value {
    let pred_path = root.join("pred.json");
    std::fs::write(&pred_path, pred.to_string()).unwrap();
    let out = Command::cargo_bin("sutureformer")
        .unwrap()
        .args(["score", "--data"])
        .arg(root)
        .arg("--pred")
        .arg(&pred_path)
        .args(["--format", "json"])
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn score_err(root: &Path, pred: &Value, args: &[&str]) -> String {
    let pred_path = root.join("pred.json");
    std::fs::write(&pred_path, pred.to_string()).unwrap();
    let out = Command::cargo_bin("sutureformer")
        .unwrap()
        .args(["score", "--data"])
        .arg(root)
        .arg("--pred")
        .arg(&pred_path)
        .args(args)
        .output()
        .unwrap();
    assert!(!out.status.success());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn perfect_predictions_score_zero() {
    let d = dataset();
    let pred = predictions(d.path(), 6, 0.0, 0.0);
    let r = score_json(d.path(), &pred, &["--setting", "kf6"]);
    assert_eq!(
        r,
        json!({"ade": 0.0, "fde": 0.0, "fd": 0.0, "fd_n": 3, "n": 3, "skipped": 1})
    );
}

#[test]
fn a_constant_offset_scores_its_length_in_both_protocols() {
    let d = dataset();
    for (setting, k) in [("kf6", 6), ("kf3", 3)] {
        let pred = predictions(d.path(), k, 3.0, -4.0);
        for protocol in ["keyframe", "dense"] {
            let r = score_json(
                d.path(),
                &pred,
                &["--setting", setting, "--protocol", protocol],
            );
            assert_eq!(r["ade"], 5.0, "{setting} {protocol}");
            assert_eq!(r["fde"], 5.0);
            assert_eq!(r["fd"], 5.0);
        }
    }
    // kf3 needs 4 keyframes: the 6-keyframe trajectory counts too.
    let r = score_json(
        d.path(),
        &predictions(d.path(), 3, 0.0, 0.0),
        &["--setting", "kf3"],
    );
    assert_eq!((r["n"].clone(), r["skipped"].clone()), (json!(4), json!(0)));
}

#[test]
fn protocols_differ_as_hand_computed() {
    // One trajectory: 9 keyframes every 4 frames; kf6 observes frames 0..=20 and predicts
    // 21..=32, whose keyframes are 24, 28, 32. Error 10 px on frame 32 only.
    let d = tempfile::tempdir().unwrap();
    write_manifest(d.path());
    write_trajectory(d.path(), "001", "001", &labels(0.0, 9));
    let mut pred = predictions(d.path(), 6, 0.0, 0.0);
    let pts = pred["001/001"].as_array_mut().unwrap();
    assert_eq!(pts.len(), 12);
    let last = pts[11].as_array().unwrap().clone();
    pts[11] = json!([
        last[0].as_f64().unwrap() + 6.0,
        last[1].as_f64().unwrap() + 8.0
    ]);
    let k = score_json(d.path(), &pred, &["--setting", "kf6"]);
    assert_eq!(k["fde"], 10.0);
    assert!((k["ade"].as_f64().unwrap() - 10.0 / 3.0).abs() < 1e-12);
    assert_eq!(k["fd"], 10.0);
    let dense = score_json(
        d.path(),
        &pred,
        &["--setting", "kf6", "--protocol", "dense"],
    );
    assert!((dense["ade"].as_f64().unwrap() - 10.0 / 12.0).abs() < 1e-12);
}

#[test]
fn split_selects_patients() {
    let d = dataset();
    let pred = predictions(d.path(), 6, 0.0, 0.0);
    let r = score_json(d.path(), &pred, &["--setting", "kf6", "--split", "train"]);
    assert_eq!((r["n"].clone(), r["skipped"].clone()), (json!(2), json!(0)));
    let r = score_json(d.path(), &pred, &["--setting", "kf6", "--split", "test"]);
    assert_eq!((r["n"].clone(), r["skipped"].clone()), (json!(1), json!(1)));
    let err = score_err(d.path(), &pred, &["--setting", "kf6", "--split", "holdout"]);
    assert!(err.contains("unknown split"), "{err}");
}

#[test]
fn split_file_for_datasets_without_manifest() {
    let d = dataset();
    std::fs::remove_file(d.path().join("dataset.json")).unwrap();
    let pred = predictions(d.path(), 6, 0.0, 0.0);
    // Labels carry their own frame size, so no manifest is needed without a split.
    let r = score_json(d.path(), &pred, &["--setting", "kf6"]);
    assert_eq!(r["n"], 3);
    let err = score_err(d.path(), &pred, &["--setting", "kf6", "--split", "test"]);
    assert!(err.contains("no split definition"), "{err}");
    let splits = d.path().join("splits.json");
    std::fs::write(&splits, r#"{"train": [], "val": [], "test": ["001"]}"#).unwrap();
    let r = score_json(
        d.path(),
        &pred,
        &[
            "--setting",
            "kf6",
            "--split",
            "test",
            "--splits",
            splits.to_str().unwrap(),
        ],
    );
    assert_eq!(r["n"], 2);
}

#[test]
fn missing_and_wrong_length_predictions_name_the_trajectory() {
    let d = dataset();
    let mut pred = predictions(d.path(), 6, 0.0, 0.0);
    pred.as_object_mut().unwrap().remove("001/011");
    let err = score_err(d.path(), &pred, &["--setting", "kf6"]);
    assert!(
        err.contains("no prediction for trajectory 001/011"),
        "{err}"
    );
    let mut pred = predictions(d.path(), 6, 0.0, 0.0);
    pred["002/020"].as_array_mut().unwrap().pop();
    let err = score_err(d.path(), &pred, &["--setting", "kf6"]);
    assert!(err.contains("002/020 has 11 points"), "{err}");
    let mut pred = predictions(d.path(), 6, 0.0, 0.0);
    pred["002/020"][0] = json!([1.0]);
    let err = score_err(d.path(), &pred, &["--setting", "kf6"]);
    assert!(err.contains("002/020: point 0"), "{err}");
    // The skipped trajectory needs no prediction, and extra ones are only noted.
    let mut pred = predictions(d.path(), 6, 0.0, 0.0);
    pred["002/021"] = json!([[1.0, 2.0]]);
    assert_eq!(score_json(d.path(), &pred, &["--setting", "kf6"])["n"], 3);
}

#[test]
fn table_and_csv_formats() {
    let d = dataset();
    let pred = predictions(d.path(), 6, 3.0, 4.0);
    let pred_path = d.path().join("pred.json");
    std::fs::write(&pred_path, pred.to_string()).unwrap();
    let run = |format: &str| {
        let out = Command::cargo_bin("sutureformer")
            .unwrap()
            .args(["score", "--setting", "kf6", "--format", format, "--data"])
            .arg(d.path())
            .arg("--pred")
            .arg(&pred_path)
            .output()
            .unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stdout).unwrap()
    };
    assert_eq!(run("csv"), "ade,fde,fd,fd_n,n,skipped\n5,5,5,3,3,1\n");
    let table = run("table");
    assert!(
        table.contains("| 5.00 | 5.00 | 5.00 | 3 | 3 | 1 |"),
        "{table}"
    );
    assert!(!table.contains("FD covers"), "{table}");
}

#[test]
fn densify_writes_reference_labels() {
    let d = tempfile::tempdir().unwrap();
    let input = d.path().join("keys.json");
    std::fs::write(
        &input,
        r#"{"width": 200, "height": 200, "keyframes": [
            {"frame_index": 10, "x": 10, "y": 0}, {"frame_index": 12, "x": 20, "y": 100},
            {"frame_index": 14, "x": 30, "y": 0}]}"#,
    )
    .unwrap();
    let out = d.path().join("sub/labels.json");
    Command::cargo_bin("sutureformer")
        .unwrap()
        .args(["densify", "--keyframes"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let v: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let labels = v["labels"].as_array().unwrap();
    assert_eq!(labels.len(), 5);
    // Hand-computed natural spline (see core's annotate tests): y = 0, 69, 100, 69, 0.
    let ys: Vec<i64> = labels
        .iter()
        .map(|l| l["pos_y"].as_i64().unwrap())
        .collect();
    assert_eq!(ys, [0, 69, 100, 69, 0]);
    assert_eq!(labels[1]["frame_file"], "000011.png");
    assert_eq!(labels[1]["frame_index"], 11);
    assert_eq!(labels[1]["is_keyframe"], false);
    assert_eq!(labels[1]["confidence"], 0.45);
    assert_eq!(labels[2]["confidence"], 1.0);

    // Bad keyframes are errors naming the input.
    std::fs::write(
        &input,
        r#"{"width": 200, "height": 200, "keyframes": [{"frame_index": 3, "x": 1, "y": 1}]}"#,
    )
    .unwrap();
    let o = Command::cargo_bin("sutureformer")
        .unwrap()
        .args(["densify", "--keyframes"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("keys.json") && err.contains("keyframes"),
        "{err}"
    );
}

/// Rewrites one entry of a trajectory's labels file with `edit` and returns the reader's
/// error.
fn corrupt(edit: impl Fn(&mut Value)) -> DatasetError {
    let d = dataset();
    let id = TrajectoryId {
        patient: "001".into(),
        trajectory: "010".into(),
    };
    let path = d.path().join("001/010").join(labels_file_name(&id));
    let mut v: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, v.to_string()).unwrap();
    let data = Dataset::open(d.path(), None).unwrap();
    let r = &data.trajectories()[0];
    data.load(r, false).unwrap_err()
}

#[test]
fn reader_rejects_corrupted_labels() {
    let msg = |e: DatasetError| e.to_string();
    let e = msg(corrupt(|v| v["labels"][3]["pos_x"] = json!(12.5)));
    assert!(e.contains("entry 3: pos_x is not an integer"), "{e}");
    let e = msg(corrupt(|v| {
        v["labels"][4].as_object_mut().unwrap().remove("pos_y");
    }));
    assert!(e.contains("entry 4: pos_y is missing"), "{e}");
    let e = msg(corrupt(|v| v["labels"][5]["pos_x"] = json!(640)));
    assert!(e.contains("entry 5: point (640, "), "{e}");
    let e = msg(corrupt(|v| v["labels"][6]["confidence"] = json!(1.5)));
    assert!(
        e.contains("entry 6: confidence 1.5 is outside [0, 1]"),
        "{e}"
    );
    let e = msg(corrupt(|v| v["labels"][7]["frame_index"] = json!(2)));
    assert!(
        e.contains("entry 7: frame_index 2 does not increase"),
        "{e}"
    );
    let e = msg(corrupt(|v| {
        for l in v["labels"].as_array_mut().unwrap().iter_mut().skip(1) {
            l["is_keyframe"] = json!(false);
        }
    }));
    assert!(
        e.contains("1 keyframes; a trajectory needs at least 2"),
        "{e}"
    );
    assert!(e.contains("001_010_labels.json"), "{e}");
    let e = msg(corrupt(|v| v["labels"] = json!({})));
    assert!(e.contains("no \"labels\" array"), "{e}");
}

/// Writes a labels file as raw text, so that number spellings like `3.0` reach the reader
/// exactly as written (a `serde_json::Value` round trip decides spellings itself).
fn write_raw_labels(root: &Path, pos_x_3: &str, frame_index_4: &str) -> std::path::PathBuf {
    let mut entries = Vec::new();
    for i in 0..8 {
        let x = match i {
            3 => pos_x_3.to_string(),
            _ => (100 + i).to_string(),
        };
        let fi = match i {
            4 => frame_index_4.to_string(),
            _ => i.to_string(),
        };
        let kf = i % 2 == 0;
        entries.push(format!(
            r#"{{"frame_file": "{i:06}.png", "pos_x": {x}, "pos_y": 50, "is_keyframe": {kf}, "confidence": {}, "frame_index": {fi}}}"#,
            if kf { "1.0" } else { "0.45" }
        ));
    }
    let text = format!(
        "{{\"width\": {W}, \"height\": {H}, \"labels\": [\n{}\n]}}\n",
        entries.join(",\n")
    );
    let dir = root.join("001/001");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("001_001_labels.json");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn reader_accepts_integral_floats_as_integers() {
    let d = tempfile::tempdir().unwrap();
    let path = write_raw_labels(d.path(), "3.0", "4.0");
    // The spelling survives to the parser: the file says 3.0, and JSON parses it as a float
    // (so the reader's integral-float branch, not its integer branch, is exercised).
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.contains(r#""pos_x": 3.0,"#) && text.contains(r#""frame_index": 4.0}"#),
        "{text}"
    );
    let v: Value = serde_json::from_str(&text).unwrap();
    assert!(v["labels"][3]["pos_x"].is_f64() && v["labels"][3]["pos_x"].as_i64().is_none());
    let data = Dataset::open(d.path(), None).unwrap();
    let t = data.load(&data.trajectories()[0], false).unwrap();
    assert_eq!((t.labels[3].x, t.labels[2].x), (3, 102));
    assert_eq!(t.labels[4].frame_index, Some(4));
    // A non-integral float, or one beyond the exactly representable integers, is not.
    for (bad, field) in [("3.5", "3.5"), ("1e300", "1e300")] {
        let d = tempfile::tempdir().unwrap();
        write_raw_labels(d.path(), bad, "4");
        let data = Dataset::open(d.path(), None).unwrap();
        let e = data
            .load(&data.trajectories()[0], false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("entry 3: pos_x is not an integer"),
            "{field}: {e}"
        );
    }
    let d = tempfile::tempdir().unwrap();
    write_raw_labels(d.path(), "3", "4.25");
    let data = Dataset::open(d.path(), None).unwrap();
    let e = data
        .load(&data.trajectories()[0], false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("entry 4: frame_index is not an integer"), "{e}");
}

#[test]
fn reader_checks_frames_when_needed() {
    let d = dataset();
    let data = Dataset::open(d.path(), None).unwrap();
    let r = &data.trajectories()[0];
    let e = data.load(r, true).unwrap_err();
    assert!(
        matches!(e, DatasetError::MissingFrame { index: 0, .. }),
        "{e}"
    );
    // Write every frame, one of the wrong size.
    let t = data.load(r, false).unwrap();
    for (i, l) in t.labels.iter().enumerate() {
        let (w, h) = if i == 2 { (W / 2, H) } else { (W, H) };
        image::RgbImage::new(w, h)
            .save(r.dir.join(&l.frame_file))
            .unwrap();
    }
    let e = data.load(r, true).unwrap_err();
    assert!(
        matches!(e, DatasetError::FrameSizeMismatch { found_w: 320, .. }),
        "{e}"
    );
    image::RgbImage::new(W, H)
        .save(r.dir.join(&t.labels[2].frame_file))
        .unwrap();
    assert!(data.load(r, true).is_ok());
    // A trajectory folder without its labels file is an error, not a silent skip.
    std::fs::create_dir_all(d.path().join("003/030")).unwrap();
    let e = Dataset::open(d.path(), None).unwrap_err();
    assert!(e.to_string().contains("003_030_labels.json"), "{e}");
}

fn baseline(root: &Path, setting: &str, method: &str) -> Value {
    let out = root.join(format!("pred-{method}.json"));
    Command::cargo_bin("sutureformer")
        .unwrap()
        .args([
            "baseline",
            "--setting",
            setting,
            "--method",
            method,
            "--data",
        ])
        .arg(root)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap()
}

#[test]
fn baselines_extrapolate_the_observation() {
    // A straight path at constant speed (5, 2) px per frame: velocity-based methods are
    // exact, hold is not.
    let d = tempfile::tempdir().unwrap();
    write_manifest(d.path());
    let keys: Vec<Keyframe> = (0..9)
        .map(|i| Keyframe {
            frame_index: 4 * i,
            x: 100.0 + 20.0 * i as f64,
            y: 200.0 + 8.0 * i as f64,
        })
        .collect();
    write_trajectory(
        d.path(),
        "001",
        "001",
        &densify_labels(frame(), &keys).unwrap(),
    );
    for setting in ["kf6", "kf3"] {
        for method in ["quadratic", "constant-velocity", "circle"] {
            let pred = baseline(d.path(), setting, method);
            let r = score_json(
                d.path(),
                &pred,
                &["--setting", setting, "--protocol", "dense"],
            );
            assert!(r["ade"].as_f64().unwrap() < 1e-3, "{setting} {method}: {r}");
        }
        let hold = baseline(d.path(), setting, "hold");
        let pts = hold["001/001"].as_array().unwrap();
        // kf6 observes frames 0..=20 (last point (200, 240)); kf3 0..=8 ((140, 216)).
        let last = if setting == "kf6" {
            json!([200.0, 240.0])
        } else {
            json!([140.0, 216.0])
        };
        // Normalised f32 coordinates carry about 1e-5 px of round-off.
        let near = |p: &Value| {
            (0..2).all(|i| (p[i].as_f64().unwrap() - last[i].as_f64().unwrap()).abs() < 1e-4)
        };
        assert!(pts.iter().all(near), "{setting}: {hold}");
        assert_eq!(pts.len(), if setting == "kf6" { 12 } else { 24 });
    }
    // Skipped trajectories get no prediction.
    let d = dataset();
    let pred = baseline(d.path(), "kf6", "hold");
    assert!(pred.get("002/021").is_none());
    assert_eq!(pred.as_object().unwrap().len(), 3);
}

#[cfg(feature = "onnx")]
#[test]
fn bench_reports_both_backends_on_a_golden_bundle() {
    let bench_with = |folder: &str, frames: &str, extra: &[&str]| -> Value {
        let model = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/golden")
            .join(folder);
        let out = Command::cargo_bin("sutureformer")
            .unwrap()
            .args([
                "bench",
                "--frames",
                frames,
                "--predict",
                "3",
                "--repeats",
                "1",
            ])
            .args(extra)
            .args(["--format", "json", "--model"])
            .arg(&model)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let bench = |folder: &str, frames: &str| bench_with(folder, frames, &[]);
    // A stride-3 causal bundle: the streamed push is timed after a frame the stream keeps.
    let r = bench("student-causal-s3", "16");
    assert!(r["native_ms_per_frame"].as_f64().unwrap() > 0.0, "{r}");
    let r = bench("student-causal", "4");
    for key in [
        "native_ms_per_clip",
        "onnx_ms_per_clip",
        "native_ms_per_frame",
        "onnx_ms_per_frame",
        "ratio",
        "native_conv_gflops",
        "peak_gflops",
    ] {
        assert!(r[key].as_f64().unwrap() > 0.0, "{key}: {r}");
    }
    let ratio = r["onnx_ms_per_clip"].as_f64().unwrap() / r["native_ms_per_clip"].as_f64().unwrap();
    assert!((r["ratio"].as_f64().unwrap() - ratio).abs() < 1e-9);
    assert_eq!(r["guidance"], "causal");
    assert!(r["stream"]["ratio"].as_f64().unwrap() > 0.0);
    assert!(r.get("ops").is_none(), "ops without --layers: {r}");

    // --layers: every convolution, and every other kind of operation over one push
    // (causal: one token attending to the 4 cached frames) or one clip (window, stride
    // 1: 6 tokens, each attending to those before it and itself).
    let cases = [
        ("student-causal", "4", 1, 4, 2, 16),
        ("teacher-window", "6", 6, 6, 4, 32),
    ];
    for (folder, frames, tokens, keys, l, d) in cases {
        let r = bench_with(folder, frames, &["--layers", "--no-onnxruntime"]);
        let layers = r["layers"].as_array().unwrap();
        let ops = r["ops"].as_array().unwrap();
        let names: Vec<&str> = ops.iter().map(|o| o["op"].as_str().unwrap()).collect();
        assert_eq!(
            names,
            [
                "input check (finite frame)",
                "convolutions",
                "mean pool",
                "cnn_proj",
                "coordinate features (sin, cos)",
                "coordinate encoder",
                "obs_proj",
                "q, k, v projection",
                "attention",
                "attention output",
                "feed-forward in",
                "GELU (libm erff)",
                "feed-forward out",
                "LayerNorm",
            ],
            "{folder}"
        );
        let frames_encoded: u64 = tokens;
        let conv_macs: u64 = layers.iter().map(|l| l["macs"].as_u64().unwrap()).sum();
        let op = |name: &str| ops.iter().find(|o| o["op"] == name).unwrap();
        assert_eq!(
            op("convolutions")["macs"].as_u64().unwrap(),
            conv_macs * frames_encoded,
            "{folder}"
        );
        let lin = |name: &str| {
            (
                op(name)["calls"].as_u64().unwrap(),
                op(name)["macs"].as_u64().unwrap(),
            )
        };
        // `l` Transformer layers of width `d` (the golden architectures).
        let (l, d): (u64, u64) = (l, d);
        assert_eq!(
            lin("q, k, v projection"),
            (l * tokens, l * tokens * d * 3 * d),
            "{folder}"
        );
        assert_eq!(
            lin("attention output"),
            (l * tokens, l * tokens * d * d),
            "{folder}"
        );
        // Attention: q·k and a·v, 2 D multiply-adds a visible key.
        let visible: u64 = if tokens == 1 { keys } else { (1..=keys).sum() };
        let tokens: u64 = tokens;
        assert_eq!(
            lin("attention"),
            (l * tokens, l * 2 * d * visible),
            "{folder}"
        );
        assert_eq!(
            op("LayerNorm")["calls"].as_u64().unwrap(),
            (2 * l + 1) * tokens,
            "{folder}"
        );
        for o in ops {
            assert!(o["us"].as_f64().unwrap() > 0.0, "{folder}: {o}");
        }
    }
}

/// Predictions = ground truth of the predicted frames shifted by a per-trajectory offset.
fn shifted(root: &Path, k: usize, offsets: &[(&str, f64, f64)]) -> Value {
    let mut pred = predictions(root, k, 0.0, 0.0);
    for &(id, dx, dy) in offsets {
        for p in pred[id].as_array_mut().unwrap() {
            *p = json!([p[0].as_f64().unwrap() + dx, p[1].as_f64().unwrap() + dy]);
        }
    }
    pred
}

#[test]
fn frechet_needs_two_scored_points_and_its_mean_says_how_many() {
    // 001/001: 9 keyframes, kf6 scores 3 predicted keyframes; 001/002: 7 keyframes
    // (frames 0..=24), kf6 observes 0..=20 and predicts 21..=24, one of them a keyframe.
    let d = tempfile::tempdir().unwrap();
    write_manifest(d.path());
    write_trajectory(d.path(), "001", "001", &labels(0.0, 9));
    write_trajectory(d.path(), "001", "002", &labels(5.0, 7));
    let pred = shifted(d.path(), 6, &[("001/001", 3.0, 4.0), ("001/002", 6.0, 8.0)]);
    assert_eq!(pred["001/002"].as_array().unwrap().len(), 4);
    // ADE and FDE average both (5 and 10); FD only the first: 5, not 7.5 nor 2.5.
    let r = score_json(d.path(), &pred, &["--setting", "kf6"]);
    assert_eq!(
        r,
        json!({"ade": 7.5, "fde": 7.5, "fd": 5.0, "fd_n": 1, "n": 2, "skipped": 0})
    );
    // Dense scores 4 frames of 001/002: both have FD.
    let r = score_json(
        d.path(),
        &pred,
        &["--setting", "kf6", "--protocol", "dense"],
    );
    assert_eq!((r["fd"].clone(), r["fd_n"].clone()), (json!(7.5), json!(2)));

    // Only the one-keyframe trajectory: FD is absent, in every format.
    let d = tempfile::tempdir().unwrap();
    write_manifest(d.path());
    write_trajectory(d.path(), "001", "002", &labels(5.0, 7));
    let pred = shifted(d.path(), 6, &[("001/002", 6.0, 8.0)]);
    let r = score_json(d.path(), &pred, &["--setting", "kf6"]);
    assert_eq!(
        r,
        json!({"ade": 10.0, "fde": 10.0, "fd": null, "fd_n": 0, "n": 1, "skipped": 0})
    );
    let pred_path = d.path().join("pred.json");
    let run = |format: &str| {
        let out = Command::cargo_bin("sutureformer")
            .unwrap()
            .args(["score", "--setting", "kf6", "--format", format, "--data"])
            .arg(d.path())
            .arg("--pred")
            .arg(&pred_path)
            .output()
            .unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stdout).unwrap()
    };
    assert_eq!(run("csv"), "ade,fde,fd,fd_n,n,skipped\n10,10,,0,1,0\n");
    let table = run("table");
    assert!(
        table.contains("| 10.00 | 10.00 | - | 0 | 1 | 0 |"),
        "{table}"
    );
    assert!(
        table.contains("FD covers the 0 of 1 trajectories with at least two scored frames"),
        "{table}"
    );
}

/// Rewrites every labels file of the `dataset()` without `width`/`height` and removes
/// `dataset.json`: nothing on disk records the frame size.
fn labels_only() -> tempfile::TempDir {
    let d = dataset();
    std::fs::remove_file(d.path().join("dataset.json")).unwrap();
    for (p, t) in [
        ("001", "010"),
        ("001", "011"),
        ("002", "020"),
        ("002", "021"),
    ] {
        let id = TrajectoryId {
            patient: p.into(),
            trajectory: t.into(),
        };
        let path = d.path().join(p).join(t).join(labels_file_name(&id));
        let mut v: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let o = v.as_object_mut().unwrap();
        assert!(o.remove("width").is_some() && o.remove("height").is_some());
        std::fs::write(&path, v.to_string()).unwrap();
    }
    d
}

#[test]
fn frame_size_flag_for_labels_only_datasets() {
    // The same labels with their sizes make the predictions.
    let src = dataset();
    let pred = predictions(src.path(), 6, 3.0, 4.0);
    let d = labels_only();
    // Nothing records the size: an error that says how to declare it.
    let e = score_err(d.path(), &pred, &["--setting", "kf6"]);
    assert!(
        e.contains("cannot determine the frame size")
            && e.contains("--frame-size WxH")
            && e.contains("001_010_labels.json"),
        "{e}"
    );
    // Declared, it scores as the dataset with its sizes did.
    let r = score_json(
        d.path(),
        &pred,
        &["--setting", "kf6", "--frame-size", "640x480"],
    );
    assert_eq!((r["ade"].clone(), r["n"].clone()), (json!(5.0), json!(3)));
    // The declared size is the frame the points must lie in.
    let e = score_err(
        d.path(),
        &pred,
        &["--setting", "kf6", "--frame-size", "200x480"],
    );
    assert!(e.contains("is outside the 200x480 frame"), "{e}");
    // Malformed sizes are refused by the parser.
    for bad in ["640", "640x", "x480", "640x480x3", "1x480", "0x480"] {
        let e = score_err(d.path(), &pred, &["--setting", "kf6", "--frame-size", bad]);
        assert!(e.contains("--frame-size"), "{bad}: {e}");
    }
    // baseline reads the dataset with the same rule.
    let out = d.path().join("hold.json");
    let run = |size: Option<&str>| {
        let mut c = Command::cargo_bin("sutureformer").unwrap();
        c.args(["baseline", "--setting", "kf6", "--method", "hold", "--data"])
            .arg(d.path())
            .arg("--out")
            .arg(&out);
        if let Some(size) = size {
            c.args(["--frame-size", size]);
        }
        c.output().unwrap()
    };
    let o = run(None);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot determine the frame size"));
    let o = run(Some("640x480"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let hold: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(hold.as_object().unwrap().len(), 3);
}

#[test]
fn frame_size_flag_must_agree_with_every_source() {
    // dataset.json says 640x480.
    let d = dataset();
    let pred = predictions(d.path(), 6, 0.0, 0.0);
    let e = score_err(
        d.path(),
        &pred,
        &["--setting", "kf6", "--frame-size", "800x600"],
    );
    assert!(
        e.contains("--frame-size says 800x600") && e.contains("dataset.json says 640x480"),
        "{e}"
    );
    let r = score_json(
        d.path(),
        &pred,
        &["--setting", "kf6", "--frame-size", "640x480"],
    );
    assert_eq!(r["n"], 3);
    // The labels say 640x480 (no dataset.json).
    std::fs::remove_file(d.path().join("dataset.json")).unwrap();
    let e = score_err(
        d.path(),
        &pred,
        &["--setting", "kf6", "--frame-size", "800x600"],
    );
    assert!(
        e.contains("--frame-size says 800x600") && e.contains("001_010_labels.json says 640x480"),
        "{e}"
    );
    // Only a PNG says it (no dataset.json, no size in the labels).
    let d = labels_only();
    let data = Dataset::open(d.path(), None)
        .unwrap()
        .with_frame_size(FrameSize::new(640, 480).unwrap())
        .unwrap();
    for r in data.trajectories() {
        let t = data.load(r, false).unwrap();
        image::RgbImage::new(W, H)
            .save(r.dir.join(&t.labels[0].frame_file))
            .unwrap();
    }
    let e = score_err(
        d.path(),
        &pred,
        &["--setting", "kf6", "--frame-size", "800x600"],
    );
    assert!(
        e.contains("--frame-size says 800x600") && e.contains("000000.png says 640x480"),
        "{e}"
    );
    assert_eq!(score_json(d.path(), &pred, &["--setting", "kf6"])["n"], 3);
    let r = score_json(
        d.path(),
        &pred,
        &["--setting", "kf6", "--frame-size", "640x480"],
    );
    assert_eq!(r["n"], 3);
    // A labels file with half a size is invalid, not silently ignored.
    let e = corrupt(|v| {
        v.as_object_mut().unwrap().remove("height");
    })
    .to_string();
    assert!(
        e.contains("001_010_labels.json: width without height"),
        "{e}"
    );
    let e = corrupt(|v| v["width"] = json!("640")).to_string();
    assert!(e.contains("width is not a frame size in pixels"), "{e}");
}

/// A `[T,4,128,128]` observation (and optionally a `z_frames` reference) for `stream-check`.
fn stream_inputs(path: &Path, t: usize, reference: Option<(usize, f32)>) {
    use safetensors::{Dtype, tensor::TensorView};
    let bytes = |v: Vec<f32>| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let n = t * 4 * 128 * 128;
    let images = bytes((0..n).map(|i| ((i * 31) % 97) as f32 / 97.0).collect());
    let coords = bytes((0..2 * t).map(|i| 0.4 + 0.02 * i as f32).collect());
    let z = reference.map(|(d, v)| bytes(vec![v; t * d]));
    let mut views = vec![
        (
            "images",
            TensorView::new(Dtype::F32, vec![t, 4, 128, 128], &images).unwrap(),
        ),
        (
            "coords",
            TensorView::new(Dtype::F32, vec![t, 2], &coords).unwrap(),
        ),
    ];
    if let (Some(z), Some((d, _))) = (&z, reference) {
        views.push((
            "z_frames",
            TensorView::new(Dtype::F32, vec![t, d], z).unwrap(),
        ));
    }
    safetensors::serialize_to_file(views, None, path).unwrap();
}

#[test]
fn stream_check_reports_bit_identity_and_sizes_and_fails_on_a_wrong_reference() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/student-causal-s3");
    let d = tempfile::tempdir().unwrap();
    let inputs = d.path().join("inputs.safetensors");
    stream_inputs(&inputs, 5, None);
    let run = |inputs: &Path| {
        Command::cargo_bin("sutureformer")
            .unwrap()
            .arg("stream-check")
            .arg("--model")
            .arg(&model)
            .arg("--inputs")
            .arg(inputs)
            .output()
            .unwrap()
    };
    let out = run(&inputs);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["bit_identical"], true, "{r}");
    assert_eq!(r["frames"], 5);
    assert_eq!(r["obs_stride"], 3);
    assert_eq!(r["frame_bytes"], 4 * 4 * 128 * 128);
    assert!(r["stream_bytes"].as_u64().unwrap() > 0 && r["weight_bytes"].as_u64().unwrap() > 0);
    let dm: usize =
        serde_json::from_str::<Value>(&std::fs::read_to_string(model.join("model.json")).unwrap())
            .unwrap()["architecture"]["d_model"]
            .as_u64()
            .unwrap() as usize;
    stream_inputs(&inputs, 5, Some((dm, 100.0)));
    let out = run(&inputs);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("reference"));
}
