//! End-to-end tests of `sutureformer predict` (embedded default, live, tract, datasets and
//! loose clips, the error cases) and `sutureformer render` on a small generated split.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use serde_json::Value;
use sutureformer_assets::PathKind;
use sutureformer_data::dataset::{Dataset, TrajectoryId, labels_file_name};
use sutureformer_data::synthetic::{self as synth, Frames};
use sutureformer_synth::{CountInterval, SceneConfig};

fn bin() -> Command {
    Command::cargo_bin("sutureformer").unwrap()
}

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/golden")
        .join(name)
}

/// Runs `predict ARGS --out OUT --format json`; returns the printed summary and the
/// written prediction.json.
fn predict(out: &Path, args: &[&str]) -> (Value, Value) {
    let o = bin()
        .arg("predict")
        .args(args)
        .arg("--out")
        .arg(out)
        .args(["--format", "json"])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "predict {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: Value = serde_json::from_slice(&o.stdout).unwrap();
    let doc: Value =
        serde_json::from_slice(&std::fs::read(out.join("prediction.json")).unwrap()).unwrap();
    (summary, doc)
}

/// `predict` with ARGS must fail; returns stderr.
fn predict_fails(args: &[&str]) -> String {
    let out = tempfile::tempdir().unwrap();
    let o = bin()
        .arg("predict")
        .args(args)
        .arg("--out")
        .arg(out.path())
        .output()
        .unwrap();
    assert!(!o.status.success(), "predict {args:?} succeeded");
    assert!(
        !out.path().join("prediction.json").exists(),
        "a failed run left output"
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn points(v: &Value) -> Vec<(usize, f64, f64)> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["frame"].as_u64().unwrap() as usize,
                p["x"].as_f64().unwrap(),
                p["y"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// The frames of a GIF (as RGBA images).
fn gif_frames(path: &Path) -> Vec<image::RgbaImage> {
    use image::AnimationDecoder;
    let f = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    image::codecs::gif::GifDecoder::new(f)
        .unwrap()
        .into_frames()
        .map(|f| f.unwrap().into_buffer())
        .collect()
}

/// Checks the three files of a run against its prediction.json.
fn check_outputs(out: &Path, doc: &Value) {
    let (w, h) = (
        doc["clip"]["frame_width"].as_u64().unwrap() as u32,
        doc["clip"]["frame_height"].as_u64().unwrap() as u32,
    );
    let n = doc["clip"]["frames"].as_u64().unwrap() as usize;
    let observed = points(&doc["observed"]);
    let predicted = points(&doc["predicted"]);
    let truth = points(&doc["truth"]);
    let baseline = points(&doc["baseline"]);
    assert_eq!(observed.len() + predicted.len(), n);
    assert_eq!(predicted.len(), truth.len());
    assert_eq!(predicted.len(), baseline.len());
    // Frame indices: observed 0..n_obs, then every predicted frame.
    for (i, p) in observed.iter().chain(&predicted).enumerate() {
        assert_eq!(p.0, i);
    }
    for (a, b) in predicted.iter().zip(&truth) {
        assert_eq!(a.0, b.0);
    }
    for p in predicted.iter().chain(&observed) {
        assert!((0.0..=f64::from(w - 1)).contains(&p.1) && (0.0..=f64::from(h - 1)).contains(&p.2));
    }
    // The first predicted point is at most one step (delta_max in normalised units) from
    // the last observed point: the red path starts there.
    let last = observed.last().unwrap();
    let first = predicted[0];
    let dmax = 0.07 * f64::from(w.max(h));
    assert!(
        ((first.1 - last.1).powi(2) + (first.2 - last.2).powi(2)).sqrt() <= dmax,
        "{first:?} vs {last:?}"
    );
    let k = &doc["keyframe"];
    for m in ["model", "baseline"] {
        assert!(k[m]["ade"].as_f64().unwrap() >= 0.0);
        assert!(k[m]["fde"].as_f64().unwrap() >= 0.0);
    }
    // overlay.png: the clip's frame size, and red (the prediction, drawn last) at the
    // last observed point, where every future path starts.
    let overlay = image::open(out.join("overlay.png")).unwrap().into_rgb8();
    assert_eq!(overlay.dimensions(), (w, h));
    let px = overlay.get_pixel(last.1.round() as u32, last.2.round() as u32);
    assert_eq!(
        px.0,
        PathKind::Prediction.rgb(),
        "overlay at the last observed point"
    );
    // clip.gif: one frame per clip frame, at most 640 wide, the clip's aspect ratio.
    let frames = gif_frames(&out.join("clip.gif"));
    assert_eq!(frames.len(), n);
    let (gw, gh) = frames[0].dimensions();
    assert!(gw <= 640 && gw > 0);
    assert!((f64::from(gh) / f64::from(gw) - f64::from(h) / f64::from(w)).abs() < 0.01);
    // The animation changes as the paths grow.
    assert_ne!(frames[0], frames[n - 1]);
}

/// The committed native prediction on the embedded default clip, which the browser test
/// (`web/tests/e2e.mjs`) compares with the red path it reads off a screenshot.
const COMMITTED_PREDICTION: &str = "../web/tests/embedded-prediction.json";

/// Compares the embedded default's prediction with [`COMMITTED_PREDICTION`], bit for bit
/// (f64 values as JSON writes them). `SUTUREFORMER_BLESS=1` rewrites the file instead
/// (`scripts/golden-hashes` does, when the default model or clip changes on purpose).
fn check_committed_prediction(doc: &Value) {
    let mut want = serde_json::Map::new();
    want.insert(
        "comment".into(),
        Value::from(
            "sutureformer predict on the embedded default (native); written by \
             SUTUREFORMER_BLESS=1 cargo test -p sutureformer --test predict \
             predict_on_the_embedded_default, checked by that test",
        ),
    );
    want.insert("model".into(), doc["model"]["name"].clone());
    want.insert("setting".into(), doc["setting"].clone());
    want.insert("clip".into(), doc["clip"].clone());
    for key in [
        "observed",
        "predicted",
        "truth",
        "keyframes",
        "baseline_method",
        "baseline",
    ] {
        want.insert(key.into(), doc[key].clone());
    }
    want.insert("keyframe".into(), doc["keyframe"].clone());
    want.insert("dense".into(), doc["dense"].clone());
    let want = Value::Object(want);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(COMMITTED_PREDICTION);
    if std::env::var_os("SUTUREFORMER_BLESS").is_some_and(|v| v == "1") {
        let mut text = serde_json::to_string_pretty(&want).unwrap();
        text.push('\n');
        std::fs::write(&path, text).unwrap();
        return;
    }
    let have: Value = serde_json::from_slice(
        &std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        have == want,
        "{} differs from the embedded default's prediction (SUTUREFORMER_BLESS=1 rewrites it)",
        path.display()
    );
}

#[test]
fn predict_on_the_embedded_default() {
    let out = tempfile::tempdir().unwrap();
    let (summary, doc) = predict(out.path(), &[]);
    check_outputs(out.path(), &doc);
    assert_eq!(doc["setting"], "kf6");
    assert_eq!(doc["model"]["backend"], "native");
    assert_eq!(doc["model"]["setting"], "kf6");
    assert_eq!(doc["stand_in"], Value::Bool(false));
    assert!(doc["clip"]["origin"].as_str().unwrap().contains("embedded"));
    // kf6: three predicted keyframes scored; the summary repeats the document's scores.
    assert_eq!(doc["keyframes"].as_array().unwrap().len(), 3);
    assert_eq!(summary["keyframe"], doc["keyframe"]);
    // Pinned: the embedded model on the embedded clip (models/README.md; regenerate with
    // `sutureformer predict` when the default model or clip changes). The quadratic
    // baseline's value is independent of the model.
    let ade = |who: &str| doc["keyframe"][who]["ade"].as_f64().unwrap();
    assert!(
        (ade("model") - 36.73).abs() < 0.01,
        "model ADE {}",
        ade("model")
    );
    assert!(
        (ade("baseline") - 394.48).abs() < 0.01,
        "baseline ADE {}",
        ade("baseline")
    );
    assert_eq!(
        summary["n_obs"].as_u64().unwrap() as usize,
        points(&doc["observed"]).len()
    );
    assert!(summary["total_seconds"].as_f64().unwrap() > 0.0);
    check_committed_prediction(&doc);
    // Deterministic: a second run writes the same prediction.
    let again = tempfile::tempdir().unwrap();
    let (_, doc2) = predict(again.path(), &[]);
    assert_eq!(doc["predicted"], doc2["predicted"]);
    // The text summary names the metrics and the stand-in.
    let o = bin()
        .args(["predict", "--out"])
        .arg(again.path())
        .output()
        .unwrap();
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(
        text.contains("ADE") && text.contains("FDE") && text.contains("time:"),
        "{text}"
    );
    assert!(!text.contains("stand-in"), "{text}");
}

#[test]
fn live_streams_and_agrees_with_the_keyframe_prediction() {
    let out = tempfile::tempdir().unwrap();
    let (_, doc) = predict(out.path(), &["--live"]);
    check_outputs(out.path(), &doc);
    let n = doc["clip"]["frames"].as_u64().unwrap() as usize;
    let live = doc["live"].as_array().unwrap();
    // Every frame from the third to the one before the last, each predicting to the end.
    assert_eq!(live.len(), n - 3);
    for (i, step) in live.iter().enumerate() {
        let t = step["frame"].as_u64().unwrap() as usize;
        assert_eq!(t, i + 2);
        let p = points(&step["predicted"]);
        assert_eq!(p.len(), n - 1 - t);
        assert_eq!(p[0].0, t + 1);
        assert_eq!(points(&step["baseline"]).len(), n - 1 - t);
    }
    // The streamed prediction at the K-th keyframe is the whole-observation prediction, bit
    // for bit (a stream's z_ctx equals a full encode).
    let plain = tempfile::tempdir().unwrap();
    let (_, doc0) = predict(plain.path(), &[]);
    let n_obs = points(&doc0["observed"]).len();
    let at_k = live
        .iter()
        .find(|s| s["frame"].as_u64().unwrap() as usize == n_obs - 1)
        .unwrap();
    assert_eq!(at_k["predicted"], doc0["predicted"]);
    assert_eq!(doc["predicted"], doc0["predicted"]);
    // The GIF differs from the plain run's: the prediction moves.
    assert_ne!(
        std::fs::read(out.path().join("clip.gif")).unwrap(),
        std::fs::read(plain.path().join("clip.gif")).unwrap()
    );
}

/// The largest x or y difference, in pixels, between two predicted paths of equal length.
fn worst_gap(a: &Value, b: &Value) -> (usize, Vec<f64>) {
    let (p, q) = (points(a), points(b));
    assert_eq!(p.len(), q.len());
    let gaps = p
        .iter()
        .zip(&q)
        .map(|(a, b)| (a.1 - b.1).abs().max((a.2 - b.2).abs()))
        .collect();
    (p.len(), gaps)
}

#[test]
fn onnx_backend_matches_native_within_a_hundredth_of_a_pixel() {
    // The whole 53-step path on the golden stand-in (random weights: a rollout that does
    // not amplify float differences), through predict's own --model path.
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/teacher-causal");
    let golden = golden.to_str().unwrap();
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let (_, native) = predict(a.path(), &["--model", golden, "--backend", "native"]);
    let (_, onnx) = predict(b.path(), &["--model", golden, "--backend", "onnx"]);
    check_outputs(b.path(), &onnx);
    assert_eq!(onnx["model"]["backend"], "onnx");
    let (_, gaps) = worst_gap(&native["predicted"], &onnx["predicted"]);
    let worst = gaps.iter().copied().fold(0.0, f64::max);
    assert!(worst < 0.01, "native vs tract: {worst} px");
    // The embedded trained model is checked step by step against PyTorch (and so native
    // against tract) in cli/tests/shipped.rs: both backends are fed the same p_k, g_k at
    // every step, which a closed-loop comparison of two rollouts cannot do (a trained
    // rollout amplifies a one-ulp difference step after step).
}

fn small() -> SceneConfig {
    SceneConfig {
        width: 320,
        height: 240,
        frames: CountInterval::new(40, 60),
        ..SceneConfig::default()
    }
}

/// A small synthetic dataset (3 patients × 2 trajectories).
fn synth_dataset(root: &Path, frames: Frames) {
    let options = synth::Options {
        out: root.to_path_buf(),
        patients: 3,
        trajectories_per_patient: 2,
        seed: 5,
        config: small(),
        frames,
    };
    synth::generate(&options, &|| {}).unwrap();
}

#[test]
fn datasets_and_loose_clips_predict_alike() {
    let d = tempfile::tempdir().unwrap();
    synth_dataset(d.path(), Frames::Png);
    let data = d.path().to_str().unwrap();
    // Rendered from dataset.json ...
    let a = tempfile::tempdir().unwrap();
    let (_, rendered) = predict(a.path(), &["--data", data, "--trajectory", "001/001"]);
    check_outputs(a.path(), &rendered);
    assert_eq!(rendered["clip"]["id"], "001/001");
    assert_eq!(rendered["clip"]["frame_width"], 320);
    // ... and the same trajectory's PNG files as a loose clip: the same prediction.
    let dir = d.path().join("001/001");
    let id = TrajectoryId {
        patient: "001".into(),
        trajectory: "001".into(),
    };
    let labels = dir.join(labels_file_name(&id));
    let b = tempfile::tempdir().unwrap();
    let (_, loose) = predict(
        b.path(),
        &[
            "--frames",
            dir.to_str().unwrap(),
            "--labels",
            labels.to_str().unwrap(),
        ],
    );
    check_outputs(b.path(), &loose);
    assert_eq!(loose["predicted"], rendered["predicted"]);
    assert_eq!(loose["truth"], rendered["truth"]);

    // JPEG frames: the clip re-encoded; a prediction on slightly different pixels.
    let j = tempfile::tempdir().unwrap();
    let mut doc: Value = serde_json::from_slice(&std::fs::read(&labels).unwrap()).unwrap();
    for l in doc["labels"].as_array_mut().unwrap() {
        let png = l["frame_file"].as_str().unwrap().to_string();
        let jpg = Path::new(&png).with_extension("jpg");
        image::open(dir.join(&png))
            .unwrap()
            .save(j.path().join(&jpg))
            .unwrap();
        l["frame_file"] = Value::String(jpg.to_str().unwrap().to_string());
    }
    let jl = j.path().join("labels.json");
    std::fs::write(&jl, doc.to_string()).unwrap();
    let c = tempfile::tempdir().unwrap();
    let (_, jpeg) = predict(
        c.path(),
        &[
            "--frames",
            j.path().to_str().unwrap(),
            "--labels",
            jl.to_str().unwrap(),
        ],
    );
    check_outputs(c.path(), &jpeg);
    assert_eq!(jpeg["truth"], rendered["truth"]);
    assert_eq!(jpeg["observed"], rendered["observed"]);
}

#[test]
fn bad_inputs_get_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    synth_dataset(d.path(), Frames::Png);
    let id = TrajectoryId {
        patient: "000".into(),
        trajectory: "000".into(),
    };
    let src = d.path().join("000/000");
    let labels_path = src.join(labels_file_name(&id));
    let doc: Value = serde_json::from_slice(&std::fs::read(&labels_path).unwrap()).unwrap();
    let first_frame = doc["labels"][0]["frame_file"].as_str().unwrap().to_string();
    let loose = |edit: &dyn Fn(&Path, &mut Value)| -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        for e in std::fs::read_dir(&src).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), dir.path().join(e.file_name())).unwrap();
        }
        let mut doc = doc.clone();
        edit(dir.path(), &mut doc);
        let l = dir.path().join("labels.json");
        std::fs::write(&l, doc.to_string()).unwrap();
        (dir, l)
    };
    let args = |dir: &Path, l: &Path| -> Vec<String> {
        vec![
            "--frames".into(),
            dir.display().to_string(),
            "--labels".into(),
            l.display().to_string(),
        ]
    };
    let run = |a: Vec<String>| predict_fails(&a.iter().map(String::as_str).collect::<Vec<_>>());

    // Missing frame.
    let (dir, l) = loose(&|dir, _| std::fs::remove_file(dir.join(&first_frame)).unwrap());
    let e = run(args(dir.path(), &l));
    assert!(e.contains("missing") && e.contains(&first_frame), "{e}");
    // Unreadable PNG: a truncated file.
    let (dir, l) = loose(&|dir, _| {
        let p = dir.join(&first_frame);
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..40]).unwrap();
    });
    let e = run(args(dir.path(), &l));
    assert!(e.contains(&first_frame), "{e}");
    // Not an image at all.
    let (dir, l) = loose(&|dir, _| std::fs::write(dir.join(&first_frame), b"not a png").unwrap());
    let e = run(args(dir.path(), &l));
    assert!(e.contains(&first_frame), "{e}");
    // Labels that do not match the frames: a declared size the PNGs do not have ...
    let (dir, l) = loose(&|_, doc| {
        doc["width"] = 640.into();
        doc["height"] = 480.into();
    });
    let e = run(args(dir.path(), &l));
    assert!(e.contains("320x240") && e.contains("640x480"), "{e}");
    // ... a point outside the frames ...
    let (dir, l) = loose(&|_, doc| doc["labels"][3]["pos_x"] = 5000.into());
    let e = run(args(dir.path(), &l));
    assert!(e.contains("entry 3") && e.contains("outside"), "{e}");
    // ... a frame the labels name that is not there.
    let (dir, l) = loose(&|_, doc| doc["labels"][2]["frame_file"] = "nope.png".into());
    let e = run(args(dir.path(), &l));
    assert!(e.contains("nope.png"), "{e}");

    // A model for the other setting.
    let e = predict_fails(&["--setting", "kf3"]);
    assert!(e.contains("kf6") && e.contains("kf3"), "{e}");
    let kf3 = golden("student-causal");
    let e = predict_fails(&["--model", kf3.to_str().unwrap(), "--setting", "kf6"]);
    assert!(
        e.contains("golden-student-causal") && e.contains("kf3"),
        "{e}"
    );
    // Live mode needs a causal model.
    let window = golden("student-window");
    let e = predict_fails(&["--model", window.to_str().unwrap(), "--live"]);
    assert!(e.contains("causal"), "{e}");
    // An unknown trajectory, a missing bundle.
    let e = predict_fails(&["--data", d.path().to_str().unwrap(), "--trajectory", "9/9"]);
    assert!(e.contains("no trajectory 9/9"), "{e}");
    let e = predict_fails(&["--model", "/nonexistent-bundle"]);
    assert!(e.contains("model.json"), "{e}");
}

