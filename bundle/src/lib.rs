//! Model bundles (data-format.md §3): `model.json`, `weights.safetensors`,
//! `encoder.onnx`, `policy.onnx`, and for a model guided by a fitted kinematic predictor
//! (`"extrapolator": "kinematic"`, format version 2) its weights `kinematic.safetensors`.
//!
//! [`Bundle::verify`] takes the manifest's bytes and the other files' bytes (from a
//! folder, an HTTP response or `include_bytes!`: this crate does no I/O, so the CLI and
//! the wasm layer verify bundles with the same code) and checks the manifest's format
//! version, the size and SHA-256 of every file it lists, and the values the runtime
//! relies on; any mismatch is refused with the file named.
//!
//! ```no_run
//! use sutureformer_bundle::{Bundle, FILES};
//! let dir = std::path::Path::new("tests/golden/student-causal");
//! let manifest = std::fs::read(dir.join("model.json"))?;
//! let bundle = Bundle::verify(&manifest, |name| std::fs::read(dir.join(name)).ok())?;
//! let model = bundle.native()?;
//! assert_eq!(model.guidance(), bundle.guidance());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::BTreeMap;

use serde::Deserialize;
use sha2::{Digest, Sha256};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::guide::{Guide, KINEMATIC};
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::model::Model;
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::split::Setting;

/// The newest manifest format version this build reads: 2 adds kinematic guidance
/// (`kinematic.safetensors`); version 1 bundles (extrapolator guidance only) still open.
pub const FORMAT_VERSION: u32 = 2;

/// The oldest manifest format version this build reads.
pub const MIN_FORMAT_VERSION: u32 = 1;

/// The kinematic predictor's weights in a bundle guided by it (format version 2).
pub const KINEMATIC_FILE: &str = "kinematic.safetensors";

/// The manifest's file name.
pub const MANIFEST: &str = "model.json";

/// The files every bundle holds besides `model.json`, in the order [`Bundle`] keeps them.
pub const FILES: [&str; 3] = ["weights.safetensors", "encoder.onnx", "policy.onnx"];

/// A bundle that cannot be used, naming the file and what is wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BundleError {
    /// `model.json` is not a valid manifest.
    #[error("{MANIFEST}: {message}")]
    Manifest {
        /// What is wrong.
        message: String,
    },
    /// A file the manifest lists is not there.
    #[error("{file}: missing (the bundle is incomplete)")]
    Missing {
        /// The file.
        file: &'static str,
    },
    /// A file does not match the manifest's hash or size.
    #[error("{file}: {message} (the bundle was modified or is incomplete)")]
    Integrity {
        /// The file.
        file: &'static str,
        /// What differs.
        message: String,
    },
    /// The native runtime rejected the weights (or they contradict the manifest).
    #[error("{}: {source}", FILES[0])]
    Weights {
        /// The core's error.
        #[source]
        source: sutureformer_core::Error,
    },
    /// The kinematic predictor's weights are invalid or do not fit the model.
    #[error("{KINEMATIC_FILE}: {message}")]
    Kinematic {
        /// What is wrong.
        message: String,
    },
}

#[derive(Debug, Clone, Deserialize)]
struct FileEntry {
    sha256: String,
    bytes: u64,
}

fn one() -> usize {
    1
}

/// The parts of `model.json` the runtime needs (the rest is kept as JSON).
#[derive(Debug, Clone, Deserialize)]
pub struct Manifest {
    /// Manifest format version.
    pub format_version: u32,
    /// The model's name.
    pub name: String,
    /// Crop size `S`.
    pub crop_size: usize,
    /// Guidance mode it was trained with (`window` or `causal`).
    pub guidance_mode: String,
    /// Observation stride (data-format.md §4); absent means 1.
    #[serde(default = "one")]
    pub obs_stride: usize,
    /// Magnitude scale `δ_max`.
    pub delta_max: f32,
    /// Setting it was trained for (`kf6` or `kf3`).
    pub setting: String,
    /// Test-time extrapolator.
    pub extrapolator: String,
    files: BTreeMap<String, FileEntry>,
    /// Everything else (architecture, training, evaluation, …).
    #[serde(flatten)]
    pub rest: BTreeMap<String, serde_json::Value>,
}

