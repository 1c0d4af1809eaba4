//! Tamper refusal through the binary (issue 19, item 3): a bundle with one flipped byte in
//! any of its files is refused by `predict --model`, `eval` and `bench`, each time with an
//! error that names the file. The bundles are the golden `student-causal` (extrapolator
//! guidance, format 1) and `student-causal-kinematic` when present (kinematic guidance,
//! format 2: its `kinematic.safetensors` is checked too).

use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/golden")
        .join(name)
}

/// Every file of a bundle folder but the manifest.
fn files(dir: &Path) -> Vec<String> {
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("model.json")).unwrap()).unwrap();
    manifest["files"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect()
}

fn setting_of(dir: &Path) -> String {
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("model.json")).unwrap()).unwrap();
    manifest["setting"].as_str().unwrap().to_string()
}

fn copy(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

fn refused(args: &[&str], file: &str) {
    let out = Command::cargo_bin("sutureformer")
        .unwrap()
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} accepted a tampered {file}");
    assert!(
        err.contains(&format!("{file}: SHA-256")),
        "{args:?}: the error does not name {file} and its hash: {err}"
    );
}

#[test]
fn one_flipped_byte_in_any_file_is_refused_by_every_command() {
    let bundles: Vec<PathBuf> = ["student-causal", "student-causal-kinematic"]
        .iter()
        .map(|b| golden(b))
        .filter(|d| d.join("model.json").is_file())
        .collect();
    let data = tempfile::tempdir().unwrap();
    let ds = data.path().join("data");
    let ok = Command::cargo_bin("sutureformer")
        .unwrap()
        .args(["synth", "--out", ds.to_str().unwrap(), "--patients", "3"])
        .args(["--trajectories-per-patient", "1"])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    for bundle in bundles {
        for file in files(&bundle) {
            let dir = tempfile::tempdir().unwrap();
            let b = dir.path().join("bundle");
            copy(&bundle, &b);
            let path = b.join(&file);
            let mut bytes = std::fs::read(&path).unwrap();
            let at = bytes.len() / 2;
            bytes[at] ^= 0x01;
            std::fs::write(&path, bytes).unwrap();
            let m = b.to_str().unwrap();
            let out = dir.path().join("out");
            refused(
                &["predict", "--model", m, "--out", out.to_str().unwrap()],
                &file,
            );
            refused(
                &[
                    "bench",
                    "--model",
                    m,
                    "--frames",
                    "2",
                    "--predict",
                    "2",
                    "--repeats",
                    "1",
                ],
                &file,
            );
            let setting = setting_of(&bundle);
            refused(
                &[
                    "eval",
                    "--data",
                    ds.to_str().unwrap(),
                    "--setting",
                    &setting,
                    "--methods",
                    m,
                ],
                &file,
            );
        }
    }
}