#[test]
fn another_bundle_and_setting_run_too() {
    // The kf3 golden student, streaming at stride 3.
    let out = tempfile::tempdir().unwrap();
    let m = golden("student-causal-s3");
    let (_, doc) = predict(out.path(), &["--model", m.to_str().unwrap(), "--live"]);
    assert_eq!(doc["setting"], "kf3");
    assert_eq!(doc["model"]["obs_stride"], 3);
    assert_eq!(doc["keyframes"].as_array().unwrap().len(), 6);
    check_outputs(out.path(), &doc);
}

#[test]
fn render_a_trajectory_and_a_split() {
    let d = tempfile::tempdir().unwrap();
    synth_dataset(d.path(), Frames::None);
    let out = tempfile::tempdir().unwrap();
    let data = d.path().to_str().unwrap();
    let o = bin()
        .args(["render", "--data", data, "--split", "train"])
        .args([
            "--methods",
            "model,quadratic,hold",
            "--columns",
            "2",
            "--out",
        ])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table: Value =
        serde_json::from_slice(&std::fs::read(out.path().join("scores-train.json")).unwrap())
            .unwrap();
    let dataset = Dataset::open(d.path(), None).unwrap();
    let n_train = dataset.select(Some("train")).unwrap().len();
    let rows = table["trajectories"].as_array().unwrap();
    assert_eq!(
        rows.len() + table["skipped"].as_u64().unwrap() as usize,
        n_train
    );
    assert!(!rows.is_empty());
    assert_eq!(table["methods"][1], "quadratic");
    // Worst ADE of the first method first.
    let ade: Vec<f64> = rows.iter().map(|r| r["ade"][0].as_f64().unwrap()).collect();
    assert!(ade.windows(2).all(|w| w[0] >= w[1]), "{ade:?}");
    // The contact sheet: a header plus a grid of 320-wide thumbnails in 2 columns.
    let sheet = image::open(out.path().join("contact-sheet-train.png")).unwrap();
    let thumb_h = 240 * 320 / 320;
    let grid_rows = rows.len().div_ceil(2) as u32;
    assert!(sheet.width() >= 2 * 320);
    assert!(sheet.height() > grid_rows * thumb_h);
    // Extrapolator scores equal `baseline` + `score`'s definition: check `hold` by hand on
    // the first row's trajectory.
    let id = rows[0]["id"].as_str().unwrap();
    let r = dataset
        .trajectories()
        .iter()
        .find(|t| t.id.to_string() == id)
        .unwrap();
    let t = dataset.load(r, false).unwrap();
    let s = t.split(sutureformer_core::split::Setting::Kf6).unwrap();
    let last = t.pixels(s.n_obs - 1..s.n_obs)[0];
    let truth = t.pixels(s.n_obs..s.len());
    let kf: Vec<_> = t.labels[s.n_obs..]
        .iter()
        .zip(&truth)
        .filter(|(l, _)| l.is_keyframe)
        .map(|(_, p)| p.distance(last))
        .collect();
    let hold_ade = kf.iter().sum::<f64>() / kf.len() as f64;
    let got = rows[0]["ade"][2].as_f64().unwrap();
    // Extrapolators run in f32 normalised coordinates: a few 1e-5 px from the exact hold.
    assert!((got - hold_ade).abs() < 1e-3, "{got} vs {hold_ade}");

    // One trajectory's overlay at full size.
    let o = bin()
        .args(["render", "--data", data, "--trajectory", id, "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = image::open(out.path().join(format!("{}.png", id.replace('/', "_")))).unwrap();
    assert_eq!((img.width(), img.height()), (320, 240));
    // Errors: neither --trajectory nor --split; an unknown method; a short predictions file.
    let o = bin()
        .args(["render", "--data", data, "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let o = bin()
        .args([
            "render",
            "--data",
            data,
            "--split",
            "test",
            "--methods",
            "spline",
            "--out",
        ])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("NAME=FILE"));
    let preds = out.path().join("short.json");
    std::fs::write(&preds, format!("{{\"{id}\": [[1, 2]]}}")).unwrap();
    let o = bin()
        .args(["render", "--data", data, "--trajectory", id, "--methods"])
        .arg(format!("mine={}", preds.display()))
        .arg("--out")
        .arg(out.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("short.json") && e.contains("1 points"), "{e}");
}
