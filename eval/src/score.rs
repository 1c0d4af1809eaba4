//! `sutureformer score`: scores predictions of any method on a dataset with our protocol
//! (method.md §2, §10).
//!
//! Predictions are `{"<patient>/<trajectory>": [[x, y], ...]}` in pixels, one point per
//! predicted frame of the setting, in order.
//!
//! ADE and FDE are averaged over every scored trajectory (`n`), FD over those with at
//! least two scored frames (`fd_n`; method.md §10), and the report says both counts.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::Value;
use sutureformer_core::geometry::PixelPoint;
use sutureformer_core::metrics::{self, Aggregate, Mean, Protocol};
use sutureformer_core::split::Setting;

use sutureformer_data::dataset::{Dataset, DatasetError, Trajectory};

/// A failed scoring run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScoreError {
    /// The dataset is invalid.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The predictions file is invalid.
    #[error("{}: {message}", path.display())]
    Predictions {
        /// The predictions file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A trajectory that the setting scores has no prediction.
    #[error("no prediction for trajectory {trajectory} (the setting predicts {expected} frames)")]
    Missing {
        /// The trajectory id.
        trajectory: String,
        /// How many points it needs.
        expected: usize,
    },
    /// A prediction has the wrong number of points.
    #[error(
        "prediction for trajectory {trajectory} has {found} points, the setting predicts {expected} frames"
    )]
    WrongLength {
        /// The trajectory id.
        trajectory: String,
        /// How many points it needs.
        expected: usize,
        /// How many it has.
        found: usize,
    },
    /// Every selected trajectory was skipped.
    #[error("nothing to score: all {skipped} selected trajectories were skipped")]
    Nothing {
        /// How many were skipped.
        skipped: usize,
    },
}

/// Predictions read from a file, by trajectory id.
pub type Predictions = BTreeMap<String, Vec<PixelPoint>>;

/// Reads a predictions file, checking every point.
pub fn read_predictions(path: &Path) -> Result<Predictions, ScoreError> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_predictions(&bytes, path)
}

/// Parses the bytes of a predictions file (`path` names it in errors), checking every
/// point: what [`read_predictions`] does once the file is read.
pub fn parse_predictions(bytes: &[u8], path: &Path) -> Result<Predictions, ScoreError> {
    let bad = |message: String| ScoreError::Predictions {
        path: path.to_path_buf(),
        message,
    };
    let doc: Value = serde_json::from_slice(bytes).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    let obj = doc.as_object().ok_or_else(|| {
        bad("expected an object {\"<patient>/<trajectory>\": [[x, y], ...]}".into())
    })?;
    let mut out = Predictions::new();
    for (key, v) in obj {
        let pts = v
            .as_array()
            .ok_or_else(|| bad(format!("{key}: expected an array of [x, y] points")))?;
        let mut parsed = Vec::with_capacity(pts.len());
        for (i, p) in pts.iter().enumerate() {
            let xy = p
                .as_array()
                .filter(|a| a.len() == 2)
                .and_then(|a| Some((a[0].as_f64()?, a[1].as_f64()?)));
            match xy {
                Some((x, y)) if x.is_finite() && y.is_finite() => {
                    parsed.push(PixelPoint::new(x, y))
                }
                _ => {
                    return Err(bad(format!(
                        "{key}: point {i} is not [x, y] with finite numbers (got {p})"
                    )));
                }
            }
        }
        out.insert(key.clone(), parsed);
    }
    Ok(out)
}

/// What a scoring run found.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Mean scores over the scored trajectories (ADE and FDE over all `n` of them, FD over
    /// the `fd_n` with at least two scored frames), with both counts.
    pub scores: Mean,
    /// Number of selected trajectories skipped, with the reasons (trajectory id, reason).
    pub skipped: Vec<(String, String)>,
    /// Predictions for trajectories that were not scored (not selected or skipped).
    pub unused_predictions: usize,
}

/// The ground truth of a trajectory's predicted frames under a setting.
pub struct Target {
    /// Ground truth of the predicted frames, pixels.
    pub truth: Vec<PixelPoint>,
    /// Keyframe flags of the predicted frames.
    pub is_keyframe: Vec<bool>,
}

/// The predicted part of a trajectory under a setting, or the reason it is skipped.
pub fn target(t: &Trajectory, setting: Setting) -> Result<Target, String> {
    let s = t.split(setting).map_err(|e| e.to_string())?;
    Ok(Target {
        truth: t.pixels(s.n_obs..s.len()),
        is_keyframe: t.labels[s.n_obs..].iter().map(|l| l.is_keyframe).collect(),
    })
}

