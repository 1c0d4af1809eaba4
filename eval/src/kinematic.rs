//! The `kinematic` baseline (method.md §7): fitting core's [`Kinematic`] predictor by
//! ridge regression on a dataset's training split, writing its weights file, and
//! predicting with it in the `score` format.
//!
//! Fitting: the features and anchor targets of every training trajectory come from core
//! ([`Layout::features`], [`Layout::anchor_targets`]; layout: the setting's `K` keyframe
//! slots, [`ANCHORS`] anchors and the scene values). Features are standardised by their
//! training mean and (population) standard deviation (1 where it is below
//! [`MIN_SCALE`]); the targets are centred and their mean is the bias. For every `λ` of
//! [`LAMBDAS`] the ridge solution `W = (ZᵀZ + λ n I)⁻¹ Zᵀ Y` (`n` training trajectories)
//! is solved by nalgebra's Cholesky factorisation; the Gram matrices are summed in
//! trajectory order by plain loops, so the result is deterministic. Each candidate is
//! written as a weights file, read back by core and scored on the validation split by
//! keyframe ADE (method.md §10) through core's metrics; the lowest wins (ties: the larger
//! `λ`). What is predicted is exactly what the file holds.
//!
//! The privileged probe (`--scene-features`) appends every value of each trajectory's
//! `scene.json` ([`SCENE_FILE`], written by `synth`: a flat JSON object of named numbers, keys sorted) to the
//! features. A missing file, a value that is not a number, or a key set that differs
//! between trajectories is an error naming the file. The names are recorded in the
//! weights' `__metadata__` under `scene_features` (a JSON array), next to `fit` (a JSON
//! object: setting, λ, the validation grid, counts).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use serde_json::Value;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::kinematic::{Kinematic, Layout};
use sutureformer_core::metrics::{self, Aggregate, Protocol};
use sutureformer_core::split::Setting;

use crate::baseline::BaselineOutput;
use sutureformer_data::dataset::{Dataset, DatasetError, TrajectoryRef};
use sutureformer_data::synthetic::SCENE_FILE;

/// Anchors of the fitted layout: the future at every twelfth of the horizon.
pub const ANCHORS: usize = 12;
/// The ridge strengths tried, strongest first (relative to the number of trajectories,
/// on standardised features).
pub const LAMBDAS: [f64; 13] = [
    100.0, 30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4,
];
/// Feature standard deviations below this count as constant (scale 1).
pub const MIN_SCALE: f64 = 1e-9;
/// The `__metadata__` key holding the scene feature names.
pub const SCENE_META: &str = "scene_features";
/// The `__metadata__` key holding the fit record.
pub const FIT_META: &str = "fit";

/// A failed kinematic fit or prediction.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KinematicError {
    /// The dataset (or a scene file) is invalid.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A weights file is invalid.
    #[error("{}: {message}", path.display())]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Core refused a trajectory.
    #[error("trajectory {trajectory}: {source}")]
    Trajectory {
        /// The trajectory id.
        trajectory: String,
        /// Core's error.
        #[source]
        source: sutureformer_core::Error,
    },
    /// The fit cannot be made.
    #[error("kinematic fit: {0}")]
    Fit(String),
}

/// One trajectory under a setting, as the predictor sees it.
#[derive(Debug, Clone)]
pub struct Example {
    /// `<patient>/<trajectory>`.
    pub id: String,
    /// Its frame size.
    pub frame: FrameSize,
    /// Observed points, normalised.
    pub observed: Vec<Point>,
    /// Keyframe flags of the observed frames.
    pub observed_keyframes: Vec<bool>,
    /// Scene values, in the order of the scene names.
    pub scene: Vec<f64>,
    /// Predicted frames' true points, pixels.
    pub truth: Vec<PixelPoint>,
    /// Predicted frames' keyframe flags.
    pub truth_keyframes: Vec<bool>,
}

impl Example {
    /// The predicted frames' true points, normalised.
    pub fn future(&self) -> Vec<Point> {
        self.truth
            .iter()
            .map(|p| self.frame.to_normalized(*p))
            .collect()
    }
}

/// Reads a trajectory's `scene.json`: a flat object of named numbers.
pub fn read_scene(dir: &Path) -> Result<BTreeMap<String, f64>, DatasetError> {
    let path = dir.join(SCENE_FILE);
    let bytes = std::fs::read(&path).map_err(|source| DatasetError::Io {
        path: path.clone(),
        source,
    })?;
    let doc: Value = serde_json::from_slice(&bytes).map_err(|source| DatasetError::Json {
        path: path.clone(),
        source,
    })?;
    let invalid = |message: String| DatasetError::Invalid {
        path: path.clone(),
        message,
    };
    let obj = doc
        .as_object()
        .ok_or_else(|| invalid("expected a flat object of named numbers".to_string()))?;
    let mut out = BTreeMap::new();
    for (k, v) in obj {
        match v.as_f64() {
            Some(x) if x.is_finite() => {
                out.insert(k.clone(), x);
            }
            _ => return Err(invalid(format!("{k}: expected a finite number, got {v}"))),
        }
    }
    Ok(out)
}

