//! A method: what predicts a trajectory's future — one of core's non-learned
//! extrapolators, the fitted `kinematic` predictor (method.md §7) or a model bundle — as
//! `eval`, `baseline` and `render` name it.

use std::path::{Path, PathBuf};

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::Dataset;

use crate::bundle::Bundle;
use crate::evaluate::EvalError;

/// The name of the kinematic method.
pub const KINEMATIC: &str = "kinematic";

/// One method (of the table, of a baseline run).
#[derive(Debug)]
pub enum Method {
    /// A non-learned extrapolator.
    Extrapolator(Extrapolator),
    /// A model bundle.
    Bundle(Box<Bundle>),
    /// The learned kinematic predictor (method.md §7): its fitted weights file.
    Kinematic(Vec<u8>),
}

/// Resolves a method name: an extrapolator, `kinematic` (fitted on `data`'s `train`
/// split, its ridge strength chosen on `val`, as `baseline --method kinematic` does), a
/// bundle folder, or a folder under `models`.
pub fn resolve(
    name: &str,
    models: &Path,
    data: &Dataset,
    setting: Setting,
) -> Result<Method, EvalError> {
    if let Ok(e) = name.parse::<Extrapolator>() {
        return Ok(Method::Extrapolator(e));
    }
    if name == KINEMATIC {
        return Ok(Method::Kinematic(fit_kinematic(data, setting)?));
    }
    let candidates = [PathBuf::from(name), models.join(name)];
    for dir in candidates {
        if dir.join("model.json").is_file() {
            return Ok(Method::Bundle(Box::new(Bundle::open(&dir)?)));
        }
    }
    Err(EvalError::UnknownMethod(name.to_string()))
}

/// The kinematic predictor (path only) fitted on `data`'s `train` split with its ridge
/// strength chosen on `val`, as `baseline --method kinematic` fits it: the `kinematic`
/// method and [`Guidance::Kinematic`].
pub fn fit_kinematic(data: &Dataset, setting: Setting) -> Result<Vec<u8>, EvalError> {
    crate::kinematic::fit(data, "train", "val", setting, false)
        .map(|fit| fit.bytes)
        .map_err(|e| EvalError::Run {
            method: "kinematic".to_string(),
            trajectory: "(fit on the train split)".to_string(),
            message: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use sutureformer_core::kinematic::Kinematic;
    use sutureformer_data::synthetic::{self as synth, Frames};
    use sutureformer_synth::{CountInterval, SceneConfig};

    use super::*;

    fn golden() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden")
    }

    #[test]
    fn names_resolve_to_extrapolators_bundles_or_nothing() {
        let d = tempfile::tempdir().unwrap();
        let data = Dataset::loose(d.path());
        for e in Extrapolator::ALL {
            let m = resolve(e.name(), &golden(), &data, Setting::Kf3).unwrap();
            assert!(matches!(m, Method::Extrapolator(x) if x == e), "{m:?}");
        }
        // A bundle folder, or a bundle's name under the models folder.
        let path = golden().join("student-window");
        let m = resolve(path.to_str().unwrap(), d.path(), &data, Setting::Kf3).unwrap();
        assert!(matches!(&m, Method::Bundle(b) if b.dir() == path), "{m:?}");
        let m = resolve("student-causal", &golden(), &data, Setting::Kf3).unwrap();
        assert!(
            matches!(&m, Method::Bundle(b) if b.manifest().name == "golden-student-causal"),
            "{m:?}"
        );
        // A folder without model.json, an unknown name.
        for name in ["README.md", "no-such-model", ""] {
            let e = resolve(name, &golden(), &data, Setting::Kf3).unwrap_err();
            assert!(
                matches!(&e, EvalError::UnknownMethod(n) if n == name),
                "{e}"
            );
        }
        let e = resolve("Hold", &golden(), &data, Setting::Kf3).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("unknown method `Hold`: expected hold"),
            "{e}"
        );
        // An invalid bundle is the bundle's refusal, not an unknown method.
        std::fs::write(d.path().join("model.json"), "{}").unwrap();
        let e = resolve(d.path().to_str().unwrap(), &golden(), &data, Setting::Kf3).unwrap_err();
        assert!(matches!(e, EvalError::Bundle(_)), "{e}");
    }

    #[test]
    fn kinematic_fits_on_the_train_split_and_names_the_fit_when_it_cannot() {
        let d = tempfile::tempdir().unwrap();
        let data = Dataset::loose(d.path());
        let e = resolve(KINEMATIC, &golden(), &data, Setting::Kf3).unwrap_err();
        assert!(
            matches!(&e, EvalError::Run { method, trajectory, message }
                if method == "kinematic" && trajectory == "(fit on the train split)"
                    && message.contains("no split definition")),
            "{e}"
        );
        let options = synth::Options {
            out: d.path().join("data"),
            patients: 4,
            trajectories_per_patient: 1,
            seed: 2,
            config: SceneConfig {
                width: 160,
                height: 120,
                frames: CountInterval::new(20, 24),
                ..SceneConfig::default()
            },
            frames: Frames::None,
        };
        synth::generate(&options, &|| {}).unwrap();
        let data = Dataset::open(&options.out, None).unwrap();
        let Method::Kinematic(bytes) = resolve(KINEMATIC, &golden(), &data, Setting::Kf6).unwrap()
        else {
            panic!("not the kinematic method");
        };
        let model = Kinematic::from_safetensors(&bytes).unwrap();
        assert_eq!(model.layout().keyframes(), 6);
        assert_eq!(model.layout().scene(), 0);
        assert!(fit_kinematic(&data, Setting::Kf6).unwrap() == bytes);
    }
}
