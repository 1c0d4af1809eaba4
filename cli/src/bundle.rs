//! Model bundles (data-format.md §3): `model.json`, `weights.safetensors`,
//! `encoder.onnx`, `policy.onnx`. Opening a bundle checks the manifest's format version
//! and the size and SHA-256 of every file it lists, and refuses any mismatch.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use sha2::{Digest, Sha256};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::model::Model;
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::split::Setting;
#[cfg(feature = "onnx")]
use sutureformer_onnx::{OnnxBackend, OnnxError};

/// The manifest format version this build reads.
pub const FORMAT_VERSION: u32 = 1;

/// The files every bundle holds besides `model.json`.
pub const FILES: [&str; 3] = ["weights.safetensors", "encoder.onnx", "policy.onnx"];

/// A bundle that cannot be used, naming the file and what is wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BundleError {
    /// A file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// `model.json` is not a valid manifest.
    #[error("{}: {message}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file does not match the manifest's hash or size.
    #[error("{}: {message} (the bundle was modified or is incomplete)", path.display())]
    Integrity {
        /// The file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// The native runtime rejected the weights.
    #[error("{}: {source}", path.display())]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// The core's error.
        #[source]
        source: sutureformer_core::Error,
    },
    /// tract could not load the graphs.
    #[cfg(feature = "onnx")]
    #[error(transparent)]
    Onnx(#[from] OnnxError),
}

#[derive(Debug, Clone, Deserialize)]
struct FileEntry {
    sha256: String,
    bytes: u64,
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

/// An opened, verified bundle with its files in memory.
#[derive(Debug, Clone)]
pub struct Bundle {
    dir: PathBuf,
    manifest: Manifest,
    guidance: GuidanceMode,
    setting: Setting,
    extrapolator: Extrapolator,
    weights: Vec<u8>,
    // Verified even without the `onnx` feature, which is the only reader.
    #[cfg_attr(not(feature = "onnx"), allow(dead_code))]
    encoder: Vec<u8>,
    #[cfg_attr(not(feature = "onnx"), allow(dead_code))]
    policy: Vec<u8>,
}

fn read(path: &Path) -> Result<Vec<u8>, BundleError> {
    std::fs::read(path).map_err(|source| BundleError::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl Bundle {
    /// Opens and verifies the bundle in `dir`.
    pub fn open(dir: &Path) -> Result<Self, BundleError> {
        let manifest_path = dir.join("model.json");
        let bad = |message: String| BundleError::Manifest {
            path: manifest_path.clone(),
            message,
        };
        let manifest: Manifest =
            serde_json::from_slice(&read(&manifest_path)?).map_err(|e| bad(e.to_string()))?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(bad(format!(
                "format version {} (this build reads {FORMAT_VERSION})",
                manifest.format_version
            )));
        }
        let guidance = manifest
            .guidance_mode
            .parse()
            .map_err(|e: sutureformer_core::Error| bad(e.to_string()))?;
        let setting = manifest
            .setting
            .parse()
            .map_err(|e: sutureformer_core::Error| bad(e.to_string()))?;
        let extrapolator = manifest
            .extrapolator
            .parse()
            .map_err(|e: sutureformer_core::Error| bad(e.to_string()))?;
        if !(manifest.delta_max.is_finite() && manifest.delta_max > 0.0) {
            return Err(bad(format!(
                "delta_max {} must be positive",
                manifest.delta_max
            )));
        }
        let mut contents = Vec::with_capacity(FILES.len());
        for name in FILES {
            let entry = manifest
                .files
                .get(name)
                .ok_or_else(|| bad(format!("files lists no {name}")))?;
            let path = dir.join(name);
            let bytes = read(&path)?;
            let integrity = |message: String| BundleError::Integrity {
                path: path.clone(),
                message,
            };
            if bytes.len() as u64 != entry.bytes {
                return Err(integrity(format!(
                    "{} bytes, the manifest says {}",
                    bytes.len(),
                    entry.bytes
                )));
            }
            let digest: String = Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            if !digest.eq_ignore_ascii_case(&entry.sha256) {
                return Err(integrity(format!(
                    "SHA-256 {digest}, the manifest says {}",
                    entry.sha256
                )));
            }
            contents.push(bytes);
        }
        let policy = contents.pop().unwrap_or_default();
        let encoder = contents.pop().unwrap_or_default();
        let weights = contents.pop().unwrap_or_default();
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            guidance,
            setting,
            extrapolator,
            weights,
            encoder,
            policy,
        })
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

    /// The test-time extrapolator its manifest names.
    pub fn extrapolator(&self) -> Extrapolator {
        self.extrapolator
    }

    /// The native model, borrowing the weights zero-copy.
    pub fn native(&self) -> Result<Model<'_>, BundleError> {
        let err = |source| BundleError::Weights {
            path: self.dir.join(FILES[0]),
            source,
        };
        Model::from_safetensors(&self.weights, self.manifest.delta_max)
            .and_then(|m| m.with_crop(self.manifest.crop_size))
            .map_err(err)
    }

    /// The tract backend on the bundle's ONNX graphs.
    #[cfg(feature = "onnx")]
    pub fn onnx(&self) -> Result<OnnxBackend, BundleError> {
        Ok(OnnxBackend::from_bytes(
            &self.encoder,
            &self.policy,
            self.manifest.crop_size,
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn golden(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/golden")
            .join(name)
    }

    #[test]
    fn opens_golden_bundles_and_reads_their_manifest() {
        let b = Bundle::open(&golden("student-causal")).unwrap();
        assert_eq!(b.guidance(), GuidanceMode::Causal);
        assert_eq!(b.setting(), Setting::Kf3);
        assert_eq!(b.extrapolator(), Extrapolator::Quadratic);
        assert_eq!(b.manifest().delta_max, 0.07);
        let model = b.native().unwrap();
        assert_eq!(model.delta_max(), 0.07);
        #[cfg(feature = "onnx")]
        assert_eq!(b.onnx().unwrap().z_len(), model.d_model());
    }

    #[test]
    fn tampered_bundles_are_refused() {
        let d = tempfile::tempdir().unwrap();
        for f in [
            "model.json",
            "weights.safetensors",
            "encoder.onnx",
            "policy.onnx",
        ] {
            std::fs::copy(golden("student-window").join(f), d.path().join(f)).unwrap();
        }
        assert!(Bundle::open(d.path()).is_ok());
        let w = d.path().join("weights.safetensors");
        let mut bytes = std::fs::read(&w).unwrap();
        let n = bytes.len();
        bytes[n - 1] ^= 1;
        std::fs::write(&w, &bytes).unwrap();
        let e = Bundle::open(d.path()).unwrap_err().to_string();
        assert!(
            e.contains("weights.safetensors") && e.contains("SHA-256"),
            "{e}"
        );
        std::fs::write(&w, &bytes[..n - 4]).unwrap();
        let e = Bundle::open(d.path()).unwrap_err().to_string();
        assert!(e.contains("bytes, the manifest says"), "{e}");
        let m = d.path().join("model.json");
        let text = std::fs::read_to_string(&m)
            .unwrap()
            .replace("\"format_version\": 1", "\"format_version\": 2");
        std::fs::write(&m, text).unwrap();
        let e = Bundle::open(d.path()).unwrap_err().to_string();
        assert!(e.contains("format version 2"), "{e}");
    }
}