/// Scores `predictions` on the selected trajectories of `data`.
pub fn score(
    data: &Dataset,
    split_name: Option<&str>,
    setting: Setting,
    protocol: Protocol,
    predictions: &Predictions,
) -> Result<Report, ScoreError> {
    let mut agg = Aggregate::new();
    let mut skipped = Vec::new();
    let mut used = 0;
    let mut row = Vec::new();
    for r in data.select(split_name)? {
        let t = data.load(r, false)?;
        let key = t.id.to_string();
        let target = match target(&t, setting) {
            Ok(x) => x,
            Err(reason) => {
                skipped.push((key, reason));
                continue;
            }
        };
        if protocol == Protocol::Keyframe && !target.is_keyframe.contains(&true) {
            skipped.push((key, "no predicted frame is a keyframe".to_string()));
            continue;
        }
        let n = target.truth.len();
        let pred = predictions.get(&key).ok_or_else(|| ScoreError::Missing {
            trajectory: key.clone(),
            expected: n,
        })?;
        if pred.len() != n {
            return Err(ScoreError::WrongLength {
                trajectory: key,
                expected: n,
                found: pred.len(),
            });
        }
        used += 1;
        row.resize(n, 0.0);
        let s = metrics::score(pred, &target.truth, &target.is_keyframe, protocol, &mut row)
            .map_err(|e| ScoreError::Predictions {
                path: PathBuf::from(&key),
                message: e.to_string(),
            })?;
        agg.push(s);
    }
    let scores = agg.mean().ok_or(ScoreError::Nothing {
        skipped: skipped.len(),
    })?;
    Ok(Report {
        scores,
        skipped,
        unused_predictions: predictions.len() - used,
    })
}

/// Output formats of a report (and of `eval`'s table, [`crate::evaluate::Format`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Format {
    /// A Markdown table for people.
    #[default]
    Table,
    /// One JSON object `{"ade", "fde", "fd", "fd_n", "n", "skipped"}`; `fd` is `null` when
    /// no trajectory has a Fréchet distance.
    Json,
    /// A CSV header `ade,fde,fd,fd_n,n,skipped` and one row (`fd` empty when absent).
    Csv,
}

sutureformer_data::choices!(Format { Table => "table", Json => "json", Csv => "csv" });

