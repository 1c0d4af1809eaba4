//! What `sutureformer predict` runs on when given nothing: the model bundle compiled into
//! the binary and the default clip, a fixed synthetic trajectory rendered on demand.
//!
//! The embedded bundle is the one folder [`DEFAULT_MODEL_DIR`] names (relative to the
//! repository root); switching the default model is changing that one line (and, for a
//! bundle without kinematic guidance, dropping the `kinematic.safetensors` line below: a
//! bundle whose manifest lists a file that is not embedded fails verification, which the
//! tests check). It is the trained kf6 student `models/student-kf6` (`causal` guidance,
//! streams, kinematic guidance; models/README.md).
//! A golden bundle given with `--model` is a random-weight stand-in; [`is_stand_in`]
//! tells, and `predict` says so.

use sutureformer_bundle::{Bundle, BundleError, FILES, KINEMATIC_FILE, MANIFEST};
use sutureformer_synth::{Clip, Generator, SceneConfig};

/// The bundle folder compiled in, relative to the repository root (a macro so that
/// `include_bytes!` can use it).
macro_rules! default_model_dir {
    () => {
        "models/student-kf6"
    };
}

/// The folder of the embedded bundle, relative to the repository root.
pub const DEFAULT_MODEL_DIR: &str = default_model_dir!();

macro_rules! bundle_file {
    ($name:literal) => {
        include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../",
            default_model_dir!(),
            "/",
            $name
        ))
    };
}

static MODEL_JSON: &[u8] = bundle_file!("model.json");
static WEIGHTS: &[u8] = bundle_file!("weights.safetensors");
static ENCODER: &[u8] = bundle_file!("encoder.onnx");
static POLICY: &[u8] = bundle_file!("policy.onnx");
static KINEMATIC: &[u8] = bundle_file!("kinematic.safetensors");

/// The embedded bundle's bytes of one file (`model.json`, one of [`FILES`] or
/// [`KINEMATIC_FILE`]).
pub fn default_model_file(name: &str) -> Option<&'static [u8]> {
    match name {
        MANIFEST => Some(MODEL_JSON),
        n if n == FILES[0] => Some(WEIGHTS),
        n if n == FILES[1] => Some(ENCODER),
        n if n == FILES[2] => Some(POLICY),
        KINEMATIC_FILE => Some(KINEMATIC),
        _ => None,
    }
}

/// The embedded bundle, verified like any bundle folder (hashes, sizes, format version).
pub fn default_model() -> Result<Bundle, BundleError> {
    Bundle::verify(MODEL_JSON, |name| {
        default_model_file(name).map(<[u8]>::to_vec)
    })
}

/// Whether a bundle is a random-weight golden bundle (named `golden-…` by
/// `models/train/make_golden.py`) rather than a trained model.
pub fn is_stand_in(bundle: &Bundle) -> bool {
    bundle.manifest().name.starts_with("golden-")
}

/// Seed of the default clip's generator. No dataset a model is trained on uses it: the
/// recipe's datasets use seeds below 1000 (`synth --seed`, default 0).
pub const CLIP_SEED: u64 = 20_261_215;
/// Patient of the default clip.
pub const CLIP_PATIENT: u32 = 0;
/// Trajectory of the default clip.
pub const CLIP_TRAJECTORY: u32 = 0;

/// The default clip: trajectory [`CLIP_TRAJECTORY`] of patient [`CLIP_PATIENT`] from the
/// default scene distribution under [`CLIP_SEED`].
pub fn default_clip() -> Result<Clip, sutureformer_synth::Error> {
    Ok(Generator::new(SceneConfig::default(), CLIP_SEED)?.clip(CLIP_PATIENT, CLIP_TRAJECTORY))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sutureformer_core::observe::GuidanceMode;
    use sutureformer_core::split::Setting;

    #[test]
    fn the_embedded_bundle_verifies_and_equals_its_folder() {
        let b = default_model().unwrap();
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(DEFAULT_MODEL_DIR);
        for name in [MANIFEST, KINEMATIC_FILE].into_iter().chain(FILES) {
            assert_eq!(
                default_model_file(name).unwrap(),
                std::fs::read(dir.join(name)).unwrap().as_slice(),
                "{name}"
            );
        }
        assert_eq!(default_model_file("inputs.safetensors"), None);
        // The default is a streaming kf6 model, whatever its weights.
        assert_eq!(b.setting(), Setting::Kf6);
        assert_eq!(b.guidance(), GuidanceMode::Causal);
        b.native().unwrap();
    }

    #[test]
    fn the_default_clip_is_fixed() {
        let a = default_clip().unwrap();
        let b = default_clip().unwrap();
        assert_eq!(a.keyframes(), b.keyframes());
        assert!(a.n_frames() >= 2);
    }
}
