//! `prepare --kinematic`: every row's `guidance_kinematic` against a recomputation made
//! here — the fold rule written out independently (train patients in name order, patient
//! `i` in fold `i mod 5`), each fold refitted through the library's fit on the examples
//! this test selects, and core's predictor called directly — plus the metadata record,
//! the copied weights file, and the refusals (scene features, another setting).

use std::collections::BTreeMap;
use std::path::Path;

use assert_cmd::Command;
use safetensors::SafeTensors;
use sutureformer_core::geometry::Point;
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::Dataset;
use sutureformer_data::shards::{META_KEY, ShardMeta};
use sutureformer_data::synthetic::{self as synth, Frames};
use sutureformer_eval::kinematic::{self, Scene};
use sutureformer_synth::{CountInterval, SceneConfig};

/// 10 patients of 4 small clips (the synth command's split: 7 train, 2 val, 1 test).
fn generate(out: &Path) {
    let options = synth::Options {
        out: out.to_path_buf(),
        patients: 10,
        trajectories_per_patient: 4,
        seed: 11,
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

fn run(args: &[&str]) -> std::process::Output {
    Command::cargo_bin("sutureformer")
        .unwrap()
        .args(args)
        .output()
        .unwrap()
}

fn run_ok(args: &[&str]) {
    let out = run(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn hex(bytes: &[u8]) -> String {
    sutureformer_bundle::sha256_hex(bytes)
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// Every row of a split folder: id → its `guidance_kinematic`, and each shard's record.
fn rows(dir: &Path) -> (BTreeMap<String, Vec<f32>>, Vec<ShardMeta>) {
    let mut out = BTreeMap::new();
    let mut metas = Vec::new();
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("shard-")
        })
        .collect();
    names.sort();
    for path in names {
        let bytes = std::fs::read(&path).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let meta: ShardMeta =
            serde_json::from_str(&header.metadata().as_ref().unwrap()[META_KEY]).unwrap();
        let off: Vec<i64> = st
            .tensor("pred_offsets")
            .unwrap()
            .data()
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        let g = f32s(st.tensor("guidance_kinematic").unwrap().data());
        for (r, id) in meta.trajectories.iter().enumerate() {
            let (a, b) = (off[r] as usize, off[r + 1] as usize);
            out.insert(id.clone(), g[2 * a..2 * b].to_vec());
        }
        metas.push(meta);
    }
    (out, metas)
}

fn predict(weights: &[u8], e: &kinematic::Example) -> Vec<f32> {
    let k = Kinematic::from_safetensors(weights).unwrap();
    let mut out = vec![Point::default(); e.truth.len()];
    k.predict(&e.observed, &e.observed_keyframes, &[], &mut out)
        .unwrap();
    out.iter().flat_map(|p| [p.x, p.y]).collect()
}

#[test]
fn train_rows_are_guided_out_of_fold_and_the_rest_by_the_file() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    generate(&data);
    let (ds, tensors) = (data.to_str().unwrap(), d.path().join("tensors"));
    let weights = d.path().join("k.safetensors");
    let pred = d.path().join("k.json");
    run_ok(&[
        "baseline",
        "--data",
        ds,
        "--setting",
        "kf6",
        "--method",
        "kinematic",
        "--split",
        "val",
        "--out",
        pred.to_str().unwrap(),
        "--save-weights",
        weights.to_str().unwrap(),
    ]);
    run_ok(&[
        "prepare",
        "--data",
        ds,
        "--setting",
        "kf6",
        "--split",
        "train,val",
        "--crop",
        "16",
        "--out",
        tensors.to_str().unwrap(),
        "--kinematic",
        weights.to_str().unwrap(),
    ]);
    let file = std::fs::read(&weights).unwrap();
    let dataset = Dataset::open(&data, None).unwrap();
    let examples = |split| {
        kinematic::examples(&dataset, Some(split), Setting::Kf6, Scene::None)
            .unwrap()
            .examples
    };
    let (train, val) = (examples("train"), examples("val"));
    let patient = |id: &str| id.split('/').next().unwrap().to_string();
    let mut patients: Vec<String> = train.iter().map(|e| patient(&e.id)).collect();
    patients.sort();
    patients.dedup();
    assert!(patients.len() >= 5, "{patients:?}");
    let fold = |p: &str| patients.iter().position(|q| q == p).unwrap() % 5;
    let fold_weights: Vec<Vec<u8>> = (0..5)
        .map(|f| {
            let others: Vec<_> = train
                .iter()
                .filter(|e| fold(&patient(&e.id)) != f)
                .cloned()
                .collect();
            kinematic::fit_examples(&others, &val, "train", "val", Setting::Kf6, Vec::new())
                .unwrap()
                .bytes
        })
        .collect();

    let folder = tensors.join("kf6-window");
    let (train_rows, train_meta) = rows(&folder.join("train"));
    let (val_rows, val_meta) = rows(&folder.join("val"));
    assert_eq!(train_rows.len(), train.len());
    assert_eq!(val_rows.len(), val.len());
    let mut differs = 0;
    for e in &train {
        let got = &train_rows[&e.id];
        assert_eq!(
            got,
            &predict(&fold_weights[fold(&patient(&e.id))], e),
            "{}",
            e.id
        );
        differs += usize::from(got != &predict(&file, e));
    }
    assert!(differs > 0, "out-of-fold guidance equals the full fit's");
    for e in &val {
        assert_eq!(&val_rows[&e.id], &predict(&file, e), "{}", e.id);
    }
    // The record, on every shard, and the weights beside the shards.
    for meta in train_meta.iter().chain(&val_meta) {
        let r = meta.kinematic.as_ref().unwrap();
        assert_eq!(r.weights_sha256, hex(&file));
        assert_eq!(r.folds, 5);
        assert_eq!(
            r.fold_sha256,
            fold_weights.iter().map(|w| hex(w)).collect::<Vec<_>>()
        );
        for (f, ps) in r.fold_patients.iter().enumerate() {
            assert!(ps.iter().all(|p| fold(p) == f), "fold {f}: {ps:?}");
        }
    }
    for split in ["train", "val"] {
        let copied = std::fs::read(folder.join(split).join("kinematic.safetensors")).unwrap();
        assert_eq!(copied, file);
    }
}

#[test]
fn refuses_scene_features_and_another_setting() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    generate(&data);
    let ds = data.to_str().unwrap();
    let fit = |setting: &str, name: &str, extra: &[&str]| {
        let w = d.path().join(name);
        let p = d.path().join(format!("{name}.json"));
        let mut args = vec![
            "baseline",
            "--data",
            ds,
            "--setting",
            setting,
            "--method",
            "kinematic",
            "--split",
            "val",
            "--out",
            p.to_str().unwrap(),
            "--save-weights",
            w.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        run_ok(&args);
        w
    };
    let probe = fit("kf6", "probe.safetensors", &["--scene-features"]);
    let kf3 = fit("kf3", "kf3.safetensors", &[]);
    let out = d.path().join("t");
    for (w, needle) in [(&probe, "scene features"), (&kf3, "observed keyframes")] {
        let r = run(&[
            "prepare",
            "--data",
            ds,
            "--setting",
            "kf6",
            "--split",
            "val",
            "--out",
            out.to_str().unwrap(),
            "--kinematic",
            w.to_str().unwrap(),
        ]);
        assert!(!r.status.success());
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(
            err.contains(w.file_name().unwrap().to_str().unwrap()) && err.contains(needle),
            "{err}"
        );
    }
}