impl Manifest {
    /// Parses and checks `model.json` alone: the format version, guidance mode, setting,
    /// extrapolator (`kinematic` needs format 2 and `kinematic.safetensors` listed; any
    /// other extrapolator must not list it), a positive `delta_max`, and an entry in
    /// `files` for each of [`FILES`]. [`Bundle::verify`] does this first, then checks the
    /// files against it.
    pub fn parse(bytes: &[u8]) -> Result<Self, BundleError> {
        let bad = |message: String| BundleError::Manifest { message };
        let manifest: Manifest = serde_json::from_slice(bytes).map_err(|e| bad(e.to_string()))?;
        if !(MIN_FORMAT_VERSION..=FORMAT_VERSION).contains(&manifest.format_version) {
            return Err(bad(format!(
                "format version {} (this build reads {MIN_FORMAT_VERSION} to {FORMAT_VERSION})",
                manifest.format_version
            )));
        }
        let parse_err = |e: sutureformer_core::Error| bad(e.to_string());
        manifest
            .guidance_mode
            .parse::<GuidanceMode>()
            .map_err(parse_err)?;
        manifest.setting.parse::<Setting>().map_err(parse_err)?;
        let kinematic = manifest.extrapolator == KINEMATIC;
        if kinematic {
            if manifest.format_version < 2 {
                return Err(bad(format!(
                    "extrapolator {KINEMATIC} needs format version 2, the manifest says {}",
                    manifest.format_version
                )));
            }
        } else {
            manifest
                .extrapolator
                .parse::<Extrapolator>()
                .map_err(parse_err)?;
        }
        let listed = manifest.files.contains_key(KINEMATIC_FILE);
        if listed != kinematic {
            return Err(bad(if listed {
                format!(
                    "files lists {KINEMATIC_FILE} but the extrapolator is {}",
                    manifest.extrapolator
                )
            } else {
                format!("files lists no {KINEMATIC_FILE} (the extrapolator is {KINEMATIC})")
            }));
        }
        if !(manifest.delta_max.is_finite() && manifest.delta_max > 0.0) {
            return Err(bad(format!(
                "delta_max {} must be positive",
                manifest.delta_max
            )));
        }
        if let Some(name) = FILES.iter().find(|n| !manifest.files.contains_key(**n)) {
            return Err(bad(format!("files lists no {name}")));
        }
        Ok(manifest)
    }

    /// The size and SHA-256 (lowercase hex) the manifest lists for `file`.
    pub fn file(&self, file: &str) -> Option<(u64, &str)> {
        self.files.get(file).map(|e| (e.bytes, e.sha256.as_str()))
    }
}

/// A verified bundle with its files in memory.
#[derive(Debug, Clone)]
pub struct Bundle {
    manifest: Manifest,
    guidance: GuidanceMode,
    setting: Setting,
    /// `None`: kinematic guidance from `kinematic`.
    extrapolator: Option<Extrapolator>,
    weights: Vec<u8>,
    encoder: Vec<u8>,
    policy: Vec<u8>,
    kinematic: Option<Vec<u8>>,
}

