//! Baseline predictions of a whole split in the `score` format: a non-learned
//! extrapolator (method.md §7) here; the fitted `kinematic` predictor's in
//! [`crate::kinematic::predict`].

use std::collections::BTreeMap;
use std::path::Path;

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::Point;
use sutureformer_core::split::Setting;

use sutureformer_data::dataset::{Dataset, DatasetError, write_json};

/// What a baseline run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct BaselineOutput {
    /// Predictions by trajectory id: one pixel point per predicted frame.
    pub predictions: BTreeMap<String, Vec<[f64; 2]>>,
    /// Trajectories the setting skips, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// Runs an extrapolator on every selected trajectory: the observed annotated points (the
/// setting's observation phase) in, one point per predicted frame out.
pub fn predict(
    data: &Dataset,
    split_name: Option<&str>,
    setting: Setting,
    method: Extrapolator,
) -> Result<BaselineOutput, DatasetError> {
    let mut out = BaselineOutput {
        predictions: BTreeMap::new(),
        skipped: Vec::new(),
    };
    for r in data.select(split_name)? {
        let t = data.load(r, false)?;
        let s = match t.split(setting) {
            Ok(s) => s,
            Err(skip) => {
                out.skipped.push((t.id.to_string(), skip.to_string()));
                continue;
            }
        };
        let observed: Vec<Point> = t
            .pixels(0..s.n_obs)
            .into_iter()
            .map(|p| t.frame.to_normalized(p))
            .collect();
        let mut goals = vec![Point::default(); s.n_pred];
        method
            .extrapolate(&observed, t.frame, &mut goals)
            .map_err(|e| DatasetError::Invalid {
                path: r.labels_path.clone(),
                message: e.to_string(),
            })?;
        let pts = goals
            .into_iter()
            .map(|g| {
                let p = t.frame.to_pixels(g);
                [p.x, p.y]
            })
            .collect();
        out.predictions.insert(t.id.to_string(), pts);
    }
    Ok(out)
}

/// Writes predictions (atomically, pretty JSON) as `{"<patient>/<trajectory>": [[x, y], ...]}`.
pub fn write_predictions(
    path: &Path,
    predictions: &BTreeMap<String, Vec<[f64; 2]>>,
) -> Result<(), DatasetError> {
    write_json(path, predictions)
}

#[cfg(test)]
mod tests {
    use sutureformer_core::metrics::Protocol;

    use super::*;
    use crate::score;

    /// `p/a`: 10 frames at `(10 i, 50)` on a 101x101 frame, keyframes 0, 3, 6, 9 (kf3
    /// observes 0..=6 and predicts 7..=9); `p/b`: two keyframes, which kf3 skips.
    fn dataset(root: &Path) -> Dataset {
        for (t, n, kf) in [("a", 10, "K..K..K..K"), ("b", 4, "K..K")] {
            let entries: Vec<String> = kf
                .bytes()
                .take(n)
                .enumerate()
                .map(|(i, k)| {
                    format!(
                        r#"{{"frame_file": "{i}.png", "pos_x": {}, "pos_y": 50, "is_keyframe": {}, "confidence": 1.0}}"#,
                        10 * i,
                        k == b'K'
                    )
                })
                .collect();
            let dir = root.join("p").join(t);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(
                dir.join(format!("p_{t}_labels.json")),
                format!(
                    r#"{{"width": 101, "height": 101, "labels": [{}]}}"#,
                    entries.join(",")
                ),
            )
            .unwrap();
        }
        Dataset::open(root, None).unwrap()
    }

    fn near(got: &[[f64; 2]], want: &[[f64; 2]]) -> bool {
        got.len() == want.len()
            && got
                .iter()
                .zip(want)
                .all(|(a, b)| (a[0] - b[0]).abs() < 1e-4 && (a[1] - b[1]).abs() < 1e-4)
    }

    #[test]
    fn extrapolators_predict_every_frame_of_the_setting() {
        let d = tempfile::tempdir().unwrap();
        let data = dataset(d.path());
        let hold = predict(&data, None, Setting::Kf3, Extrapolator::Hold).unwrap();
        assert_eq!(hold.predictions.len(), 1);
        assert!(
            near(&hold.predictions["p/a"], &[[60.0, 50.0]; 3]),
            "{hold:?}"
        );
        assert_eq!(hold.skipped.len(), 1);
        assert_eq!(hold.skipped[0].0, "p/b");
        // A straight line at constant speed continues exactly.
        let cv = predict(&data, None, Setting::Kf3, Extrapolator::ConstantVelocity).unwrap();
        assert!(
            near(
                &cv.predictions["p/a"],
                &[[70.0, 50.0], [80.0, 50.0], [90.0, 50.0]]
            ),
            "{cv:?}"
        );
        let q = predict(&data, None, Setting::Kf3, Extrapolator::Quadratic).unwrap();
        assert!(near(&q.predictions["p/a"], &cv.predictions["p/a"]), "{q:?}");
        // kf6 skips both; an unknown split or a split without a definition is refused.
        let none = predict(&data, None, Setting::Kf6, Extrapolator::Hold).unwrap();
        assert!(none.predictions.is_empty() && none.skipped.len() == 2);
        let e = predict(&data, Some("train"), Setting::Kf3, Extrapolator::Hold).unwrap_err();
        assert!(matches!(e, DatasetError::NoSplit { .. }), "{e}");
    }

    #[test]
    fn written_predictions_score_by_hand() {
        let d = tempfile::tempdir().unwrap();
        let data = dataset(d.path());
        let hold = predict(&data, None, Setting::Kf3, Extrapolator::Hold).unwrap();
        let path = d.path().join("out/hold.json");
        write_predictions(&path, &hold.predictions).unwrap();
        let read = score::read_predictions(&path).unwrap();
        assert_eq!(read.len(), 1);
        let got: Vec<[f64; 2]> = read["p/a"].iter().map(|p| [p.x, p.y]).collect();
        assert_eq!(got, hold.predictions["p/a"]);
        // Hold is 10, 20 and 30 px off.
        let r = score::score(&data, None, Setting::Kf3, Protocol::Dense, &read).unwrap();
        assert!((r.scores.ade - 20.0).abs() < 1e-4 && (r.scores.fde - 30.0).abs() < 1e-4);
        let r = score::score(&data, None, Setting::Kf3, Protocol::Keyframe, &read).unwrap();
        assert!((r.scores.ade - 30.0).abs() < 1e-4 && r.scores.fd.is_none());
    }
}
