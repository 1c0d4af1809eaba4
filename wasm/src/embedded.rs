//! The model compiled into the `.wasm`: the bundle a page gets from
//! `Predictor.embedded()` without fetching anything.
//!
//! It is the trained kf6 student `models/student-kf6` (`causal` guidance, so it streams;
//! kinematic guidance, so it carries `kinematic.safetensors`; see models/README.md).
//! Switching to another bundle is the one path in [`embedded_dir!`] (and, for a bundle
//! without kinematic guidance, dropping [`KINEMATIC`]: verification refuses a manifest
//! listing a file that is not embedded).

use sutureformer_bundle::{Bundle, FILES, KINEMATIC_FILE};

use crate::Error;

/// The folder (relative to this file) of the embedded bundle: the one constant to change
/// to embed another bundle.
macro_rules! embedded_dir {
    () => {
        "../../models/student-kf6"
    };
}

/// The embedded bundle's folder, relative to the repository root.
pub const EMBEDDED_DIR: &str = match embedded_dir!().as_bytes() {
    [b'.', b'.', b'/', b'.', b'.', b'/', rest @ ..] => match core::str::from_utf8(rest) {
        Ok(s) => s,
        Err(_) => embedded_dir!(),
    },
    _ => embedded_dir!(),
};

/// `model.json` of the embedded bundle.
pub const MANIFEST: &[u8] = include_bytes!(concat!(embedded_dir!(), "/model.json"));

/// The other files of the embedded bundle, in [`FILES`] order.
pub const CONTENTS: [&[u8]; 3] = [
    include_bytes!(concat!(embedded_dir!(), "/weights.safetensors")),
    include_bytes!(concat!(embedded_dir!(), "/encoder.onnx")),
    include_bytes!(concat!(embedded_dir!(), "/policy.onnx")),
];

/// `kinematic.safetensors` of the embedded bundle (its guidance source).
pub const KINEMATIC: &[u8] = include_bytes!(concat!(embedded_dir!(), "/kinematic.safetensors"));

/// The embedded bundle, verified exactly as a bundle from bytes is.
pub fn bundle() -> Result<Bundle, Error> {
    Ok(Bundle::verify(MANIFEST, |name| {
        if name == KINEMATIC_FILE {
            return Some(KINEMATIC.to_vec());
        }
        FILES
            .iter()
            .position(|&f| f == name)
            .map(|i| CONTENTS[i].to_vec())
    })?)
}