/// The scene values of a trajectory for the given names, which must be exactly its keys.
fn scene_values(t: &TrajectoryRef, names: &[String]) -> Result<Vec<f64>, DatasetError> {
    let scene = read_scene(&t.dir)?;
    if scene.len() != names.len() || !scene.keys().zip(names).all(|(a, b)| a == b) {
        let missing: Vec<&str> = names
            .iter()
            .filter(|n| !scene.contains_key(*n))
            .map(String::as_str)
            .collect();
        let extra: Vec<&str> = scene
            .keys()
            .filter(|k| !names.contains(k))
            .map(String::as_str)
            .collect();
        return Err(DatasetError::Invalid {
            path: t.dir.join(SCENE_FILE),
            message: format!(
                "scene keys differ from the other trajectories' (missing: [{}], extra: [{}])",
                missing.join(", "),
                extra.join(", ")
            ),
        });
    }
    Ok(names.iter().map(|n| scene[n]).collect())
}

/// Which scene values the examples carry.
#[derive(Debug, Clone, PartialEq)]
pub enum Scene {
    /// None.
    None,
    /// Every key of the first trajectory's `scene.json` (and so of every other's).
    Discover,
    /// Exactly these keys, in this order (sorted).
    Names(Vec<String>),
}

/// The examples of a split, with the trajectories the setting skips and the scene names.
#[derive(Debug, Clone)]
pub struct Examples {
    /// The trajectories the setting predicts.
    pub examples: Vec<Example>,
    /// The trajectories it skips, with the reason.
    pub skipped: Vec<(String, String)>,
    /// The scene names every example's values follow.
    pub scene_names: Vec<String>,
}

/// The examples of a split (`None`: every trajectory).
pub fn examples(
    data: &Dataset,
    split_name: Option<&str>,
    setting: Setting,
    scene: Scene,
) -> Result<Examples, KinematicError> {
    let mut names = match &scene {
        Scene::Names(n) => Some(n.clone()),
        Scene::None => Some(Vec::new()),
        Scene::Discover => None,
    };
    let (mut out, mut skipped) = (Vec::new(), Vec::new());
    for r in data.select(split_name)? {
        let t = data.load(r, false)?;
        let s = match t.split(setting) {
            Ok(s) => s,
            Err(skip) => {
                skipped.push((t.id.to_string(), skip.to_string()));
                continue;
            }
        };
        if names.is_none() {
            names = Some(read_scene(&r.dir)?.into_keys().collect());
        }
        let names = names.as_deref().unwrap_or_default();
        let scene = if names.is_empty() {
            Vec::new()
        } else {
            scene_values(r, names)?
        };
        out.push(Example {
            id: t.id.to_string(),
            frame: t.frame,
            observed: t
                .pixels(0..s.n_obs)
                .into_iter()
                .map(|p| t.frame.to_normalized(p))
                .collect(),
            observed_keyframes: t.labels[..s.n_obs].iter().map(|l| l.is_keyframe).collect(),
            scene,
            truth: t.pixels(s.n_obs..s.len()),
            truth_keyframes: t.labels[s.n_obs..].iter().map(|l| l.is_keyframe).collect(),
        });
    }
    Ok(Examples {
        examples: out,
        skipped,
        scene_names: names.unwrap_or_default(),
    })
}

/// Predicts every example, in pixels.
pub fn predict_examples(
    model: &Kinematic<'_>,
    examples: &[Example],
) -> Result<BTreeMap<String, Vec<PixelPoint>>, KinematicError> {
    let mut out = BTreeMap::new();
    for e in examples {
        let mut goals = vec![Point::default(); e.truth.len()];
        model
            .predict(&e.observed, &e.observed_keyframes, &e.scene, &mut goals)
            .map_err(|source| KinematicError::Trajectory {
                trajectory: e.id.clone(),
                source,
            })?;
        out.insert(
            e.id.clone(),
            goals.into_iter().map(|g| e.frame.to_pixels(g)).collect(),
        );
    }
    Ok(out)
}

