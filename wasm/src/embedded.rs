//! The model compiled into the `.wasm`: the bundle a page gets from
//! `Predictor.embedded()` without fetching anything.
//!
//! Until the trained student lands (models/), this is the golden random-weight causal
//! student of `tests/golden/` — real weights of the right architecture through the real
//! verification and runtime, but its predictions mean nothing. Switching to the trained
//! student is the one path in [`embedded_dir!`].

use sutureformer_bundle::{Bundle, FILES};

use crate::Error;

/// The folder (relative to this file) of the embedded bundle: the one constant to change
/// when the trained student is committed (e.g. `"../../models/student"`).
macro_rules! embedded_dir {
    () => {
        "../../tests/golden/student-causal"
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

/// The embedded bundle, verified exactly as a bundle from bytes is.
pub fn bundle() -> Result<Bundle, Error> {
    Ok(Bundle::verify(MANIFEST, |name| {
        FILES
            .iter()
            .position(|&f| f == name)
            .map(|i| CONTENTS[i].to_vec())
    })?)
}
