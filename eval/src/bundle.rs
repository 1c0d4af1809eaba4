//! Opening a model bundle folder (data-format.md §3): reads `model.json` and the files it
//! lists and verifies them with [`sutureformer_bundle`] (the code the wasm layer uses
//! too); adds the tract backend on the bundle's ONNX graphs.

use std::path::{Path, PathBuf};

use sutureformer_bundle::MANIFEST;
use sutureformer_core::model::Model;
#[cfg(feature = "onnx")]
use sutureformer_onnx::{OnnxBackend, OnnxError};

pub use sutureformer_bundle::{FORMAT_VERSION, Manifest};

/// A bundle folder that cannot be used, naming the file and what is wrong.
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
    /// The bundle's contents are invalid (the message names the file).
    #[error("{}/{source}", dir.display())]
    Invalid {
        /// The bundle folder.
        dir: PathBuf,
        /// What is wrong, and in which file.
        #[source]
        source: sutureformer_bundle::BundleError,
    },
    /// tract could not load the graphs.
    #[cfg(feature = "onnx")]
    #[error(transparent)]
    Onnx(#[from] OnnxError),
}

/// An opened, verified bundle folder with its files in memory.
#[derive(Debug, Clone)]
pub struct Bundle {
    dir: PathBuf,
    verified: sutureformer_bundle::Bundle,
}

impl std::ops::Deref for Bundle {
    type Target = sutureformer_bundle::Bundle;

    fn deref(&self) -> &Self::Target {
        &self.verified
    }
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
        let manifest = read(&dir.join(MANIFEST))?;
        let mut io_error = None;
        let verified =
            sutureformer_bundle::Bundle::verify(&manifest, |name| match read(&dir.join(name)) {
                Ok(bytes) => Some(bytes),
                Err(e) => {
                    io_error.get_or_insert(e);
                    None
                }
            });
        match (verified, io_error) {
            (Ok(verified), _) => Ok(Self {
                dir: dir.to_path_buf(),
                verified,
            }),
            (Err(sutureformer_bundle::BundleError::Missing { .. }), Some(io)) => Err(io),
            (Err(source), _) => Err(BundleError::Invalid {
                dir: dir.to_path_buf(),
                source,
            }),
        }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The native model (see [`sutureformer_bundle::Bundle::native`]).
    pub fn native(&self) -> Result<Model<'_>, BundleError> {
        self.verified
            .native()
            .map_err(|source| BundleError::Invalid {
                dir: self.dir.clone(),
                source,
            })
    }

    /// The guidance source (see [`sutureformer_bundle::Bundle::guide`]).
    pub fn guide(&self) -> Result<sutureformer_core::guide::Guide<'_>, BundleError> {
        self.verified
            .guide()
            .map_err(|source| BundleError::Invalid {
                dir: self.dir.clone(),
                source,
            })
    }

    /// The tract backend on the bundle's ONNX graphs, with the manifest's crop and
    /// observation stride.
    #[cfg(feature = "onnx")]
    pub fn onnx(&self) -> Result<OnnxBackend, BundleError> {
        Ok(onnx_backend(&self.verified)?)
    }
}

/// The tract backend on a verified bundle's ONNX graphs (from a folder or embedded), with
/// the manifest's crop and observation stride.
#[cfg(feature = "onnx")]
pub fn onnx_backend(bundle: &sutureformer_bundle::Bundle) -> Result<OnnxBackend, OnnxError> {
    OnnxBackend::from_bytes(
        bundle.encoder_onnx(),
        bundle.policy_onnx(),
        bundle.manifest().crop_size,
    )?
    .with_obs_stride(bundle.obs_stride())
}

#[cfg(test)]
mod tests {
    use super::*;
    use sutureformer_bundle::FILES;
    use sutureformer_core::observe::GuidanceMode;

    fn golden(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/golden")
            .join(name)
    }

    #[test]
    fn opens_golden_bundle_folders() {
        let b = Bundle::open(&golden("student-causal")).unwrap();
        assert_eq!(b.guidance(), GuidanceMode::Causal);
        let model = b.native().unwrap();
        assert_eq!(model.crop(), b.manifest().crop_size);
        assert_eq!(model.guidance(), GuidanceMode::Causal);
        #[cfg(feature = "onnx")]
        assert_eq!(b.onnx().unwrap().z_len(), model.d_model());
    }

    #[test]
    fn errors_name_the_folder_and_the_file() {
        let d = tempfile::tempdir().unwrap();
        let e = Bundle::open(d.path()).unwrap_err().to_string();
        assert!(e.contains("cannot read") && e.contains("model.json"), "{e}");
        std::fs::copy(
            golden("student-window").join("model.json"),
            d.path().join("model.json"),
        )
        .unwrap();
        let e = Bundle::open(d.path()).unwrap_err().to_string();
        assert!(
            e.contains("cannot read") && e.contains("weights.safetensors"),
            "{e}"
        );
        for f in FILES {
            std::fs::copy(golden("student-window").join(f), d.path().join(f)).unwrap();
        }
        let w = d.path().join("weights.safetensors");
        let mut bytes = std::fs::read(&w).unwrap();
        bytes[100] ^= 1;
        std::fs::write(&w, &bytes).unwrap();
        let e = Bundle::open(d.path()).unwrap_err().to_string();
        assert!(
            e.contains(&d.path().display().to_string())
                && e.contains("weights.safetensors")
                && e.contains("SHA-256"),
            "{e}"
        );
    }
}
