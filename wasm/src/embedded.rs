//! The model compiled into the `.wasm`: the bundle a page gets from
//! `Predictor.embedded()` without fetching anything — `sutureformer-assets`' default
//! model, the one `sutureformer predict` embeds (switching it is one line there).

use sutureformer_bundle::Bundle;

use crate::Error;

/// The embedded bundle's folder, relative to the repository root.
pub const EMBEDDED_DIR: &str = sutureformer_assets::DEFAULT_MODEL_DIR;

/// The embedded bundle, verified exactly as a bundle from bytes is.
pub fn bundle() -> Result<Bundle, Error> {
    Ok(sutureformer_assets::default_model()?)
}
