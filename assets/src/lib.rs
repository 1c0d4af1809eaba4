//! The assets every front end embeds, each defined once: the default model bundle's
//! bytes (what `sutureformer predict` and the page's `Predictor.embedded()` run with no
//! model given), the default clip's identity (one seed, patient and trajectory: the same
//! pixels in the CLI and the browser), and the path palette (observed yellow, ground
//! truth green, prediction red, a baseline blue — the paper's colours).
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

/// Seed of the default clip's generator (the CLI and the page both play it). No dataset a model is trained on uses it: the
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

/// One path of a figure or a canvas; its colour follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PathKind {
    /// The observed tip points (yellow).
    Observed,
    /// The ground truth (green).
    Truth,
    /// The model's prediction (red).
    Prediction,
    /// A non-learned baseline (blue).
    Baseline,
}

impl PathKind {
    /// Every kind, in drawing order (later ones on top).
    pub const ALL: [PathKind; 4] = [
        PathKind::Truth,
        PathKind::Baseline,
        PathKind::Observed,
        PathKind::Prediction,
    ];

    /// Its name: `observed`, `truth`, `prediction` or `baseline`.
    pub const fn name(self) -> &'static str {
        match self {
            PathKind::Observed => "observed",
            PathKind::Truth => "truth",
            PathKind::Prediction => "prediction",
            PathKind::Baseline => "baseline",
        }
    }

    /// The kind of that [`name`](Self::name).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Its RGB colour.
    pub const fn rgb(self) -> [u8; 3] {
        match self {
            PathKind::Observed => [255, 221, 0],
            PathKind::Truth => [40, 220, 60],
            PathKind::Prediction => [235, 40, 40],
            PathKind::Baseline => [40, 120, 255],
        }
    }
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

    const PINNED_FRAMES: u32 = 114;
    const PINNED_KEYFRAMES: &[(u32, f64, f64)] = &[
        (0, 694.0, 671.0),
        (14, 642.0, 594.0),
        (27, 573.0, 563.0),
        (50, 604.0, 538.0),
        (55, 619.0, 503.0),
        (60, 624.0, 453.0),
        (67, 603.0, 382.0),
        (99, 619.0, 320.0),
        (113, 657.0, 297.0),
    ];
    /// FNV-1a 64 over the RGB bytes of frames 0 and 113.
    const PINNED_HASH: &str = "edbc9575c38bcbbb";

    /// The default clip is pinned: its frame count, its keyframes and a hash of two of
    /// its rendered frames (the first and the last) are committed values, so a change to
    /// the generator, the seed or the clip's identity fails here, not silently in the
    /// CLI and the page alike. Regenerate with
    /// `cargo test -p sutureformer-assets -- --nocapture the_default_clip_is_pinned`.
    #[test]
    fn the_default_clip_is_pinned() {
        let clip = default_clip().unwrap();
        let keys: Vec<(u32, f64, f64)> = clip
            .keyframes()
            .iter()
            .map(|k| (k.frame, k.x, k.y))
            .collect();
        let [w, h] = clip.frame_size();
        let mut rgb = vec![0u8; w as usize * h as usize * 3];
        let mut hash = 0xcbf2_9ce4_8422_2325_u64;
        for f in [0, clip.n_frames() - 1] {
            clip.render(f, &mut rgb).unwrap();
            for &b in &rgb {
                hash = (hash ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        println!(
            "n_frames {} keyframes {keys:?} frames hash {hash:016x}",
            clip.n_frames()
        );
        assert_eq!(clip.n_frames(), PINNED_FRAMES);
        assert_eq!(keys, PINNED_KEYFRAMES);
        assert_eq!(format!("{hash:016x}"), PINNED_HASH);
    }

    #[test]
    fn palette_names_round_trip() {
        for k in PathKind::ALL {
            assert_eq!(PathKind::from_name(k.name()), Some(k));
        }
        assert_eq!(PathKind::from_name("Observed"), None);
        // The four colours differ.
        let mut c: Vec<[u8; 3]> = PathKind::ALL.iter().map(|k| k.rgb()).collect();
        c.dedup();
        assert_eq!(c.len(), 4);
    }
}
