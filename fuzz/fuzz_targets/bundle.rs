//! The bundle loader: `sutureformer_bundle::Bundle::verify` (manifest, format version,
//! sizes and SHA-256 of every file, then the native runtime's weights reader with the
//! manifest's `delta_max`, crop, guidance mode and observation stride), in memory, and the
//! CLI's `Bundle::open` on a bundle folder written from the same input.
//!
//! Input: a mode byte, then four sections, each a `u32` length and at most 1 MiB:
//! `model.json`, `weights.safetensors`, `encoder.onnx`, `policy.onnx`. Unless bit 0 is
//! set, the target rewrites the manifest's `files` table (when the manifest is a JSON
//! object) with the true sizes and hashes, so that mutations get past the integrity check
//! into the rest of the loader. Bit 1: file number `mode >> 2 & 3` of the three is
//! missing (3: none). Bit 4: also open the bundle as a folder.
#![no_main]

use libfuzzer_sys::fuzz_target;
use serde_json::{Value, json};
use sutureformer_bundle::{Bundle, FILES, MANIFEST, sha256_hex};
use sutureformer_fuzz::{Input, scratch_dir, write_scratch};

const MAX_FILE: usize = 1 << 20;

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
                let entry = json!({"sha256": sha256_hex(bytes), "bytes": bytes.len()});
                (name.to_string(), entry)
            })
            .collect();
        m.insert("files".into(), Value::Object(table));
        manifest = serde_json::to_vec(&m).expect("a JSON object serialises");
    }
    let missing = (mode & 2 == 2).then_some(usize::from(mode >> 2 & 3));
    let verified = Bundle::verify(&manifest, |name| {
        let k = FILES.iter().position(|&f| f == name)?;
        (missing != Some(k)).then(|| files[k].to_vec())
    });
    match &verified {
        Ok(b) => {
            let m = b.manifest();
            assert!(m.delta_max.is_finite() && m.delta_max > 0.0);
            let model = b.native().expect("verify opened these weights already");
            assert_eq!(model.crop(), m.crop_size);
            assert_eq!(model.delta_max(), m.delta_max);
            assert_eq!(b.weights(), files[0]);
            let _ = (b.guidance(), b.setting(), b.guide(), b.obs_stride());
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
    if mode & 16 == 16 {
        write_scratch(&format!("bundle/{MANIFEST}"), &manifest);
        let dir = scratch_dir().join("bundle");
        for (k, (name, bytes)) in FILES.iter().zip(&files).enumerate() {
            if missing == Some(k) {
                let _ = std::fs::remove_file(dir.join(name));
            } else {
                write_scratch(&format!("bundle/{name}"), bytes);
            }
        }
        let opened = sutureformer_eval::bundle::Bundle::open(&dir);
        assert_eq!(opened.is_ok(), verified.is_ok(), "{opened:?}");
        if let Err(e) = opened {
            let _ = e.to_string();
        }
    }
});