/// Mean keyframe ADE (method.md §10) of predictions over the examples that have a
/// predicted keyframe; `None` when none has.
pub fn keyframe_ade(
    examples: &[Example],
    predictions: &BTreeMap<String, Vec<PixelPoint>>,
) -> Result<Option<f64>, KinematicError> {
    let mut agg = Aggregate::new();
    let mut row = Vec::new();
    for e in examples {
        if !e.truth_keyframes.contains(&true) {
            continue;
        }
        let pred = predictions.get(&e.id).map_or(&[][..], Vec::as_slice);
        row.resize(e.truth.len(), 0.0);
        let s = metrics::score(
            pred,
            &e.truth,
            &e.truth_keyframes,
            Protocol::Keyframe,
            &mut row,
        )
        .map_err(|source| KinematicError::Trajectory {
            trajectory: e.id.clone(),
            source,
        })?;
        agg.push(s);
    }
    Ok(agg.mean().map(|s| s.ade))
}

/// A fitted predictor.
#[derive(Debug, Clone)]
pub struct Fit {
    /// The weights file.
    pub bytes: Vec<u8>,
    /// The chosen ridge strength.
    pub lambda: f64,
    /// Validation keyframe ADE (pixels) of every `λ` tried, in [`LAMBDAS`] order.
    pub grid: Vec<(f64, f64)>,
    /// Training trajectories.
    pub n_train: usize,
    /// Validation trajectories.
    pub n_val: usize,
    /// Scene feature names (empty without the privileged probe).
    pub scene_names: Vec<String>,
}

/// Fits the predictor on `train` and chooses `λ` on `val` (splits of `data`); with
/// `scene`, the scene values are features too.
pub fn fit(
    data: &Dataset,
    train: &str,
    val: &str,
    setting: Setting,
    scene: bool,
) -> Result<Fit, KinematicError> {
    let Examples {
        examples: train_ex,
        scene_names: names,
        ..
    } = examples(
        data,
        Some(train),
        setting,
        if scene { Scene::Discover } else { Scene::None },
    )?;
    let val_ex = examples(data, Some(val), setting, Scene::Names(names.clone()))?.examples;
    fit_examples(&train_ex, &val_ex, train, val, setting, names)
}

/// [`fit`] on given examples: the ridge fit on `train_ex`, `λ` chosen on `val_ex`
/// (`train` and `val` name them in error messages); `names` are the scene values the
/// examples carry.
pub fn fit_examples(
    train_ex: &[Example],
    val_ex: &[Example],
    train: &str,
    val: &str,
    setting: Setting,
    names: Vec<String>,
) -> Result<Fit, KinematicError> {
    if train_ex.is_empty() {
        return Err(KinematicError::Fit(format!(
            "split {train:?} has no trajectory the setting {setting} predicts"
        )));
    }
    if val_ex.is_empty() {
        return Err(KinematicError::Fit(format!(
            "split {val:?} has no trajectory the setting {setting} predicts, so λ cannot be chosen"
        )));
    }
    let layout = Layout::new(setting.observed_keyframes(), ANCHORS, names.len())
        .map_err(|e| KinematicError::Fit(e.to_string()))?;
    let (nf, no, n) = (layout.n_features(), layout.n_outputs(), train_ex.len());
    let mut x = vec![0.0; n * nf];
    let mut y = vec![0.0; n * no];
    for (i, e) in train_ex.iter().enumerate() {
        let core_err = |source| KinematicError::Trajectory {
            trajectory: e.id.clone(),
            source,
        };
        layout
            .features(
                &e.observed,
                &e.observed_keyframes,
                e.truth.len(),
                &e.scene,
                &mut x[i * nf..(i + 1) * nf],
            )
            .map_err(core_err)?;
        let last = e.observed[e.observed.len() - 1];
        layout
            .anchor_targets(last, &e.future(), &mut y[i * no..(i + 1) * no])
            .map_err(core_err)?;
    }
    let (mean, scale) = standardise(&mut x, nf);
    let bias = column_means(&y, no);
    for row in y.chunks_exact_mut(no) {
        for (v, mu) in row.iter_mut().zip(&bias) {
            *v -= mu;
        }
    }
    // Gram matrices, summed in trajectory order.
    let mut g = DMatrix::<f64>::zeros(nf, nf);
    let mut b = DMatrix::<f64>::zeros(nf, no);
    for (xi, yi) in x.chunks_exact(nf).zip(y.chunks_exact(no)) {
        for (r, &xr) in xi.iter().enumerate() {
            for (c, &xc) in xi.iter().enumerate() {
                g[(r, c)] += xr * xc;
            }
            for (c, &yc) in yi.iter().enumerate() {
                b[(r, c)] += xr * yc;
            }
        }
    }
    // The ridge solution for one λ, as `[O, F]` row-major weights.
    let solve = |lambda: f64| -> Option<Vec<f64>> {
        let mut a = g.clone();
        for d in 0..nf {
            a[(d, d)] += lambda * n as f64;
        }
        let w = a.cholesky()?.solve(&b);
        let mut weight = vec![0.0; no * nf];
        for o in 0..no {
            for f in 0..nf {
                weight[o * nf + f] = w[(f, o)];
            }
        }
        Some(weight)
    };
    let n_val = val_ex.len();
    let file = |weight: &[f64], lambda: f64, grid: &[(f64, f64)]| {
        let record = FitRecord {
            setting,
            lambda,
            n_train: n,
            n_val,
            grid,
        };
        write_weights(layout, &mean, &scale, weight, &bias, &names, &record)
    };
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    let mut grid = Vec::with_capacity(LAMBDAS.len());
    for &lambda in &LAMBDAS {
        let Some(weight) = solve(lambda) else {
            continue;
        };
        let bytes = file(&weight, lambda, &[])?;
        let model = Kinematic::from_safetensors(&bytes)
            .map_err(|e| KinematicError::Fit(format!("the fitted weights do not load: {e}")))?;
        let ade = keyframe_ade(val_ex, &predict_examples(&model, val_ex)?)?.ok_or_else(|| {
            KinematicError::Fit(format!("split {val:?} has no predicted keyframe"))
        })?;
        grid.push((lambda, ade));
        if best.as_ref().is_none_or(|(_, b, _)| ade < *b) {
            best = Some((lambda, ade, weight));
        }
    }
    let Some((lambda, _, weight)) = best else {
        return Err(KinematicError::Fit(
            "no ridge system could be solved".to_string(),
        ));
    };
    // The winner's file records the whole validation grid; its tensors are the ones
    // validated above.
    let bytes = file(&weight, lambda, &grid)?;
    Ok(Fit {
        bytes,
        lambda,
        grid,
        n_train: n,
        n_val,
        scene_names: names,
    })
}