/// The lowercase hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl Bundle {
    /// Verifies a bundle from its manifest bytes and a source of the other files'
    /// bytes (`file(name)` for each of [`FILES`]; `None` when it is missing). The
    /// weights are also opened by the native runtime, so a bundle whose weights the
    /// runtime rejects, or whose weights' metadata contradicts the manifest, is refused
    /// here.
    pub fn verify(
        manifest: &[u8],
        mut file: impl FnMut(&'static str) -> Option<Vec<u8>>,
    ) -> Result<Self, BundleError> {
        let bad = |message: String| BundleError::Manifest { message };
        let manifest = Manifest::parse(manifest)?;
        let parse_err = |e: sutureformer_core::Error| bad(e.to_string());
        let guidance = manifest.guidance_mode.parse().map_err(parse_err)?;
        let setting = manifest.setting.parse().map_err(parse_err)?;
        let extrapolator = if manifest.extrapolator == KINEMATIC {
            None
        } else {
            Some(manifest.extrapolator.parse().map_err(parse_err)?)
        };
        let listed = manifest.files.contains_key(KINEMATIC_FILE);
        let mut contents = Vec::with_capacity(FILES.len() + 1);
        let names = FILES.iter().chain(listed.then_some(&KINEMATIC_FILE));
        for &name in names {
            let entry = manifest
                .files
                .get(name)
                .ok_or_else(|| bad(format!("files lists no {name}")))?;
            let bytes = file(name).ok_or(BundleError::Missing { file: name })?;
            let integrity = |message: String| BundleError::Integrity {
                file: name,
                message,
            };
            if bytes.len() as u64 != entry.bytes {
                return Err(integrity(format!(
                    "{} bytes, the manifest says {}",
                    bytes.len(),
                    entry.bytes
                )));
            }
            let digest = sha256_hex(&bytes);
            if !digest.eq_ignore_ascii_case(&entry.sha256) {
                return Err(integrity(format!(
                    "SHA-256 {digest}, the manifest says {}",
                    entry.sha256
                )));
            }
            contents.push(bytes);
        }
        let kinematic = listed.then(|| contents.pop()).flatten();
        let [weights, encoder, policy]: [Vec<u8>; 3] = contents
            .try_into()
            .map_err(|_| bad("internal: file count".into()))?;
        let bundle = Self {
            manifest,
            guidance,
            setting,
            extrapolator,
            weights,
            encoder,
            policy,
            kinematic,
        };
        bundle.native()?;
        bundle.guide()?;
        Ok(bundle)
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The guidance mode the model must be fed.
    pub fn guidance(&self) -> GuidanceMode {
        self.guidance
    }

    /// The setting it was trained for.
    pub fn setting(&self) -> Setting {
        self.setting
    }

    /// The name of its guidance source: the manifest's `extrapolator` (an extrapolator
    /// or `kinematic`).
    pub fn guide_name(&self) -> &str {
        &self.manifest.extrapolator
    }

    /// Its test-time guidance: the extrapolator the manifest names, or the kinematic
    /// predictor of `kinematic.safetensors` (borrowed zero-copy), which must be path-only
    /// (no scene values: a deployed model has none) and of the bundle's setting.
    pub fn guide(&self) -> Result<Guide<'_>, BundleError> {
        if let Some(e) = self.extrapolator {
            return Ok(Guide::Extrapolator(e));
        }
        let bad = |message: String| BundleError::Kinematic { message };
        let bytes = self
            .kinematic
            .as_deref()
            .ok_or_else(|| bad("missing".to_string()))?;
        let k = Kinematic::from_safetensors(bytes).map_err(|e| bad(e.to_string()))?;
        let layout = k.layout();
        if layout.scene() != 0 {
            return Err(bad(format!(
                "the predictor reads {} scene values; guidance must come from the path alone",
                layout.scene()
            )));
        }
        if layout.keyframes() != self.setting.observed_keyframes() {
            return Err(bad(format!(
                "fitted for {} observed keyframes, the bundle's setting {} has {}",
                layout.keyframes(),
                self.setting,
                self.setting.observed_keyframes()
            )));
        }
        Ok(Guide::Kinematic(k))
    }

    /// `kinematic.safetensors`, in a bundle guided by it.
    pub fn kinematic_weights(&self) -> Option<&[u8]> {
        self.kinematic.as_deref()
    }

    /// The observation stride (data-format.md §4).
    pub fn obs_stride(&self) -> usize {
        self.manifest.obs_stride
    }

    /// `weights.safetensors`.
    pub fn weights(&self) -> &[u8] {
        &self.weights
    }

    /// `encoder.onnx`.
    pub fn encoder_onnx(&self) -> &[u8] {
        &self.encoder
    }

    /// `policy.onnx`.
    pub fn policy_onnx(&self) -> &[u8] {
        &self.policy
    }

    /// The native model, borrowing the weights zero-copy, with the manifest's `δ_max`,
    /// crop, guidance mode and observation stride (which the weights' metadata, where it
    /// states them, must not contradict).
    pub fn native(&self) -> Result<Model<'_>, BundleError> {
        let m = &self.manifest;
        Model::from_safetensors(&self.weights, m.delta_max)
            .and_then(|model| model.with_crop(m.crop_size))
            .and_then(|model| model.with_guidance(self.guidance))
            .and_then(|model| model.with_obs_stride(m.obs_stride))
            .map_err(|source| BundleError::Weights { source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    fn golden(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/golden")
            .join(name)
    }

    /// `model.json` and the bundle files of a golden folder (`kinematic.safetensors` too
    /// where the folder has one).
    fn files(dir: &Path) -> (Vec<u8>, BTreeMap<&'static str, Vec<u8>>) {
        let manifest = std::fs::read(dir.join(MANIFEST)).unwrap();
        let files = FILES
            .iter()
            .chain(dir.join(KINEMATIC_FILE).exists().then_some(&KINEMATIC_FILE))
            .map(|&f| (f, std::fs::read(dir.join(f)).unwrap()))
            .collect();
        (manifest, files)
    }

    #[test]
    fn verifies_golden_bundles_and_reads_their_manifest() {
        let (manifest, files) = files(&golden("student-causal"));
        let b = Bundle::verify(&manifest, |f| files.get(f).cloned()).unwrap();
        assert_eq!(b.guidance(), GuidanceMode::Causal);
        assert_eq!(b.setting(), Setting::Kf3);
        assert!(matches!(
            b.guide().unwrap(),
            Guide::Extrapolator(Extrapolator::Quadratic)
        ));
        assert_eq!(b.manifest().delta_max, 0.07);
        let model = b.native().unwrap();
        assert_eq!(model.delta_max(), 0.07);
        assert_eq!(model.guidance(), GuidanceMode::Causal);
        assert_eq!(model.obs_stride(), b.obs_stride());
    }

    #[test]
    fn manifests_are_checked_alone() {
        let (manifest, _) = files(&golden("student-causal-kinematic"));
        let m = Manifest::parse(&manifest).unwrap();
        assert_eq!(m.extrapolator, KINEMATIC);
        let (bytes, sha) = m.file(KINEMATIC_FILE).unwrap();
        assert!(bytes > 0 && sha.len() == 64);
        let text = String::from_utf8(manifest).unwrap();
        let refused = |edited: String, what: &str| {
            let e = Manifest::parse(edited.as_bytes()).unwrap_err().to_string();
            assert!(e.contains(what), "{e} (expected {what})");
        };
        refused(
            text.replacen("\"format_version\": 2", "\"format_version\": 1", 1),
            "needs format version 2",
        );
        refused(
            text.replacen("\"format_version\": 2", "\"format_version\": 9", 1),
            "format version 9",
        );
        refused(
            text.replacen("\"policy.onnx\": {", "\"policy.old\": {", 1),
            "files lists no policy.onnx",
        );
        refused(
            text.replacen("\"setting\": \"kf6\"", "\"setting\": \"kf9\"", 1),
            "unknown setting",
        );
        refused(text.replacen("{", "[", 1), "expected");
    }

    #[test]
    fn tampered_bundles_are_refused() {
        let (manifest, files) = files(&golden("student-window"));
        assert!(Bundle::verify(&manifest, |f| files.get(f).cloned()).is_ok());
        let mut bytes = files["weights.safetensors"].clone();
        let n = bytes.len();
        bytes[n - 1] ^= 1;
        let with = |w: Vec<u8>| {
            let mut f = files.clone();
            f.insert("weights.safetensors", w);
            f
        };
        let tampered = with(bytes.clone());
        let e = Bundle::verify(&manifest, |f| tampered.get(f).cloned())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("weights.safetensors") && e.contains("SHA-256"),
            "{e}"
        );
        let short = with(bytes[..n - 4].to_vec());
        let e = Bundle::verify(&manifest, |f| short.get(f).cloned())
            .unwrap_err()
            .to_string();
        assert!(e.contains("bytes, the manifest says"), "{e}");
        let e = Bundle::verify(&manifest, |f| {
            (f != "policy.onnx").then(|| files[f].clone())
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("policy.onnx: missing"), "{e}");
        let text = String::from_utf8(manifest.clone())
            .unwrap()
            .replace("\"format_version\": 1", "\"format_version\": 3");
        let e = Bundle::verify(text.as_bytes(), |f| files.get(f).cloned())
            .unwrap_err()
            .to_string();
        assert!(e.contains("format version 3"), "{e}");
        // A manifest contradicting the weights' metadata (guidance mode) is refused.
        let text = String::from_utf8(manifest).unwrap().replace(
            "\"guidance_mode\": \"window\"",
            "\"guidance_mode\": \"causal\"",
        );
        let result = Bundle::verify(text.as_bytes(), |f| files.get(f).cloned());
        assert!(
            matches!(result, Err(BundleError::Weights { .. })),
            "{result:?}"
        );
    }

    #[test]
    fn kinematic_bundles_verify_and_carry_their_predictor() {
        let (plain_manifest, plain) = files(&golden("student-causal"));
        let (manifest, files) = files(&golden("student-causal-kinematic"));
        let b = Bundle::verify(&manifest, |f| files.get(f).cloned()).unwrap();
        assert_eq!(b.manifest().format_version, 2);
        assert_eq!((b.setting(), b.guide_name()), (Setting::Kf6, KINEMATIC));
        assert_eq!(b.kinematic_weights(), Some(&files[KINEMATIC_FILE][..]));
        let Guide::Kinematic(k) = b.guide().unwrap() else {
            panic!("not kinematic guidance");
        };
        assert_eq!((k.layout().keyframes(), k.layout().scene()), (6, 0));
        assert_eq!(b.native().unwrap().delta_max(), 0.05);
        // Extrapolator bundles carry no predictor.
        let p = Bundle::verify(&plain_manifest, |f| plain.get(f).cloned()).unwrap();
        assert!(p.kinematic_weights().is_none());
    }

    #[test]
    fn tampered_kinematic_bundles_are_refused() {
        let (manifest, files) = files(&golden("student-causal-kinematic"));
        let text = String::from_utf8(manifest.clone()).unwrap();
        // One byte of kinematic.safetensors changed: refused, naming the file.
        let mut tampered = files.clone();
        let bytes = tampered.get_mut(KINEMATIC_FILE).unwrap();
        let n = bytes.len();
        bytes[n - 1] ^= 1;
        let e = Bundle::verify(&manifest, |f| tampered.get(f).cloned()).unwrap_err();
        assert!(
            matches!(
                e,
                BundleError::Integrity {
                    file: KINEMATIC_FILE,
                    ..
                }
            ),
            "{e}"
        );
        assert!(
            e.to_string().starts_with("kinematic.safetensors: SHA-256"),
            "{e}"
        );
        // The file listed but absent.
        let e = Bundle::verify(&manifest, |f| {
            (f != KINEMATIC_FILE).then(|| files[f].clone())
        })
        .unwrap_err();
        assert!(
            e.to_string().contains("kinematic.safetensors: missing"),
            "{e}"
        );
        // A version 2 manifest guided by kinematic that does not list the file.
        let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        doc["files"].as_object_mut().unwrap().remove(KINEMATIC_FILE);
        let unlisted = serde_json::to_vec(&doc).unwrap();
        let e = Bundle::verify(&unlisted, |f| files.get(f).cloned()).unwrap_err();
        assert!(matches!(e, BundleError::Manifest { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("files lists no kinematic.safetensors"),
            "{e}"
        );
        // A version 1 manifest guided by kinematic.
        let v1 = text.replace("\"format_version\": 2", "\"format_version\": 1");
        assert_ne!(v1, text);
        let e = Bundle::verify(v1.as_bytes(), |f| files.get(f).cloned()).unwrap_err();
        assert!(e.to_string().contains("needs format version 2"), "{e}");
        // An extrapolator manifest that lists a kinematic file.
        let quadratic = text.replace(
            "\"extrapolator\": \"kinematic\"",
            "\"extrapolator\": \"quadratic\"",
        );
        let e = Bundle::verify(quadratic.as_bytes(), |f| files.get(f).cloned()).unwrap_err();
        assert!(
            e.to_string().contains("but the extrapolator is quadratic"),
            "{e}"
        );
        // A predictor for another setting (kf3: 3 keyframe slots) than its 6 slots.
        let kf3 = text.replace("\"setting\": \"kf6\"", "\"setting\": \"kf3\"");
        let e = Bundle::verify(kf3.as_bytes(), |f| files.get(f).cloned()).unwrap_err();
        assert!(
            matches!(e, BundleError::Kinematic { .. }) && e.to_string().contains("fitted for 6"),
            "{e}"
        );
    }
}
