//! The bundle loader (`Bundle::open`: manifest, format version, sizes and SHA-256 of every
//! file; then `Bundle::native`, core's weights reader with the manifest's `delta_max` and
//! crop size) on a bundle folder written from the input.
//!
//! Input: a mode byte, then four sections, each a `u32` length and at most 1 MiB:
//! `model.json`, `weights.safetensors`, `encoder.onnx`, `policy.onnx`. Unless bit 0 is
//! set, the target rewrites the manifest's `files` table (when the manifest is a JSON
//! object) with the true sizes and hashes, so that mutations get past the integrity check
//! into the rest of the loader. Bit 1: leave file number `mode >> 2 & 3` out.
#![no_main]

use libfuzzer_sys::fuzz_target;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};
use sutureformer::bundle::Bundle;
use sutureformer_bundle::FILES;
use sutureformer_fuzz::{Input, scratch_dir, write_scratch};

const MAX_FILE: usize = 1 << 20;

fn hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fuzz_target!(|data: &[u8]| {
    let mut r = Input::new(data);
    let mode = r.u8();
    let mut manifest = r.section(MAX_FILE).to_vec();
    let files = [
        r.section(MAX_FILE),
        r.section(MAX_FILE),
        r.section(MAX_FILE),
    ];
    if mode & 1 == 0
        && let Ok(Value::Object(mut m)) = serde_json::from_slice::<Value>(&manifest)
    {
        let table: serde_json::Map<String, Value> = FILES
            .iter()
            .zip(&files)
            .map(|(name, bytes)| {
                let entry = json!({"sha256": hex(bytes), "bytes": bytes.len()});
                (name.to_string(), entry)
            })
            .collect();
        m.insert("files".into(), Value::Object(table));
        manifest = serde_json::to_vec(&m).expect("a JSON object serialises");
    }
    let dir = scratch_dir().join("bundle");
    write_scratch("bundle/model.json", &manifest);
    let missing = (mode & 2 == 2).then_some(usize::from(mode >> 2 & 3));
    for (k, (name, bytes)) in FILES.iter().zip(&files).enumerate() {
        if missing == Some(k + 1) {
            let _ = std::fs::remove_file(dir.join(name));
        } else {
            write_scratch(&format!("bundle/{name}"), bytes);
        }
    }
    if missing == Some(0) {
        std::fs::remove_file(dir.join("model.json")).expect("removing model.json");
    }
    let bundle = match Bundle::open(&dir) {
        Ok(b) => b,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let _ = (bundle.guidance(), bundle.setting(), bundle.extrapolator());
    let m = bundle.manifest();
    assert!(m.delta_max.is_finite() && m.delta_max > 0.0);
    match bundle.native() {
        Ok(model) => {
            assert_eq!(model.crop(), m.crop_size);
            assert_eq!(model.delta_max(), m.delta_max);
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