fn column_means(m: &[f64], cols: usize) -> Vec<f64> {
    let rows = m.len() / cols;
    let mut out = vec![0.0; cols];
    for row in m.chunks_exact(cols) {
        for (o, v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
    for o in &mut out {
        *o /= rows as f64;
    }
    out
}

/// Standardises the columns of `x` in place; returns their means and scales.
fn standardise(x: &mut [f64], cols: usize) -> (Vec<f64>, Vec<f64>) {
    let rows = x.len() / cols;
    let mean = column_means(x, cols);
    let mut var = vec![0.0; cols];
    for row in x.chunks_exact(cols) {
        for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    let scale: Vec<f64> = var
        .iter()
        .map(|s| {
            let sd = (s / rows as f64).sqrt();
            if sd < MIN_SCALE { 1.0 } else { sd }
        })
        .collect();
    for row in x.chunks_exact_mut(cols) {
        for ((v, m), s) in row.iter_mut().zip(&mean).zip(&scale) {
            *v = (*v - m) / s;
        }
    }
    (mean, scale)
}

/// What a weights file records about its fit.
struct FitRecord<'g> {
    setting: Setting,
    lambda: f64,
    n_train: usize,
    n_val: usize,
    grid: &'g [(f64, f64)],
}

/// Serialises a predictor as safetensors (core's format; see
/// [`sutureformer_core::kinematic`]). The header's keys are sorted and tensors laid out
/// in name order, so equal weights give equal bytes.
fn write_weights(
    layout: Layout,
    mean: &[f64],
    scale: &[f64],
    weight: &[f64],
    bias: &[f64],
    scene_names: &[String],
    record: &FitRecord<'_>,
) -> Result<Vec<u8>, KinematicError> {
    let (nf, no) = (layout.n_features(), layout.n_outputs());
    let mut arch = String::new();
    layout
        .write_architecture(&mut arch)
        .map_err(|e| KinematicError::Fit(e.to_string()))?;
    let fit = serde_json::json!({
        "setting": record.setting.name(),
        "lambda": record.lambda,
        "n_train": record.n_train,
        "n_val": record.n_val,
        "val_keyframe_ade": record.grid.iter().map(|(l, a)| serde_json::json!([l, a])).collect::<Vec<_>>(),
    });
    let mut meta = serde_json::Map::new();
    meta.insert("format".into(), "sutureformer".into());
    meta.insert("format_version".into(), "1".into());
    meta.insert("architecture".into(), arch.into());
    meta.insert(
        SCENE_META.into(),
        serde_json::to_string(scene_names)
            .map_err(|e| KinematicError::Fit(e.to_string()))?
            .into(),
    );
    meta.insert(FIT_META.into(), fit.to_string().into());
    let tensors: [(&str, Vec<usize>, &[f64]); 4] = [
        ("bias", vec![no], bias),
        ("mean", vec![nf], mean),
        ("scale", vec![nf], scale),
        ("weight", vec![no, nf], weight),
    ];
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), Value::Object(meta));
    let mut data = Vec::new();
    for (name, shape, values) in &tensors {
        let begin = data.len();
        for v in *values {
            data.extend_from_slice(&(*v as f32).to_le_bytes());
        }
        header.insert(
            (*name).into(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [begin, data.len()]}),
        );
    }
    let mut json = Value::Object(header).to_string().into_bytes();
    json.resize(json.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + json.len() + data.len());
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&data);
    Ok(out)
}

