//! `sutureformer eval` end to end on a small synthetic dataset: a non-learned method equals
//! `baseline` + `score`; a bundle runs natively and on tract with the same scores; bad
//! methods and settings are named errors.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use serde_json::Value;

fn bin() -> Command {
    Command::cargo_bin("sutureformer").unwrap()
}

/// A small synthetic dataset (6 patients, 2 trajectories each, short clips).
fn dataset() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    let cfg = d.path().join("scene.toml");
    std::fs::write(&cfg, "[frames]\nmin = 40\nmax = 50\n").unwrap();
    bin()
        .args([
            "synth",
            "--patients",
            "6",
            "--trajectories-per-patient",
            "2",
        ])
        .args(["--seed", "11", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(d.path().join("data"))
        .assert()
        .success();
    d
}

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/golden")
        .join(name)
}

fn eval_json(data: &Path, args: &[&str]) -> Value {
    let out = bin()
        .arg("eval")
        .arg("--data")
        .arg(data)
        .args(args)
        .args(["--format", "json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn close(a: &Value, b: &Value, tol: f64) -> bool {
    (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() <= tol
}

#[test]
fn extrapolators_equal_baseline_plus_score() {
    let d = dataset();
    let data = d.path().join("data");
    for setting in ["kf6", "kf3"] {
        let report = eval_json(
            &data,
            &[
                "--setting",
                setting,
                "--methods",
                "hold,circle,kinematic",
                "--protocol",
                "both",
            ],
        );
        for method in ["hold", "circle", "kinematic"] {
            let pred = d.path().join(format!("{method}-{setting}.json"));
            bin()
                .args(["baseline", "--setting", setting, "--method", method])
                .arg("--data")
                .arg(&data)
                .arg("--out")
                .arg(&pred)
                .assert()
                .success();
            for protocol in ["keyframe", "dense"] {
                let out = bin()
                    .args(["score", "--setting", setting, "--format", "json"])
                    .args(["--protocol", protocol])
                    .arg("--data")
                    .arg(&data)
                    .arg("--pred")
                    .arg(&pred)
                    .output()
                    .unwrap();
                assert!(out.status.success());
                let want: Value = serde_json::from_slice(&out.stdout).unwrap();
                let got = &report[method][protocol];
                for k in ["ade", "fde", "fd", "n", "fd_n"] {
                    assert_eq!(got[k], want[k], "{setting} {method} {protocol} {k}");
                }
            }
        }
        assert!(report["skipped"].is_number());
    }
}

#[test]
fn a_bundle_runs_natively_and_on_tract_alike() {
    let d = dataset();
    let data = d.path().join("data");
    let teacher = golden("teacher-window");
    let teacher = teacher.to_str().unwrap();
    let args = |backend: &'static str| {
        [
            "--setting",
            "kf6",
            "--split",
            "test",
            "--methods",
            teacher,
            "--backend",
            backend,
            "--protocol",
            "both",
        ]
    };
    let per = d.path().join("per.json");
    let out = bin()
        .arg("eval")
        .arg("--data")
        .arg(&data)
        .args(args("native"))
        .arg("--per-trajectory")
        .arg(&per)
        .args(["--format", "json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let native: Value = serde_json::from_slice(&out.stdout).unwrap();
    let onnx = eval_json(&data, &args("onnx"));
    for protocol in ["keyframe", "dense"] {
        let (a, b) = (&native[teacher][protocol], &onnx[teacher][protocol]);
        assert_eq!(a["n"], b["n"]);
        assert!(a["n"].as_u64().unwrap() >= 1);
        for k in ["ade", "fde", "fd"] {
            assert!(close(&a[k], &b[k], 0.01), "{protocol} {k}: {a} vs {b}");
        }
    }
    // Per-trajectory scores average to the table's.
    let rows: Value = serde_json::from_slice(&std::fs::read(&per).unwrap()).unwrap();
    let rows = rows[teacher].as_object().unwrap();
    let ades: Vec<f64> = rows
        .values()
        .filter_map(|r| r["keyframe"]["ade"].as_f64())
        .collect();
    let mean = ades.iter().sum::<f64>() / ades.len() as f64;
    assert!((mean - native[teacher]["keyframe"]["ade"].as_f64().unwrap()).abs() < 1e-9);
    // Oracle guidance changes the rollout (the policy reads its guidance).
    let guided = |g: &str| {
        eval_json(
            &data,
            &[
                "--setting",
                "kf6",
                "--split",
                "test",
                "--methods",
                teacher,
                "--guidance",
                g,
            ],
        )
    };
    let oracle = guided("oracle");
    assert_ne!(
        oracle[teacher]["keyframe"]["ade"],
        native[teacher]["keyframe"]["ade"]
    );
    // Kinematic guidance (fitted on the train split) is a third guidance: the bundle's
    // own is quadratic, so all three differ, and the run is deterministic.
    let kinematic = guided("kinematic");
    let ade = &kinematic[teacher]["keyframe"]["ade"];
    assert!(ade.as_f64().unwrap().is_finite());
    assert_ne!(ade, &native[teacher]["keyframe"]["ade"]);
    assert_ne!(ade, &oracle[teacher]["keyframe"]["ade"]);
    assert_eq!(guided("kinematic"), kinematic);
}

#[test]
fn bad_methods_and_settings_are_named() {
    let d = dataset();
    let data = d.path().join("data");
    let run = |args: &[&str]| {
        let out = bin()
            .arg("eval")
            .arg("--data")
            .arg(&data)
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&["--setting", "kf6", "--methods", "hold,teleport"]);
    assert!(e.contains("unknown method `teleport`"), "{e}");
    // The golden student is a kf3 model.
    let student = golden("student-causal");
    let e = run(&["--setting", "kf6", "--methods", student.to_str().unwrap()]);
    assert!(e.contains("the bundle is for kf3"), "{e}");
    let e = run(&["--setting", "kf6", "--guidance", "sideways"]);
    assert!(e.contains("sideways") || e.contains("guidance"), "{e}");
}
