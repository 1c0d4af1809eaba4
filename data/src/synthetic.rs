//! `sutureformer synth`: a synthetic suturing dataset in the reference layout
//! (data-format.md §1), from a scene distribution and a seed.
//!
//! Each trajectory's nine expert-style keyframes come from the generator; the dense
//! `pos_x/pos_y` are core's spline densification of them (method.md §3), exactly as
//! experts' sparse clicks are densified in the paper; the rendered truth goes into
//! `true_x/true_y` and `tip_visible`; the generator's keyframes are integer pixels (an
//! annotator clicks a pixel), so the labels are exactly `densify` of the keyframes as the
//! file holds them. Next to the labels, [`SCENE_FILE`] holds the scene parameters that
//! shape the trajectory's future ([`sutureformer_synth::SCENE_PARAMETERS`]). Patient `p`
//! lives in folder `{p:03}` and its
//! trajectory `t` in `{t:03}` (both from 0), so a reader can re-render any frame from
//! `dataset.json` (generator name, version, seed, full configuration) bit for bit.
//!
//! Trajectories are generated in parallel; every file is written atomically and the
//! labels file last, so a re-run skips finished trajectories and resumes.

use std::path::{Path, PathBuf};

use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sutureformer_core::geometry::FrameSize;
use sutureformer_synth::{Clip, Generator, SceneConfig};

use crate::atomic::write_atomic;
use crate::dataset::{
    DatasetError, MANIFEST, Manifest, Splits, TrajectoryId, labels_file_name, write_json,
    write_labels,
};
pub use crate::keyframes::clip_labels;

/// The generator name recorded in `dataset.json`.
pub const GENERATOR: &str = "sutureformer-synth";

/// The per-trajectory scene parameters file, next to the labels: a flat JSON object of
/// named numbers, in [`sutureformer_synth::SCENE_PARAMETERS`] order.
pub const SCENE_FILE: &str = "scene.json";

/// A failed `synth` run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    /// Reading or writing the dataset failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The scene configuration is invalid.
    #[error("scene configuration: {0}")]
    Config(String),
    /// The generator failed.
    #[error("trajectory {trajectory}: {message}")]
    Generate {
        /// The trajectory id.
        trajectory: String,
        /// What went wrong.
        message: String,
    },
    /// The output folder holds a different dataset.
    #[error("{}: holds a different dataset ({reason}); choose another --out", path.display())]
    Mismatch {
        /// Its `dataset.json`.
        path: PathBuf,
        /// What differs.
        reason: String,
    },
}

/// Whether to write frame images.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frames {
    /// Labels only; frames are re-rendered on demand from `dataset.json`.
    None,
    /// Real PNG frames next to the labels.
    Png,
}

crate::choices!(Frames { None => "none", Png => "png" });

/// The `generator` entry of `dataset.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeneratorInfo {
    /// Always [`GENERATOR`].
    pub name: String,
    /// The generator crate's version.
    pub version: String,
    /// The seed.
    pub seed: u64,
    /// Number of patients.
    pub patients: u32,
    /// Trajectories per patient.
    pub trajectories_per_patient: u32,
    /// The full scene distribution.
    pub config: SceneConfig,
}

/// Options of a `synth` run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Output root.
    pub out: PathBuf,
    /// Number of patients.
    pub patients: u32,
    /// Trajectories per patient.
    pub trajectories_per_patient: u32,
    /// Seed.
    pub seed: u64,
    /// Scene distribution.
    pub config: SceneConfig,
    /// Whether to write PNG frames.
    pub frames: Frames,
}

/// Reads a scene distribution from TOML (`.toml`) or JSON (anything else); missing fields
/// take their defaults.
pub fn read_config(path: &Path) -> Result<SceneConfig, SynthError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let config: SceneConfig = if path.extension().is_some_and(|e| e == "toml") {
        toml::from_str(&text).map_err(|e| SynthError::Config(format!("{}: {e}", path.display())))?
    } else {
        serde_json::from_str(&text)
            .map_err(|e| SynthError::Config(format!("{}: {e}", path.display())))?
    };
    config
        .validate()
        .map_err(|e| SynthError::Config(format!("{}: {e}", path.display())))?;
    Ok(config)
}