/// The scene feature names a weights file records (empty when it has none); their number
/// must match the layout's scene values.
pub fn scene_names(path: &Path, bytes: &[u8]) -> Result<Vec<String>, KinematicError> {
    let bad = |message: String| KinematicError::Weights {
        path: path.to_path_buf(),
        message,
    };
    let model = Kinematic::from_safetensors(bytes).map_err(|e| bad(e.to_string()))?;
    let (_, meta) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| bad(e.to_string()))?;
    let names: Vec<String> = match meta.metadata().as_ref().and_then(|m| m.get(SCENE_META)) {
        Some(text) => serde_json::from_str(text)
            .map_err(|e| bad(format!("{SCENE_META}: not a JSON array of names: {e}")))?,
        None => Vec::new(),
    };
    if names.len() != model.layout().scene() {
        return Err(bad(format!(
            "{SCENE_META} names {} values, the layout has {}",
            names.len(),
            model.layout().scene()
        )));
    }
    Ok(names)
}

/// Predicts the selected trajectories of `data` with a predictor whose scene values (if
/// any) are `names`.
pub fn predict(
    data: &Dataset,
    split_name: Option<&str>,
    setting: Setting,
    model: &Kinematic<'_>,
    names: &[String],
) -> Result<BaselineOutput, KinematicError> {
    let ex = examples(data, split_name, setting, Scene::Names(names.to_vec()))?;
    let predictions = predict_examples(model, &ex.examples)?
        .into_iter()
        .map(|(k, v)| (k, v.into_iter().map(|p| [p.x, p.y]).collect()))
        .collect();
    Ok(BaselineOutput {
        predictions,
        skipped: ex.skipped,
    })
}

#[cfg(test)]
mod tests {
    use sutureformer_core::split::Setting;
    use sutureformer_data::synthetic::{self as synth, Frames};
    use sutureformer_synth::{CountInterval, SceneConfig};

    use super::*;

    fn frame() -> FrameSize {
        FrameSize::new(1001, 1001).unwrap()
    }

    /// A trajectory moving at constant velocity `v` from `p0` (normalised): 16 observed
    /// frames (keyframes every third, 6 of them: kf6's observation) and 9 predicted. Its
    /// future is an exact linear function of the observed points.
    fn line(id: &str, p0: (f32, f32), v: (f32, f32)) -> Example {
        let at = |i: usize| Point::new(p0.0 + v.0 * i as f32, p0.1 + v.1 * i as f32);
        Example {
            id: id.into(),
            frame: frame(),
            observed: (0..16).map(at).collect(),
            observed_keyframes: (0..16).map(|i| i % 3 == 0).collect(),
            scene: Vec::new(),
            truth: (16..25).map(|i| frame().to_pixels(at(i))).collect(),
            truth_keyframes: (16..25).map(|i| i % 3 == 0).collect(),
        }
    }

    /// Lines from a fixed pseudo-random sequence.
    fn lines(prefix: &str, n: usize, seed: u32) -> Vec<Example> {
        let mut s = seed;
        let mut next = move || {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / (1u32 << 24) as f32
        };
        (0..n)
            .map(|i| {
                let p0 = (0.3 + 0.2 * next(), 0.3 + 0.2 * next());
                let v = (0.012 * next() - 0.006, 0.012 * next() - 0.006);
                line(&format!("{prefix}/{i}"), p0, v)
            })
            .collect()
    }