impl Report {
    /// Renders the report. `fd_n` is the number of trajectories FD's mean covers (those
    /// with at least two scored frames), `n` the number ADE's and FDE's cover.
    pub fn render(&self, format: Format, setting: Setting, protocol: Protocol) -> String {
        let s = &self.scores;
        match format {
            Format::Json => {
                let v = serde_json::json!({
                    "ade": s.ade,
                    "fde": s.fde,
                    "fd": s.fd,
                    "fd_n": s.fd_n,
                    "n": s.n,
                    "skipped": self.skipped.len(),
                });
                format!("{v}\n")
            }
            Format::Csv => format!(
                "ade,fde,fd,fd_n,n,skipped\n{},{},{},{},{},{}\n",
                s.ade,
                s.fde,
                s.fd.map(|fd| fd.to_string()).unwrap_or_default(),
                s.fd_n,
                s.n,
                self.skipped.len()
            ),
            Format::Table => {
                let mut out = format!("setting {setting}, protocol {protocol} (pixels)\n\n");
                out.push_str(
                    "| ADE | FDE | FD | FD n | n | skipped |\n|---:|---:|---:|---:|---:|---:|\n",
                );
                let fd =
                    s.fd.map(|fd| format!("{fd:.2}"))
                        .unwrap_or_else(|| "-".into());
                let _ = writeln!(
                    out,
                    "| {:.2} | {:.2} | {fd} | {} | {} | {} |",
                    s.ade,
                    s.fde,
                    s.fd_n,
                    s.n,
                    self.skipped.len()
                );
                if s.fd_n < s.n {
                    let _ = writeln!(
                        out,
                        "\nFD covers the {} of {} trajectories with at least two scored frames.",
                        s.fd_n, s.n
                    );
                }
                out
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes a labels file of the tips `(x, y)` with keyframe flags `kf` (`K` or `.`)
    /// for trajectory `patient/trajectory` on a 101x101 frame.
    fn put(root: &Path, id: &str, tips: &[(i64, i64)], kf: &str) {
        let (p, t) = id.split_once('/').unwrap();
        let entries: Vec<String> = tips
            .iter()
            .zip(kf.bytes())
            .enumerate()
            .map(|(i, ((x, y), k))| {
                format!(
                    r#"{{"frame_file": "{i}.png", "pos_x": {x}, "pos_y": {y}, "is_keyframe": {}, "confidence": 1.0}}"#,
                    k == b'K'
                )
            })
            .collect();
        let dir = root.join(p).join(t);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join(format!("{p}_{t}_labels.json")),
            format!(
                r#"{{"width": 101, "height": 101, "labels": [{}]}}"#,
                entries.join(",")
            ),
        )
        .unwrap();
    }

    /// `p/a`: 10 frames at `(10 i, 50)`, keyframes 0, 3, 6, 9 (kf3 predicts frames 7..=9,
    /// the last a keyframe); `p/b`: two keyframes (skipped); `q/c`: 5 keyframes at
    /// `(10 i, 20)` (kf3 predicts frames 3 and 4). Split: train `p`, test `q`.
    fn dataset(root: &Path) -> Dataset {
        let line = |n: i64, y| (0..n).map(|i| (10 * i, y)).collect::<Vec<_>>();
        put(root, "p/a", &line(10, 50), "K..K..K..K");
        put(root, "p/b", &line(4, 50), "K..K");
        put(root, "q/c", &line(5, 20), "KKKKK");
        std::fs::write(
            root.join("dataset.json"),
            r#"{"format_version": 1, "name": "hand", "width": 101, "height": 101,
                "split": {"train": ["p"], "val": [], "test": ["q"]}}"#,
        )
        .unwrap();
        Dataset::open(root, None).unwrap()
    }

    fn points(v: &[(f64, f64)]) -> Vec<PixelPoint> {
        v.iter().map(|&(x, y)| PixelPoint::new(x, y)).collect()
    }

    fn predictions() -> Predictions {
        Predictions::from([
            // Errors 3, 4 and 6 px.
            (
                "p/a".to_string(),
                points(&[(70.0, 53.0), (80.0, 46.0), (90.0, 56.0)]),
            ),
            ("q/c".to_string(), points(&[(30.0, 20.0), (40.0, 20.0)])),
            ("z/unused".to_string(), points(&[(0.0, 0.0)])),
        ])
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn scores_by_hand_under_both_protocols() {
        let d = tempfile::tempdir().unwrap();
        let data = dataset(d.path());
        let p = predictions();
        let dense = score(&data, None, Setting::Kf3, Protocol::Dense, &p).unwrap();
        // p/a: ADE 13/3, FDE 6, FD 6 (the last pair); q/c: all 0.
        let s = dense.scores;
        assert!(close(s.ade, 13.0 / 6.0) && close(s.fde, 3.0), "{s:?}");
        assert_eq!((s.fd, s.n, s.fd_n), (Some(3.0), 2, 2));
        assert_eq!(dense.skipped.len(), 1);
        assert_eq!(dense.skipped[0].0, "p/b");
        assert!(
            dense.skipped[0].1.contains("the setting needs 4"),
            "{:?}",
            dense.skipped
        );
        assert_eq!(dense.unused_predictions, 1);
        // Keyframe: p/a scores frame 9 only (6 px, no FD); q/c both frames.
        let kf = score(&data, None, Setting::Kf3, Protocol::Keyframe, &p).unwrap();
        let s = kf.scores;
        assert!(close(s.ade, 3.0) && close(s.fde, 3.0), "{s:?}");
        assert_eq!((s.fd, s.n, s.fd_n), (Some(0.0), 2, 1));
        // Only the test split: the other predictions are unused.
        let test = score(&data, Some("test"), Setting::Kf3, Protocol::Dense, &p).unwrap();
        assert_eq!(
            (test.scores.n, test.scores.ade, test.unused_predictions),
            (1, 0.0, 2)
        );
        // The target of p/a.
        let t = data.load(&data.trajectories()[0], false).unwrap();
        let target = target(&t, Setting::Kf3).unwrap();
        assert_eq!(
            target.truth,
            points(&[(70.0, 50.0), (80.0, 50.0), (90.0, 50.0)])
        );
        assert_eq!(target.is_keyframe, [false, false, true]);
        assert!(super::target(&t, Setting::Kf6).is_err());
    }

    #[test]
    fn missing_short_and_unscorable_predictions_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let data = dataset(d.path());
        let mut p = predictions();
        p.remove("q/c");
        let e = score(&data, None, Setting::Kf3, Protocol::Dense, &p).unwrap_err();
        assert!(
            matches!(&e, ScoreError::Missing { trajectory, expected: 2 } if trajectory == "q/c"),
            "{e}"
        );
        p.insert("q/c".into(), points(&[(1.0, 1.0)]));
        let e = score(&data, None, Setting::Kf3, Protocol::Dense, &p).unwrap_err();
        assert!(
            matches!(&e, ScoreError::WrongLength { trajectory, expected: 2, found: 1 } if trajectory == "q/c"),
            "{e}"
        );
        // kf6 skips every trajectory.
        let e = score(&data, None, Setting::Kf6, Protocol::Dense, &p).unwrap_err();
        assert!(matches!(e, ScoreError::Nothing { skipped: 3 }), "{e}");
        let e = score(&data, Some("dev"), Setting::Kf3, Protocol::Dense, &p).unwrap_err();
        assert!(
            matches!(e, ScoreError::Dataset(DatasetError::UnknownSplit { .. })),
            "{e}"
        );
    }

    #[test]
    fn read_predictions_checks_every_point_and_names_the_entry() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("pred.json");
        std::fs::write(&path, r#"{"p/a": [[1, 2.5], [3e2, -4]], "q/c": []}"#).unwrap();
        let p = read_predictions(&path).unwrap();
        assert_eq!(p["p/a"], points(&[(1.0, 2.5), (300.0, -4.0)]));
        assert!(p["q/c"].is_empty());
        let refusal = |text: &str| {
            std::fs::write(&path, text).unwrap();
            match read_predictions(&path).unwrap_err() {
                ScoreError::Predictions { path: p, message } => {
                    assert_eq!(p, path);
                    message
                }
                other => panic!("{other}"),
            }
        };
        assert!(refusal("[[1, 2]]").starts_with("expected an object"));
        assert_eq!(
            refusal(r#"{"p/a": {"x": 1}}"#),
            "p/a: expected an array of [x, y] points"
        );
        assert_eq!(
            refusal(r#"{"p/a": [[1, 2], [3]]}"#),
            "p/a: point 1 is not [x, y] with finite numbers (got [3])"
        );
        assert_eq!(
            refusal(r#"{"ok": [[0, 0]], "p/b": [[1, "2"]]}"#),
            r#"p/b: point 0 is not [x, y] with finite numbers (got [1,"2"])"#
        );
        assert!(refusal(r#"{"p/a": [[1, 2, 3]]}"#).contains("point 0"));
        assert!(refusal(r#"{"p/a": [null]}"#).contains("point 0"));
        std::fs::write(&path, "{").unwrap();
        let e = read_predictions(&path).unwrap_err();
        assert!(
            matches!(&e, ScoreError::Dataset(DatasetError::Json { path: p, .. }) if p == &path),
            "{e}"
        );
        let e = read_predictions(&d.path().join("none.json")).unwrap_err();
        assert!(
            matches!(e, ScoreError::Dataset(DatasetError::Io { .. })),
            "{e}"
        );
    }

    fn report(fd: Option<f64>, fd_n: usize) -> Report {
        Report {
            scores: Mean {
                ade: 1.234,
                fde: 5.0,
                fd,
                n: 3,
                fd_n,
            },
            skipped: vec![("p/b".into(), "too few".into())],
            unused_predictions: 0,
        }
    }

    #[test]
    fn reports_render_in_every_format() {
        let r = report(Some(2.5), 3);
        let (k, p) = (Setting::Kf3, Protocol::Keyframe);
        let json = r.render(Format::Json, k, p);
        assert!(json.ends_with("}\n"), "{json}");
        assert_eq!(
            serde_json::from_str::<Value>(&json).unwrap(),
            serde_json::json!({"ade": 1.234, "fde": 5.0, "fd": 2.5, "fd_n": 3, "n": 3, "skipped": 1})
        );
        assert_eq!(
            r.render(Format::Csv, k, p),
            "ade,fde,fd,fd_n,n,skipped\n1.234,5,2.5,3,3,1\n"
        );
        assert_eq!(
            r.render(Format::Table, k, p),
            "setting kf3, protocol keyframe (pixels)\n\n\
             | ADE | FDE | FD | FD n | n | skipped |\n|---:|---:|---:|---:|---:|---:|\n\
             | 1.23 | 5.00 | 2.50 | 3 | 3 | 1 |\n"
        );
        // Without FD: null, empty, a dash and the coverage note.
        let r = report(None, 0);
        assert!(r.render(Format::Json, k, p).contains("\"fd\":null"));
        assert_eq!(
            r.render(Format::Csv, k, p),
            "ade,fde,fd,fd_n,n,skipped\n1.234,5,,0,3,1\n"
        );
        let table = r.render(Format::Table, Setting::Kf6, Protocol::Dense);
        assert!(table.starts_with("setting kf6, protocol dense"), "{table}");
        assert!(table.contains("| 1.23 | 5.00 | - | 0 | 3 | 1 |"), "{table}");
        assert!(
            table.ends_with(
                "\nFD covers the 0 of 3 trajectories with at least two scored frames.\n"
            ),
            "{table}"
        );
        for f in [Format::Table, Format::Json, Format::Csv] {
            assert_eq!(f.name().parse::<Format>(), Ok(f));
        }
        assert_eq!(
            "xml".parse::<Format>().unwrap_err(),
            "\"xml\": expected one of table, json, csv"
        );
    }
}