/// The patient split of the paper (35/8/7 of 50 patients) scaled to `patients`: the first
/// patients train, then validation, then test (patients are independent draws).
pub fn split_patients(patients: u32) -> Splits {
    let n = patients as f64;
    let mut val = (n * 8.0 / 50.0).round() as u32;
    let mut test = (n * 7.0 / 50.0).round() as u32;
    if patients >= 3 {
        val = val.max(1);
        test = test.max(1);
    } else {
        val = 0;
        test = patients.min(1);
    }
    let train = patients - val - test;
    let ids = |r: std::ops::Range<u32>| r.map(patient_id).collect::<Vec<_>>();
    Splits {
        train: ids(0..train),
        val: ids(train..train + val),
        test: ids(train + val..patients),
    }
}

/// Folder name of patient `p`.
pub fn patient_id(p: u32) -> String {
    format!("{p:03}")
}

/// Folder name of trajectory `t`.
pub fn trajectory_id(t: u32) -> String {
    format!("{t:03}")
}

/// Parses the generator coordinates `(patient, trajectory)` back from a trajectory id.
pub fn parse_id(id: &TrajectoryId) -> Option<(u32, u32)> {
    Some((id.patient.parse().ok()?, id.trajectory.parse().ok()?))
}

/// The manifest of a synthetic dataset.
pub fn manifest(options: &Options) -> Manifest {
    let info = GeneratorInfo {
        name: GENERATOR.to_string(),
        version: sutureformer_synth::VERSION.to_string(),
        seed: options.seed,
        patients: options.patients,
        trajectories_per_patient: options.trajectories_per_patient,
        config: options.config,
    };
    let mut extra = std::collections::BTreeMap::new();
    extra.insert(
        "generator".to_string(),
        serde_json::to_value(info).unwrap_or(serde_json::Value::Null),
    );
    Manifest {
        format_version: 1,
        name: format!("synthetic-seed{}", options.seed),
        width: options.config.width,
        height: options.config.height,
        split: split_patients(options.patients),
        extra,
    }
}

/// The generator described by a dataset manifest, when the dataset is synthetic.
pub fn generator_of(manifest: &Manifest) -> Option<Result<Generator, SynthError>> {
    let info = manifest.extra.get("generator")?;
    let info: GeneratorInfo = match serde_json::from_value(info.clone()) {
        Ok(i) => i,
        Err(e) => {
            return Some(Err(SynthError::Config(format!(
                "dataset.json generator: {e}"
            ))));
        }
    };
    if info.name != GENERATOR {
        return None;
    }
    if info.version != sutureformer_synth::VERSION {
        return Some(Err(SynthError::Config(format!(
            "dataset.json was made by {GENERATOR} {}, this build has {}: frames would not re-render bit for bit",
            info.version,
            sutureformer_synth::VERSION
        ))));
    }
    Some(Generator::new(info.config, info.seed).map_err(|e| SynthError::Config(e.to_string())))
}