    #[test]
    fn standardise_by_hand() {
        // Columns: 1, 3, 5 (mean 3, population sd sqrt(8/3)); 10, 10, 10 (constant).
        let mut x = vec![1.0, 10.0, 3.0, 10.0, 5.0, 10.0];
        let (mean, scale) = standardise(&mut x, 2);
        let sd = (8.0f64 / 3.0).sqrt();
        assert_eq!(mean, [3.0, 10.0]);
        assert!(
            (scale[0] - sd).abs() < 1e-12 && scale[1] == 1.0,
            "{scale:?}"
        );
        let want = [-2.0 / sd, 0.0, 0.0, 0.0, 2.0 / sd, 0.0];
        for (a, b) in x.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{x:?}");
        }
        assert_eq!(column_means(&[1.0, 2.0, 3.0, 6.0], 2), [2.0, 4.0]);
        // A constant column just under MIN_SCALE still counts as constant.
        let mut y = vec![1.0, 1.0 + 1e-10];
        let (_, s) = standardise(&mut y, 1);
        assert_eq!(s, [1.0]);
    }

    #[test]
    fn ridge_recovers_an_exact_linear_future_at_small_lambda() {
        let train = lines("train", 12, 1);
        let val = lines("val", 4, 2);
        let fit = fit_examples(&train, &val, "train", "val", Setting::Kf6, Vec::new()).unwrap();
        assert_eq!((fit.n_train, fit.n_val), (12, 4));
        assert_eq!(fit.grid.len(), LAMBDAS.len());
        let (strong, weak) = (fit.grid[0], fit.grid[LAMBDAS.len() - 1]);
        assert_eq!((strong.0, weak.0), (100.0, 1e-4));
        assert!(weak.1 < 0.002, "ADE at λ = 1e-4: {} px", weak.1);
        assert!(strong.1 > 10.0 * weak.1, "{:?}", fit.grid);
        // The shrinkage falls with λ: the weakest wins.
        assert_eq!(fit.lambda, 1e-4, "{:?}", fit.grid);
        let best = fit.grid.iter().find(|(l, _)| *l == fit.lambda).unwrap().1;
        assert!(fit.grid.iter().all(|(_, a)| *a >= best));
        // The file predicts unseen lines to a fraction of a pixel.
        let model = Kinematic::from_safetensors(&fit.bytes).unwrap();
        let test = lines("test", 3, 3);
        let pred = predict_examples(&model, &test).unwrap();
        for e in &test {
            for (p, t) in pred[&e.id].iter().zip(&e.truth) {
                assert!(p.distance(*t) < 0.01, "{}: {p:?} vs {t:?}", e.id);
            }
        }
        assert!(keyframe_ade(&test, &pred).unwrap().unwrap() < 0.005);
        // Equal inputs give equal bytes.
        let again = fit_examples(&train, &val, "train", "val", Setting::Kf6, Vec::new()).unwrap();
        assert!(again.bytes == fit.bytes);
        let (_, meta) = safetensors::SafeTensors::read_metadata(&fit.bytes).unwrap();
        let record: Value =
            serde_json::from_str(&meta.metadata().as_ref().unwrap()[FIT_META]).unwrap();
        assert_eq!(record["setting"], "kf6");
        assert_eq!(record["n_train"], 12);
        assert_eq!(
            record["val_keyframe_ade"].as_array().unwrap().len(),
            LAMBDAS.len()
        );
    }

    #[test]
    fn fits_without_examples_are_refused_naming_the_split() {
        let some = lines("x", 2, 1);
        let e = fit_examples(&[], &some, "train", "val", Setting::Kf3, Vec::new()).unwrap_err();
        assert!(
            matches!(&e, KinematicError::Fit(m) if m.contains("\"train\"") && m.contains("kf3")),
            "{e}"
        );
        let e = fit_examples(&some, &[], "tr", "va", Setting::Kf3, Vec::new()).unwrap_err();
        assert!(
            matches!(&e, KinematicError::Fit(m) if m.contains("\"va\"") && m.contains("λ")),
            "{e}"
        );
    }

    fn hand_weights(layout: Layout, bias: &[f64], names: &[String]) -> Vec<u8> {
        let nf = layout.n_features();
        let record = FitRecord {
            setting: Setting::Kf3,
            lambda: 0.5,
            n_train: 1,
            n_val: 1,
            grid: &[(0.5, 2.0)],
        };
        let weight = vec![0.0; layout.n_outputs() * nf];
        write_weights(
            layout,
            &vec![0.0; nf],
            &vec![1.0; nf],
            &weight,
            bias,
            names,
            &record,
        )
        .unwrap()
    }

    #[test]
    fn written_weights_load_and_predict_by_hand() {
        // One anchor at the end of the horizon, zero weights: the bias is the
        // displacement there, interpolated before it.
        let layout = Layout::new(1, 1, 0).unwrap();
        let bytes = hand_weights(layout, &[0.1, -0.2], &[]);
        assert_eq!(u64::from_le_bytes(bytes[..8].try_into().unwrap()) % 8, 0);
        let model = Kinematic::from_safetensors(&bytes).unwrap();
        assert_eq!(model.layout(), layout);
        let observed = [Point::new(0.2, 0.9), Point::new(0.5, 0.5)];
        let mut out = [Point::default(); 4];
        model
            .predict(&observed, &[true, true], &[], &mut out)
            .unwrap();
        let want = [(0.525, 0.45), (0.55, 0.4), (0.575, 0.35), (0.6, 0.3)];
        for (p, (x, y)) in out.iter().zip(want) {
            assert!((p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6, "{out:?}");
        }
        assert!(scene_names(Path::new("w"), &bytes).unwrap().is_empty());
        // Scene names round trip; a count that differs from the layout is refused.
        let names = vec!["alpha".to_string(), "beta".to_string()];
        let with = hand_weights(Layout::new(1, 1, 2).unwrap(), &[0.0, 0.0], &names);
        assert_eq!(scene_names(Path::new("w"), &with).unwrap(), names);
        let wrong = hand_weights(layout, &[0.0, 0.0], &names);
        let e = scene_names(Path::new("dir/w.safetensors"), &wrong).unwrap_err();
        assert!(
            matches!(&e, KinematicError::Weights { path, message }
                if path == Path::new("dir/w.safetensors") && message.contains("names 2 values, the layout has 0")),
            "{e}"
        );
        let e = scene_names(Path::new("junk"), b"not safetensors").unwrap_err();
        assert!(matches!(e, KinematicError::Weights { .. }), "{e}");
    }

    #[test]
    fn keyframe_ade_by_hand() {
        let px = |x, y| PixelPoint::new(x, y);
        let e = |id: &str, kf: [bool; 2]| Example {
            id: id.into(),
            frame: frame(),
            observed: vec![Point::new(0.0, 0.0)],
            observed_keyframes: vec![true],
            scene: Vec::new(),
            truth: vec![px(0.0, 0.0), px(10.0, 0.0)],
            truth_keyframes: kf.to_vec(),
        };
        let examples = [
            e("a", [false, true]),
            e("b", [true, true]),
            e("none", [false; 2]),
        ];
        let pred = BTreeMap::from([
            ("a".to_string(), vec![px(100.0, 0.0), px(13.0, 4.0)]),
            ("b".to_string(), vec![px(0.0, 2.0), px(10.0, 0.0)]),
        ]);
        // a: 5 px at its one keyframe; b: (2 + 0) / 2; "none" has no keyframe.
        let ade = keyframe_ade(&examples, &pred).unwrap().unwrap();
        assert!((ade - 3.0).abs() < 1e-12, "{ade}");
        assert_eq!(keyframe_ade(&examples[2..], &pred).unwrap(), None);
        assert_eq!(keyframe_ade(&[], &pred).unwrap(), None);
        // A missing prediction is core's refusal, naming the trajectory.
        let e = keyframe_ade(&examples, &BTreeMap::new()).unwrap_err();
        assert!(
            matches!(&e, KinematicError::Trajectory { trajectory, .. } if trajectory == "a"),
            "{e}"
        );
    }

    #[test]
    fn scene_files_are_flat_objects_of_finite_numbers() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join(SCENE_FILE);
        std::fs::write(&path, r#"{"b": 2, "a": -0.5}"#).unwrap();
        let s = read_scene(d.path()).unwrap();
        assert_eq!(s, BTreeMap::from([("a".into(), -0.5), ("b".into(), 2.0)]));
        for (text, what) in [
            (r#"{"a": "1"}"#, "a: expected a finite number"),
            (r#"{"a": null}"#, "a: expected a finite number"),
            ("[1, 2]", "expected a flat object"),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = read_scene(d.path()).unwrap_err();
            assert!(
                matches!(&e, DatasetError::Invalid { path: p, message } if p == &path && message.contains(what)),
                "{text}: {e}"
            );
        }
        std::fs::write(&path, "{").unwrap();
        assert!(matches!(
            read_scene(d.path()),
            Err(DatasetError::Json { .. })
        ));
        std::fs::remove_file(&path).unwrap();
        assert!(matches!(read_scene(d.path()), Err(DatasetError::Io { path: p, .. }) if p == path));
    }

    /// Two trajectories `p/a`, `p/b` of 10 frames (kf3 predicts 3), with scene files.
    fn scene_dataset(root: &Path, scenes: [&str; 2]) -> Dataset {
        for (t, scene) in ["a", "b"].into_iter().zip(scenes) {
            let entries: Vec<String> = (0..10)
                .map(|i| {
                    format!(
                        r#"{{"frame_file": "{i}.png", "pos_x": {}, "pos_y": 5, "is_keyframe": {}, "confidence": 1.0}}"#,
                        3 * i,
                        i % 3 == 0
                    )
                })
                .collect();
            let dir = root.join("p").join(t);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(
                dir.join(format!("p_{t}_labels.json")),
                format!(
                    r#"{{"width": 40, "height": 10, "labels": [{}]}}"#,
                    entries.join(",")
                ),
            )
            .unwrap();
            std::fs::write(dir.join(SCENE_FILE), scene).unwrap();
        }
        Dataset::open(root, None).unwrap()
    }

    #[test]
    fn examples_carry_the_scene_values_in_name_order() {
        let d = tempfile::tempdir().unwrap();
        let data = scene_dataset(d.path(), [r#"{"y": 2, "x": 1}"#, r#"{"x": 3, "y": 4}"#]);
        let ex = examples(&data, None, Setting::Kf3, Scene::Discover).unwrap();
        assert_eq!(ex.scene_names, ["x", "y"]);
        assert_eq!(ex.examples[0].scene, [1.0, 2.0]);
        assert_eq!(ex.examples[1].scene, [3.0, 4.0]);
        let e0 = &ex.examples[0];
        assert_eq!((e0.observed.len(), e0.truth.len()), (7, 3));
        assert_eq!(e0.truth_keyframes, [false, false, true]);
        assert_eq!(e0.truth[0], PixelPoint::new(21.0, 5.0));
        assert!((e0.future()[2].x - 27.0 / 39.0).abs() < 1e-6);
        let none = examples(&data, None, Setting::Kf3, Scene::None).unwrap();
        assert!(none.scene_names.is_empty() && none.examples[1].scene.is_empty());
        // kf6 skips both, reading no scene file.
        let kf6 = examples(&data, None, Setting::Kf6, Scene::Discover).unwrap();
        assert!(kf6.examples.is_empty() && kf6.skipped.len() == 2);

        // Another trajectory's keys differ: refused naming its file and the keys.
        let d = tempfile::tempdir().unwrap();
        let data = scene_dataset(d.path(), [r#"{"x": 1, "y": 2}"#, r#"{"x": 3, "z": 4}"#]);
        let e = examples(&data, None, Setting::Kf3, Scene::Discover).unwrap_err();
        assert!(
            matches!(&e, KinematicError::Dataset(DatasetError::Invalid { path, message })
                if path == &d.path().join("p/b").join(SCENE_FILE)
                    && message.contains("missing: [y], extra: [z]")),
            "{e}"
        );
        let e = examples(&data, None, Setting::Kf3, Scene::Names(vec!["x".into()])).unwrap_err();
        assert!(e.to_string().contains("extra: [y]"), "{e}");
    }

    #[test]
    fn fit_and_predict_a_synthetic_dataset_with_scene_features() {
        let d = tempfile::tempdir().unwrap();
        let options = synth::Options {
            out: d.path().to_path_buf(),
            patients: 4,
            trajectories_per_patient: 2,
            seed: 21,
            config: SceneConfig {
                width: 160,
                height: 120,
                frames: CountInterval::new(20, 24),
                ..SceneConfig::default()
            },
            frames: Frames::None,
        };
        synth::generate(&options, &|| {}).unwrap();
        let data = Dataset::open(d.path(), None).unwrap();
        let fit = fit(&data, "train", "val", Setting::Kf3, true).unwrap();
        assert_eq!((fit.n_train, fit.n_val), (4, 2));
        let want: Vec<String> = read_scene(&data.trajectories()[0].dir)
            .unwrap()
            .into_keys()
            .collect();
        assert!(!want.is_empty());
        assert_eq!(fit.scene_names, want);
        assert_eq!(scene_names(Path::new("w"), &fit.bytes).unwrap(), want);
        let model = Kinematic::from_safetensors(&fit.bytes).unwrap();
        let out = predict(&data, Some("test"), Setting::Kf3, &model, &fit.scene_names).unwrap();
        assert_eq!(out.predictions.len(), 2);
        for (id, points) in &out.predictions {
            let r = data
                .trajectories()
                .iter()
                .find(|t| &t.id.to_string() == id)
                .unwrap();
            let s = data.load(r, false).unwrap().split(Setting::Kf3).unwrap();
            assert_eq!(points.len(), s.n_pred);
            assert!(
                points
                    .iter()
                    .all(|p| (0.0..=159.0).contains(&p[0]) && (0.0..=119.0).contains(&p[1]))
            );
        }
        // Path only: no scene values.
        let plain = super::fit(&data, "train", "val", Setting::Kf3, false).unwrap();
        assert!(plain.scene_names.is_empty());
        assert!(
            scene_names(Path::new("w"), &plain.bytes)
                .unwrap()
                .is_empty()
        );
    }
}
