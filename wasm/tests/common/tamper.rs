//! Tamper refusal through the JS API (`Predictor.fromBundle`), for the Node and the
//! browser test files: a golden bundle with one flipped byte in any file its manifest
//! lists is refused with an exception naming that file and its hash.

use wasm_bindgen::{JsCast, JsValue};

use sutureformer_wasm::api::Predictor;

/// `model.json` and the files of a golden bundle, `kinematic.safetensors` last when the
/// bundle has one.
struct Golden {
    name: &'static str,
    manifest: &'static [u8],
    files: &'static [(&'static str, &'static [u8])],
}

macro_rules! golden {
    ($dir:literal, [$($file:literal),*]) => {
        Golden {
            name: $dir,
            manifest: include_bytes!(concat!("../../../tests/golden/", $dir, "/model.json")),
            files: &[$(($file, include_bytes!(concat!("../../../tests/golden/", $dir, "/", $file)))),*],
        }
    };
}

fn goldens() -> [Golden; 2] {
    [
        golden!(
            "student-causal",
            ["weights.safetensors", "encoder.onnx", "policy.onnx"]
        ),
        golden!(
            "student-causal-kinematic",
            [
                "weights.safetensors",
                "encoder.onnx",
                "policy.onnx",
                "kinematic.safetensors"
            ]
        ),
    ]
}

fn message(e: JsValue) -> String {
    e.dyn_into::<js_sys::Error>()
        .map(|e| String::from(e.message()))
        .unwrap_or_default()
}

fn from_bundle(g: &Golden, files: &[Vec<u8>]) -> Result<Predictor, String> {
    Predictor::from_bundle(
        g.manifest,
        &files[0],
        &files[1],
        &files[2],
        files.get(3).cloned(),
    )
    .map_err(|e| message(JsValue::from(e)))
}

/// Every golden bundle loads intact, and with one byte flipped in any of its files is
/// refused, naming the file.
pub fn every_flipped_byte_is_refused_naming_the_file() {
    for g in goldens() {
        let intact: Vec<Vec<u8>> = g.files.iter().map(|(_, b)| b.to_vec()).collect();
        assert!(
            from_bundle(&g, &intact).is_ok(),
            "{}: intact bundle refused",
            g.name
        );
        for (i, (file, _)) in g.files.iter().enumerate() {
            let mut files = intact.clone();
            let at = files[i].len() / 2;
            files[i][at] ^= 0x01;
            let e = from_bundle(&g, &files).err().unwrap_or_default();
            assert!(
                e.contains(&format!("{file}: SHA-256")),
                "{}: a flipped byte in {file} gave {e:?}",
                g.name
            );
        }
    }
    // A kinematic-guided bundle without its kinematic file is refused, naming it.
    let g = &goldens()[1];
    let three: Vec<Vec<u8>> = g.files[..3].iter().map(|(_, b)| b.to_vec()).collect();
    let e = from_bundle(g, &three).err().unwrap_or_default();
    assert!(e.contains("kinematic.safetensors"), "{e:?}");
}