/// The scene parameters of a clip as a flat JSON object, keys in
/// [`sutureformer_synth::SCENE_PARAMETERS`] order.
pub struct SceneJson<'a>(pub &'a [(&'static str, f64)]);

impl Serialize for SceneJson<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (k, v) in self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

/// Writes a clip's [`SCENE_FILE`] (atomically).
pub fn write_scene(path: &Path, clip: &Clip) -> Result<(), DatasetError> {
    let params = clip.scene_parameters();
    if let Some((name, v)) = params.iter().find(|(_, v)| !v.is_finite()) {
        return Err(DatasetError::Invalid {
            path: path.to_path_buf(),
            message: format!("scene parameter {name} is not finite ({v})"),
        });
    }
    write_json(path, &SceneJson(&params))
}

/// Renders frame `f` of a clip as an image.
pub fn render_image(clip: &Clip, f: u32) -> Result<RgbImage, sutureformer_synth::Error> {
    let [w, h] = clip.frame_size();
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    clip.render(f, &mut buf)?;
    Ok(RgbImage::from_raw(w, h, buf).unwrap_or_default())
}

fn png_bytes(img: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
    let mut out = Vec::new();
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Adaptive,
    );
    img.write_with_encoder(enc)?;
    Ok(out)
}

/// Writes an image as PNG, atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<(), DatasetError> {
    let bytes = png_bytes(img).map_err(|e| DatasetError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    write_atomic(path, &bytes)?;
    Ok(())
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Summary {
    /// Trajectories generated in this run.
    pub generated: usize,
    /// Trajectories found finished from an earlier run.
    pub resumed: usize,
}

/// Generates the dataset (resuming an interrupted run); `progress` is called once per
/// finished trajectory.
pub fn generate(options: &Options, progress: &(dyn Fn() + Sync)) -> Result<Summary, SynthError> {
    options
        .config
        .validate()
        .map_err(|e| SynthError::Config(e.to_string()))?;
    let generator = Generator::new(options.config, options.seed)
        .map_err(|e| SynthError::Config(e.to_string()))?;
    let frame = FrameSize::new(options.config.width, options.config.height)
        .map_err(|e| SynthError::Config(e.to_string()))?;
    let m = manifest(options);
    let manifest_path = options.out.join(MANIFEST);
    if manifest_path.exists() {
        let bytes = std::fs::read(&manifest_path).map_err(|source| DatasetError::Io {
            path: manifest_path.clone(),
            source,
        })?;
        let old: Manifest =
            serde_json::from_slice(&bytes).map_err(|source| DatasetError::Json {
                path: manifest_path.clone(),
                source,
            })?;
        if old != m {
            return Err(SynthError::Mismatch {
                path: manifest_path,
                reason: "generator, seed, configuration or counts differ".to_string(),
            });
        }
    } else {
        write_json(&manifest_path, &m)?;
    }
    let jobs: Vec<(u32, u32)> = (0..options.patients)
        .flat_map(|p| (0..options.trajectories_per_patient).map(move |t| (p, t)))
        .collect();
    let results = jobs
        .par_iter()
        .map(|&(p, t)| {
            let r = trajectory(&generator, frame, options, p, t);
            progress();
            r
        })
        .collect::<Result<Vec<bool>, SynthError>>()?;
    let generated = results.iter().filter(|&&g| g).count();
    Ok(Summary {
        generated,
        resumed: results.len() - generated,
    })
}

/// Whether `path` is a JSON document that parses (a truncated one does not).
fn json_is_whole(path: &Path) -> bool {
    std::fs::read(path)
        .ok()
        .is_some_and(|b| serde_json::from_slice::<serde::de::IgnoredAny>(&b).is_ok())
}

/// Whether `path` is a PNG that ends with its `IEND` chunk (what a truncated one lacks);
/// reads its first 8 and last 12 bytes only.
fn png_is_whole(path: &Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    const IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];
    let check = || -> std::io::Result<bool> {
        let mut f = std::fs::File::open(path)?;
        let (mut head, mut tail) = ([0u8; 8], [0u8; 12]);
        f.read_exact(&mut head)?;
        f.seek(SeekFrom::End(-12))?;
        f.read_exact(&mut tail)?;
        Ok(head == SIGNATURE && tail == IEND)
    };
    check().unwrap_or(false)
}

/// Generates one trajectory unless it is finished (its labels, scene file and frames all
/// there and whole); returns whether it did.
fn trajectory(
    generator: &Generator,
    frame: FrameSize,
    options: &Options,
    p: u32,
    t: u32,
) -> Result<bool, SynthError> {
    let id = TrajectoryId {
        patient: patient_id(p),
        trajectory: trajectory_id(t),
    };
    let dir = options.out.join(&id.patient).join(&id.trajectory);
    let labels_path = dir.join(labels_file_name(&id));
    // Finished: every file there and whole (a file cut short by a crash or a full disk
    // outside our atomic writes is made again). Without frames, the JSON files tell it
    // before any clip is made.
    let json_whole = json_is_whole(&labels_path) && json_is_whole(&dir.join(SCENE_FILE));
    if json_whole && options.frames == Frames::None {
        return Ok(false);
    }
    let clip = generator.clip(p, t);
    let labels = clip_labels(&clip, frame).map_err(|e| SynthError::Generate {
        trajectory: id.to_string(),
        message: e.to_string(),
    })?;
    if json_whole
        && labels
            .iter()
            .all(|l| png_is_whole(&dir.join(&l.frame_file)))
    {
        return Ok(false);
    }
    if options.frames == Frames::Png {
        for l in &labels {
            let path = dir.join(&l.frame_file);
            if png_is_whole(&path) {
                continue;
            }
            let img = render_image(&clip, l.frame_index.unwrap_or(0)).map_err(|e| {
                SynthError::Generate {
                    trajectory: id.to_string(),
                    message: e.to_string(),
                }
            })?;
            write_png(&path, &img)?;
        }
    }
    write_scene(&dir.join(SCENE_FILE), &clip)?;
    write_labels(&labels_path, frame, &labels)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use sutureformer_synth::CountInterval;

    use super::*;
    use crate::dataset::{Dataset, png_size};

    fn tiny() -> SceneConfig {
        SceneConfig {
            width: 160,
            height: 120,
            frames: CountInterval::new(20, 24),
            ..SceneConfig::default()
        }
    }

    fn options(out: &Path, seed: u64, frames: Frames) -> Options {
        Options {
            out: out.to_path_buf(),
            patients: 2,
            trajectories_per_patient: 2,
            seed,
            config: tiny(),
            frames,
        }
    }

    fn ids(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }

    #[test]
    fn the_papers_split_scales_to_any_patient_count() {
        let s = split_patients(50);
        assert_eq!((s.train.len(), s.val.len(), s.test.len()), (35, 8, 7));
        assert_eq!(
            (&s.train[0][..], &s.val[0][..], &s.test[6][..]),
            ("000", "035", "049")
        );
        // 10: val round(1.6) = 2, test round(1.4) = 1.
        let s = split_patients(10);
        assert_eq!(ids(&s.val), ["007", "008"]);
        assert_eq!(ids(&s.test), ["009"]);
        assert_eq!(s.train.len(), 7);
        // From 3 patients on, val and test have at least one each.
        let s = split_patients(3);
        assert_eq!(
            (ids(&s.train), ids(&s.val), ids(&s.test)),
            (vec!["000"], vec!["001"], vec!["002"])
        );
        // Fewer: no validation patient, one test patient.
        let s = split_patients(2);
        assert_eq!(
            (ids(&s.train), ids(&s.val), ids(&s.test)),
            (vec!["000"], vec![], vec!["001"])
        );
        let s = split_patients(1);
        assert_eq!(
            (s.train.len(), s.val.len(), ids(&s.test)),
            (0, 0, vec!["000"])
        );
        assert_eq!(split_patients(0), Splits::default());
    }

    #[test]
    fn ids_name_generator_coordinates_and_parse_back() {
        assert_eq!(
            (patient_id(7), trajectory_id(12)),
            ("007".to_string(), "012".to_string())
        );
        assert_eq!(patient_id(1234), "1234");
        let id = |p: &str, t: &str| TrajectoryId {
            patient: p.into(),
            trajectory: t.into(),
        };
        assert_eq!(parse_id(&id("007", "012")), Some((7, 12)));
        assert_eq!(parse_id(&id("clip", "000")), None);
        assert_eq!(parse_id(&id("001", "-1")), None);
        assert_eq!("png".parse::<Frames>(), Ok(Frames::Png));
        assert_eq!("none".parse::<Frames>(), Ok(Frames::None));
        let e = "jpeg".parse::<Frames>().unwrap_err();
        assert_eq!(e, "\"jpeg\": expected one of none, png");
        for f in [Frames::None, Frames::Png] {
            assert_eq!(f.name().parse::<Frames>(), Ok(f));
        }
    }

    #[test]
    fn the_manifest_describes_its_generator() {
        let d = tempfile::tempdir().unwrap();
        let m = manifest(&options(d.path(), 9, Frames::None));
        assert_eq!(m.name, "synthetic-seed9");
        assert_eq!((m.width, m.height, m.format_version), (160, 120, 1));
        assert_eq!(m.split, split_patients(2));
        let g = generator_of(&m).unwrap().unwrap();
        assert_eq!((g.seed(), *g.config()), (9, tiny()));

        let mut other = m.clone();
        other.extra.get_mut("generator").unwrap()["name"] = "someone-else".into();
        assert!(generator_of(&other).is_none());
        let mut old = m.clone();
        old.extra.get_mut("generator").unwrap()["version"] = "0.0.0-old".into();
        let e = generator_of(&old).unwrap().unwrap_err().to_string();
        assert!(e.contains("0.0.0-old") && e.contains("bit for bit"), "{e}");
        let mut broken = m.clone();
        broken
            .extra
            .insert("generator".into(), serde_json::json!({"seed": "x"}));
        assert!(matches!(
            generator_of(&broken),
            Some(Err(SynthError::Config(_)))
        ));
        let mut none = m;
        none.extra.clear();
        assert!(generator_of(&none).is_none());
    }

    #[test]
    fn configs_read_from_toml_or_json_with_defaults() {
        let d = tempfile::tempdir().unwrap();
        let toml_path = d.path().join("scene.toml");
        std::fs::write(&toml_path, "width = 160\nheight = 120\n").unwrap();
        let c = read_config(&toml_path).unwrap();
        assert_eq!(
            c,
            SceneConfig {
                width: 160,
                height: 120,
                ..SceneConfig::default()
            }
        );
        let json_path = d.path().join("scene.json");
        std::fs::write(&json_path, r#"{"fps": 25.0}"#).unwrap();
        assert_eq!(read_config(&json_path).unwrap().fps, 25.0);
        // Out of the domain, unparsable, missing: each names the file.
        std::fs::write(&json_path, r#"{"width": 10}"#).unwrap();
        let e = read_config(&json_path).unwrap_err();
        assert!(
            matches!(&e, SynthError::Config(m) if m.contains("scene.json")),
            "{e}"
        );
        std::fs::write(&toml_path, "width = \"wide\"").unwrap();
        let e = read_config(&toml_path).unwrap_err();
        assert!(
            matches!(&e, SynthError::Config(m) if m.contains("scene.toml")),
            "{e}"
        );
        let e = read_config(&d.path().join("none.toml")).unwrap_err();
        assert!(
            matches!(&e, SynthError::Dataset(DatasetError::Io { path, .. }) if path.ends_with("none.toml")),
            "{e}"
        );
    }

    #[test]
    fn scene_json_keeps_the_parameter_order() {
        let params = [("zeta", 1.5), ("alpha", -2.0)];
        assert_eq!(
            serde_json::to_string(&SceneJson(&params)).unwrap(),
            r#"{"zeta":1.5,"alpha":-2.0}"#
        );
    }

    #[test]
    fn generate_writes_the_layout_and_resumes() {
        let d = tempfile::tempdir().unwrap();
        let opts = options(d.path(), 3, Frames::None);
        let calls = AtomicUsize::new(0);
        let progress = || {
            calls.fetch_add(1, Ordering::Relaxed);
        };
        let s = generate(&opts, &progress).unwrap();
        assert_eq!(
            s,
            Summary {
                generated: 4,
                resumed: 0
            }
        );
        assert_eq!(calls.load(Ordering::Relaxed), 4);

        let data = Dataset::open(d.path(), None).unwrap();
        assert_eq!(data.manifest(), Some(&manifest(&opts)));
        let found: Vec<String> = data
            .trajectories()
            .iter()
            .map(|t| t.id.to_string())
            .collect();
        assert_eq!(found, ["000/000", "000/001", "001/000", "001/001"]);
        let generator = Generator::new(tiny(), 3).unwrap();
        let frame = FrameSize::new(160, 120).unwrap();
        for r in data.trajectories() {
            let t = data.load(r, false).unwrap();
            let (p, k) = parse_id(&r.id).unwrap();
            let clip = generator.clip(p, k);
            assert_eq!(t.frame, frame);
            assert_eq!(t.labels, clip_labels(&clip, frame).unwrap());
            assert!((20..=24).contains(&t.labels.len()));
            // No frames were written; scene.json holds the clip's parameters in order.
            assert!(!r.dir.join(&t.labels[0].frame_file).exists());
            let text = std::fs::read_to_string(r.dir.join(SCENE_FILE)).unwrap();
            let scene: serde_json::Value = serde_json::from_str(&text).unwrap();
            let params = clip.scene_parameters();
            assert_eq!(scene.as_object().unwrap().len(), params.len());
            let mut at = 0;
            for (k, v) in params {
                assert_eq!(scene[k].as_f64(), Some(v), "{k}");
                let pos = text.find(&format!("\"{k}\":")).unwrap();
                assert!(pos >= at, "{k} out of order in {text}");
                at = pos;
            }
        }

        // A re-run finds everything done; a removed labels file is made again.
        let before = std::fs::read(&data.trajectories()[2].labels_path).unwrap();
        assert_eq!(
            generate(&opts, &|| {}).unwrap(),
            Summary {
                generated: 0,
                resumed: 4
            }
        );
        std::fs::remove_file(&data.trajectories()[2].labels_path).unwrap();
        assert_eq!(
            generate(&opts, &|| {}).unwrap(),
            Summary {
                generated: 1,
                resumed: 3
            }
        );
        assert_eq!(
            std::fs::read(&data.trajectories()[2].labels_path).unwrap(),
            before
        );

        // Another seed into the same folder is refused naming dataset.json.
        let e = generate(&options(d.path(), 4, Frames::None), &|| {}).unwrap_err();
        assert!(
            matches!(&e, SynthError::Mismatch { path, .. } if path == &d.path().join(MANIFEST)),
            "{e}"
        );
    }

    #[test]
    fn invalid_configurations_are_refused_before_writing() {
        let d = tempfile::tempdir().unwrap();
        let mut opts = options(&d.path().join("out"), 3, Frames::None);
        opts.config.width = 10;
        let e = generate(&opts, &|| {}).unwrap_err();
        assert!(matches!(e, SynthError::Config(_)), "{e}");
        assert!(!d.path().join("out").exists());
    }

    #[test]
    fn png_frames_are_the_rendered_frames() {
        let d = tempfile::tempdir().unwrap();
        let mut opts = options(d.path(), 5, Frames::Png);
        opts.patients = 1;
        opts.trajectories_per_patient = 1;
        generate(&opts, &|| {}).unwrap();
        let data = Dataset::open(d.path(), None).unwrap();
        let r = &data.trajectories()[0];
        // Every frame file exists with the right size.
        let t = data.load(r, true).unwrap();
        let clip = Generator::new(tiny(), 5).unwrap().clip(0, 0);
        for (i, l) in t.labels.iter().enumerate() {
            assert_eq!(l.frame_index, Some(i as u32));
        }
        let last = t.labels.len() - 1;
        let path = r.dir.join(&t.labels[last].frame_file);
        assert_eq!(png_size(&path).unwrap(), (160, 120));
        let decoded = image::open(&path).unwrap().into_rgb8();
        let rendered = render_image(&clip, last as u32).unwrap();
        assert_eq!(rendered.dimensions(), (160, 120));
        assert_eq!(decoded, rendered);
        // write_png round trips an image exactly.
        let out = d.path().join("copy/frame.png");
        write_png(&out, &rendered).unwrap();
        assert_eq!(image::open(&out).unwrap().into_rgb8(), rendered);
    }

    #[test]
    fn a_truncated_file_is_made_again_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let options = Options {
            out: dir.path().join("d"),
            patients: 1,
            trajectories_per_patient: 1,
            seed: 5,
            config: SceneConfig {
                width: 160,
                height: 120,
                ..SceneConfig::default()
            },
            frames: Frames::Png,
        };
        generate(&options, &|| {}).unwrap();
        let t = options.out.join("000/000");
        let labels = t.join("000_000_labels.json");
        let png = t.join("000003.png");
        let scene = t.join(SCENE_FILE);
        let whole: Vec<Vec<u8>> = [&labels, &png, &scene]
            .iter()
            .map(|p| std::fs::read(p).unwrap())
            .collect();
        for (i, path) in [&labels, &png, &scene].into_iter().enumerate() {
            let bytes = &whole[i];
            std::fs::write(path, &bytes[..bytes.len() * 2 / 3]).unwrap();
            let s = generate(&options, &|| {}).unwrap();
            assert_eq!((s.generated, s.resumed), (1, 0), "{}", path.display());
            for (p, w) in [&labels, &png, &scene].iter().zip(&whole) {
                assert_eq!(&std::fs::read(p).unwrap(), w, "{}", p.display());
            }
        }
        // Whole files: nothing to do.
        let s = generate(&options, &|| {}).unwrap();
        assert_eq!((s.generated, s.resumed), (0, 1));
        assert!(!png_is_whole(&t.join("missing.png")));
    }
}
