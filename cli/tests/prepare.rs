//! `prepare` round trip: shards read back with the safetensors crate equal a recomputation
//! made here from the labels the test wrote and the pixel formula of its PNG frames — RGB
//! crops, guidance channels (an independent drawing with a real 3×3 maximum filter), the
//! observation stride and `obs_frame_index`, coordinates, expert actions, magnitudes and
//! rewards (core's `reward` called directly, plus the formulas of method.md §8 written out
//! here) and every extrapolator's guidance (core's `extrapolate` called directly, hold and
//! constant velocity written out here). Nothing is compared with `prepare::record`, the
//! function under test.

use std::collections::BTreeMap;
use std::path::Path;

use assert_cmd::Command;
use safetensors::SafeTensors;
use serde_json::{Value, json};
use sutureformer_core::annotate::Keyframe;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::reward::{Transition, expert_transitions};
use sutureformer_core::split::Setting;
use sutureformer_data::dataset::{Dataset, Label, TrajectoryId, labels_file_name, write_labels};
use sutureformer_data::frames::PngFrames;
use sutureformer_data::keyframes::densify_labels;
use sutureformer_data::shards::{self as prepare, Index, META_KEY, Options, ShardMeta};

const W: u32 = 200;
const H: u32 = 150;

fn pixel(x: u32, y: u32, seed: u32) -> [u8; 3] {
    [
        (x * 7 + seed) as u8,
        (y * 5 + seed) as u8,
        (x + y + 3 * seed) as u8,
    ]
}

/// Keyframe `i` sits at frame `3 i + i / 2` (0, 3, 7, 10, 14, 17, 21, 24, 28): uneven
/// spacing, so that the last observed frame of kf6 (17) and kf3 (7) is off a stride of 3.
fn write_trajectory(
    root: &Path,
    patient: &str,
    trajectory: &str,
    seed: u32,
    n_keys: usize,
) -> Vec<Label> {
    let frame = FrameSize::new(W, H).unwrap();
    let keys: Vec<Keyframe> = (0..n_keys)
        .map(|i| Keyframe {
            frame_index: (3 * i + i / 2) as u32,
            x: 10.0 + 21.0 * i as f64 + seed as f64,
            y: 140.0 - 15.0 * i as f64,
        })
        .collect();
    let labels = densify_labels(frame, &keys).unwrap();
    let id = TrajectoryId {
        patient: patient.into(),
        trajectory: trajectory.into(),
    };
    let dir = root.join(patient).join(trajectory);
    write_labels(&dir.join(labels_file_name(&id)), frame, &labels).unwrap();
    for (i, l) in labels.iter().enumerate() {
        let img = image::RgbImage::from_fn(W, H, |x, y| image::Rgb(pixel(x, y, seed + i as u32)));
        img.save(dir.join(&l.frame_file)).unwrap();
    }
    labels
}

/// What the test wrote: the labels and the frame seed of each trajectory.
type Written = BTreeMap<String, (Vec<Label>, u32)>;

fn dataset() -> (tempfile::TempDir, Written) {
    let d = tempfile::tempdir().unwrap();
    let m = json!({"format_version": 1, "name": "prep", "width": W, "height": H,
        "split": {"train": ["001", "002"], "val": [], "test": ["003"]}});
    std::fs::write(d.path().join("dataset.json"), m.to_string()).unwrap();
    let mut written = Written::new();
    for (p, t, seed, n) in [
        ("001", "001", 0, 9),
        ("001", "002", 1, 9),
        ("002", "001", 2, 5), // skipped by kf6
        ("002", "002", 3, 9),
        ("003", "001", 4, 9),
    ] {
        let labels = write_trajectory(d.path(), p, t, seed, n);
        written.insert(format!("{p}/{t}"), (labels, seed));
    }
    (d, written)
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn i64s(b: &[u8]) -> Vec<i64> {
    b.chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// The observation length under a setting: up to and including the K-th keyframe.
fn n_obs(labels: &[Label], setting: Setting) -> usize {
    let k = match setting {
        Setting::Kf6 => 6,
        Setting::Kf3 => 3,
    };
    labels
        .iter()
        .enumerate()
        .filter(|(_, l)| l.is_keyframe)
        .nth(k - 1)
        .unwrap()
        .0
        + 1
}

/// Frames kept under a stride, written differently from the implementation.
fn kept(n_obs: usize, stride: usize) -> Vec<usize> {
    (0..n_obs)
        .filter(|i| i % stride == 0 || *i == n_obs - 1)
        .collect()
}

fn normalized(l: &Label) -> Point {
    Point::new(
        (l.x as f64 / f64::from(W - 1)) as f32,
        (l.y as f64 / f64::from(H - 1)) as f32,
    )
}

/// The guidance channel of observed frame `t`, drawn as method.md §4 words it: an image
/// of the drawn points (maximum on collision), then a 3×3 maximum filter clipped at the
/// border.
fn guidance_channel(obs: &[Label], t: usize, mode: GuidanceMode, crop: usize) -> Vec<u8> {
    let s = crop as i64;
    let half = s / 2;
    let mut points = vec![0u8; crop * crop];
    let drawn = match mode {
        GuidanceMode::Window => obs.len(),
        GuidanceMode::Causal => t + 1,
    };
    for l in &obs[..drawn] {
        let (r, c) = (l.y - obs[t].y + half, l.x - obs[t].x + half);
        if (0..s).contains(&r) && (0..s).contains(&c) {
            let v = (255.0 * l.confidence as f32).round() as u8;
            let cell = &mut points[(r * s + c) as usize];
            *cell = (*cell).max(v);
        }
    }
    let mut out = vec![0u8; crop * crop];
    for r in 0..s {
        for c in 0..s {
            let mut m = 0;
            for rr in (r - 1).max(0)..=(r + 1).min(s - 1) {
                for cc in (c - 1).max(0)..=(c + 1).min(s - 1) {
                    m = m.max(points[(rr * s + cc) as usize]);
                }
            }
            out[(r * s + c) as usize] = m;
        }
    }
    out
}

/// The expert action by method.md §8: idle below 1e-6, else the compass direction of
/// largest cosine similarity (ties: lowest index).
fn expert_action(dx: f32, dy: f32) -> u8 {
    let m = (dx * dx + dy * dy).sqrt();
    if m < 1e-6 {
        return 8;
    }
    let a = std::f32::consts::FRAC_1_SQRT_2;
    let dirs = [
        (0.0, -1.0),
        (a, -a),
        (1.0, 0.0),
        (a, a),
        (0.0, 1.0),
        (-a, a),
        (-1.0, 0.0),
        (-a, -a),
    ];
    let mut best = (0, f32::NEG_INFINITY);
    for (i, (ux, uy)) in dirs.iter().enumerate() {
        let c = (dx * ux + dy * uy) / m;
        if c > best.1 + 1e-6 {
            best = (i, c);
        }
    }
    best.0 as u8
}

/// Checks every row of every shard of `dir` against the recomputation.
fn check_folder(dir: &Path, written: &Written, options: &Options) -> Index {
    let index: Index =
        serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    assert_eq!(index.obs_stride, options.obs_stride);
    let (crop, stride) = (options.crop, options.obs_stride);
    let plane = crop * crop;
    let (mut rows, mut frames) = (0, 0);
    for name in &index.shards {
        let bytes = std::fs::read(dir.join(name)).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let meta: ShardMeta =
            serde_json::from_str(&header.metadata().as_ref().unwrap()[META_KEY]).unwrap();
        assert_eq!(meta.obs_stride, stride);
        assert_eq!((meta.frame_width, meta.frame_height), (W, H));
        assert_eq!(meta.extrapolator, "quadratic");
        let tensor = |name: &str| st.tensor(name).unwrap();
        let obs_off = i64s(tensor("obs_offsets").data());
        let pred_off = i64s(tensor("pred_offsets").data());
        let crops = tensor("obs_crops");
        let f = *obs_off.last().unwrap() as usize;
        assert_eq!(crops.shape(), [f, 4, crop, crop]);
        assert_eq!(tensor("obs_frame_index").shape(), [f]);
        let frame_index = i64s(tensor("obs_frame_index").data());
        let obs_coords = f32s(tensor("obs_coords").data());
        let pred = f32s(tensor("pred_coords").data());
        let pred_conf = f32s(tensor("pred_conf").data());
        let is_kf = tensor("pred_is_kf").data().to_vec();
        let action = tensor("expert_action").data().to_vec();
        let mag = f32s(tensor("expert_mag").data());
        let reward = f32s(tensor("reward").data());
        let done = tensor("done").data().to_vec();
        let test_guidance = tensor("test_guidance").data().to_vec();
        assert_eq!(test_guidance, tensor("guidance_quadratic").data());
        for (row, id) in meta.trajectories.iter().enumerate() {
            let (labels, seed) = &written[id];
            let n = n_obs(labels, options.setting);
            let (obs, future) = labels.split_at(n);
            let keep = kept(n, stride);
            let (o0, p0) = (obs_off[row] as usize, pred_off[row] as usize);
            assert_eq!(obs_off[row + 1] as usize - o0, keep.len(), "{id}");
            assert_eq!(pred_off[row + 1] as usize - p0, future.len(), "{id}");
            for (k, &t) in keep.iter().enumerate() {
                let fr = o0 + k;
                assert_eq!(frame_index[fr], t as i64, "{id} row {k}");
                let c = &crops.data()[fr * 4 * plane..(fr + 1) * 4 * plane];
                let (x, y) = (obs[t].x, obs[t].y);
                let h = (crop / 2) as i64;
                for r in 0..crop as i64 {
                    for col in 0..crop as i64 {
                        let (px, py) = (x - h + col, y - h + r);
                        let want = if (0..W as i64).contains(&px) && (0..H as i64).contains(&py) {
                            pixel(px as u32, py as u32, seed + t as u32)
                        } else {
                            [0, 0, 0]
                        };
                        for (ch, want) in want.iter().enumerate() {
                            let at = ch * plane + (r * crop as i64 + col) as usize;
                            assert_eq!(c[at], *want, "{id} frame {t} rgb");
                        }
                    }
                }
                assert_eq!(
                    &c[3 * plane..],
                    &guidance_channel(obs, t, options.guidance, crop)[..],
                    "{id} frame {t} guidance"
                );
                let p = normalized(&obs[t]);
                assert_eq!(&obs_coords[2 * fr..2 * fr + 2], &[p.x, p.y]);
            }
            // Predicted frames, transitions and rewards.
            let targets: Vec<Point> = future.iter().map(normalized).collect();
            let conf: Vec<f32> = future.iter().map(|l| l.confidence as f32).collect();
            let kf: Vec<bool> = future.iter().map(|l| l.is_keyframe).collect();
            let last_obs = normalized(&obs[n - 1]);
            let mut core_tr = vec![Transition::default(); future.len()];
            expert_transitions(
                last_obs,
                &targets,
                &conf,
                &kf,
                options.setting,
                &mut core_tr,
            )
            .unwrap();
            let (d_th, r_t, sigma_t) = match options.setting {
                Setting::Kf6 => (0.02f32, 1.0f32, 0.03f32),
                Setting::Kf3 => (0.04, 3.0, 0.02),
            };
            let mut current = last_obs;
            for (k, target) in targets.iter().enumerate() {
                let fp = p0 + k;
                assert_eq!(&pred[2 * fp..2 * fp + 2], &[target.x, target.y]);
                assert_eq!(pred_conf[fp], conf[k]);
                assert_eq!(is_kf[fp], u8::from(kf[k]));
                assert_eq!(done[fp], u8::from(k + 1 == targets.len()));
                let (dx, dy) = (target.x - current.x, target.y - current.y);
                let m = (dx * dx + dy * dy).sqrt();
                assert_eq!(action[fp], expert_action(dx, dy), "{id} step {k}");
                assert!((mag[fp] - m).abs() < 1e-7, "{id} step {k}");
                // r = r_time + w r_prox + r_term (method.md §8), with d from core's p~.
                let d = core_tr[k].distance;
                let prox = if d < d_th {
                    0.5 * (1.0 - d / d_th)
                } else {
                    -0.25 * (d / 0.1).min(1.0)
                };
                let w = if kf[k] { 1.0 } else { 0.5 + 0.5 * conf[k] };
                let term = if k + 1 == targets.len() {
                    r_t * (-d / sigma_t).exp()
                } else {
                    0.0
                };
                assert!((reward[fp] - (-0.01 + w * prox + term)).abs() < 1e-5);
                assert_eq!(
                    (action[fp], mag[fp], reward[fp]),
                    (core_tr[k].action, core_tr[k].magnitude, core_tr[k].reward)
                );
                current = *target;
            }
            // Every extrapolator's guidance from all observed points.
            let observed: Vec<Point> = obs.iter().map(normalized).collect();
            let frame = FrameSize::new(W, H).unwrap();
            for e in Extrapolator::ALL {
                let name = format!("guidance_{}", e.name().replace('-', "_"));
                let g = f32s(tensor(&name).data());
                assert_eq!(
                    tensor(&name).shape(),
                    [*pred_off.last().unwrap() as usize, 2]
                );
                let mut want = vec![Point::default(); future.len()];
                e.extrapolate(&observed, frame, &mut want).unwrap();
                for (k, w) in want.iter().enumerate() {
                    let fp = p0 + k;
                    assert_eq!(&g[2 * fp..2 * fp + 2], &[w.x, w.y], "{name} {id} {k}");
                }
                let (last, prev) = (observed[n - 1], observed[n - 2]);
                for k in 0..future.len() {
                    let fp = p0 + k;
                    let (gx, gy) = (g[2 * fp], g[2 * fp + 1]);
                    match e {
                        Extrapolator::Hold => assert_eq!((gx, gy), (last.x, last.y)),
                        Extrapolator::ConstantVelocity => {
                            let s = (k + 1) as f32;
                            let wx = (last.x + s * (last.x - prev.x)).clamp(0.0, 1.0);
                            let wy = (last.y + s * (last.y - prev.y)).clamp(0.0, 1.0);
                            assert!((gx - wx).abs() < 1e-5 && (gy - wy).abs() < 1e-5);
                        }
                        _ => assert!((0.0..=1.0).contains(&gx) && (0.0..=1.0).contains(&gy)),
                    }
                }
            }
            rows += 1;
            frames += keep.len();
        }
    }
    assert_eq!((index.trajectories, index.observed_frames), (rows, frames));
    index
}

fn options(setting: Setting, guidance: GuidanceMode, obs_stride: usize) -> Options {
    Options {
        setting,
        guidance,
        crop: 24,
        shard_trajectories: 2,
        obs_stride,
        kinematic: None,
    }
}

fn shard_bytes(dir: &Path) -> Vec<Vec<u8>> {
    (0..2)
        .map(|k| std::fs::read(dir.join(format!("shard-{k:05}.safetensors"))).unwrap())
        .collect()
}

#[test]
fn kept_frames_by_hand() {
    assert_eq!(prepare::kept_frames(18, 3), [0, 3, 6, 9, 12, 15, 17]);
    assert_eq!(prepare::kept_frames(16, 3), [0, 3, 6, 9, 12, 15]);
    assert_eq!(prepare::kept_frames(8, 3), [0, 3, 6, 7]);
    assert_eq!(prepare::kept_frames(4, 1), [0, 1, 2, 3]);
    assert_eq!(prepare::kept_frames(1, 5), [0]);
    assert_eq!(prepare::kept_frames(3, 100), [0, 2]);
    assert!(prepare::kept_frames(0, 3).is_empty());
    for n in 1..40 {
        for s in 1..9 {
            assert_eq!(prepare::kept_frames(n, s), kept(n, s), "{n} {s}");
        }
    }
}

#[test]
fn shards_equal_an_independent_recomputation_with_and_without_stride() {
    let (d, written) = dataset();
    let data = Dataset::open(d.path(), None).unwrap();
    let out = d.path().join("tensors");
    let o1 = options(Setting::Kf6, GuidanceMode::Window, 1);
    let index =
        prepare::prepare_split(&data, Some("train"), &o1, &PngFrames, &out, &|_| {}).unwrap();
    assert_eq!(
        index.shards,
        ["shard-00000.safetensors", "shard-00001.safetensors"]
    );
    assert_eq!((index.trajectories, index.skipped.len()), (3, 1));
    let dir = out.join("kf6-window/train");
    // 29 frames; kf6 observes 0..=17 (18 frames) and predicts 11.
    assert_eq!(index.observed_frames, 3 * 18);
    assert_eq!(index.predicted_frames, 3 * 11);
    check_folder(&dir, &written, &o1);
    let stride1 = shard_bytes(&dir);

    // Stride 3 in another folder: kept frames 0, 3, …, 15 and 17.
    let out3 = d.path().join("tensors3");
    let o3 = options(Setting::Kf6, GuidanceMode::Window, 3);
    let index3 =
        prepare::prepare_split(&data, Some("train"), &o3, &PngFrames, &out3, &|_| {}).unwrap();
    assert_eq!(index3.observed_frames, 3 * 7);
    assert_eq!(index3.predicted_frames, 3 * 11);
    let dir3 = out3.join("kf6-window/train");
    check_folder(&dir3, &written, &o3);
    let stride3 = shard_bytes(&dir3);
    // The stride drops crops and nothing else: each kept crop equals the unstrided one.
    let plane = 4 * 24 * 24;
    for (a, b) in stride1.iter().zip(&stride3) {
        let (a, b) = (
            SafeTensors::deserialize(a).unwrap(),
            SafeTensors::deserialize(b).unwrap(),
        );
        let (ca, cb) = (
            a.tensor("obs_crops").unwrap(),
            b.tensor("obs_crops").unwrap(),
        );
        let offsets = i64s(a.tensor("obs_offsets").unwrap().data());
        let index_b = i64s(b.tensor("obs_frame_index").unwrap().data());
        let offsets_b = i64s(b.tensor("obs_offsets").unwrap().data());
        for row in 0..offsets.len() - 1 {
            let rows_b = offsets_b[row] as usize..offsets_b[row + 1] as usize;
            for (fb, &t) in rows_b.clone().zip(&index_b[rows_b]) {
                let fa = offsets[row] as usize + t as usize;
                assert_eq!(
                    &ca.data()[fa * plane..(fa + 1) * plane],
                    &cb.data()[fb * plane..(fb + 1) * plane]
                );
            }
        }
        for name in ["pred_coords", "reward", "expert_action", "guidance_circle"] {
            assert_eq!(
                a.tensor(name).unwrap().data(),
                b.tensor(name).unwrap().data()
            );
        }
    }

    // Byte determinism: the same options give the same bytes.
    let again = d.path().join("again");
    prepare::prepare_split(&data, Some("train"), &o3, &PngFrames, &again, &|_| {}).unwrap();
    assert_eq!(shard_bytes(&again.join("kf6-window/train")), stride3);

    // Causal guidance on kf3 with stride 3: observes 0..=7, keeps 0, 3, 6 and 7.
    let oc = options(Setting::Kf3, GuidanceMode::Causal, 3);
    let ic = prepare::prepare_split(&data, Some("train"), &oc, &PngFrames, &out, &|_| {}).unwrap();
    // Four trajectories (kf3 keeps the 5-keyframe one), 4 kept frames each.
    assert_eq!((ic.trajectories, ic.observed_frames), (4, 16));
    check_folder(&out.join("kf3-causal/train"), &written, &oc);
}

#[test]
fn resume_keeps_matching_shards_and_restarts_on_another_stride() {
    let (d, written) = dataset();
    let data = Dataset::open(d.path(), None).unwrap();
    let out = d.path().join("tensors");
    let dir = out.join("kf6-window/train");
    let o1 = options(Setting::Kf6, GuidanceMode::Window, 1);
    prepare::prepare_split(&data, Some("train"), &o1, &PngFrames, &out, &|_| {}).unwrap();

    // A deleted shard is rewritten with the same bytes; the other is kept untouched.
    let second = dir.join("shard-00001.safetensors");
    let before = std::fs::read(&second).unwrap();
    let first = dir.join("shard-00000.safetensors");
    let mtime = || std::fs::metadata(&first).unwrap().modified().unwrap();
    let kept_mtime = mtime();
    std::fs::remove_file(&second).unwrap();
    prepare::prepare_split(&data, Some("train"), &o1, &PngFrames, &out, &|_| {}).unwrap();
    assert_eq!(std::fs::read(&second).unwrap(), before);
    assert_eq!(kept_mtime, mtime());

    // Another stride into the same folder: no shard is kept, and the result equals a
    // fresh stride-3 run.
    let o3 = options(Setting::Kf6, GuidanceMode::Window, 3);
    prepare::prepare_split(&data, Some("train"), &o3, &PngFrames, &out, &|_| {}).unwrap();
    check_folder(&dir, &written, &o3);
    let fresh = d.path().join("fresh");
    prepare::prepare_split(&data, Some("train"), &o3, &PngFrames, &fresh, &|_| {}).unwrap();
    assert_eq!(
        shard_bytes(&dir),
        shard_bytes(&fresh.join("kf6-window/train"))
    );

    // A run that fails leaves no index.json behind: the folder is not marked complete.
    std::fs::remove_file(d.path().join("002/002/000003.png")).unwrap();
    std::fs::remove_file(&second).unwrap();
    assert!(prepare::prepare_split(&data, Some("train"), &o1, &PngFrames, &out, &|_| {}).is_err());
    assert!(!dir.join("index.json").exists());

    // Stride 0 is an error, not a panic.
    let o0 = options(Setting::Kf6, GuidanceMode::Window, 0);
    let e = prepare::prepare_split(&data, Some("train"), &o0, &PngFrames, &fresh, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("obs_stride"), "{e}");
}

#[test]
fn missing_frames_are_reported() {
    let (d, _) = dataset();
    std::fs::remove_file(d.path().join("003/001/000004.png")).unwrap();
    let data = Dataset::open(d.path(), None).unwrap();
    let options = Options {
        setting: Setting::Kf3,
        guidance: GuidanceMode::Causal,
        crop: 8,
        shard_trajectories: 4,
        obs_stride: 1,
        kinematic: None,
    };
    let err = prepare::prepare_split(
        &data,
        Some("test"),
        &options,
        &PngFrames,
        &d.path().join("o"),
        &|_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("003/001") && err.contains("frame 4") && err.contains("000004.png"),
        "{err}"
    );
}

/// Removes `width`/`height` from every labels file and `dataset.json`: a labels-only
/// dataset (with its PNG frames).
fn strip_frame_size(root: &Path, written: &Written) {
    std::fs::remove_file(root.join("dataset.json")).unwrap();
    for id in written.keys() {
        let (p, t) = id.split_once('/').unwrap();
        let tid = TrajectoryId {
            patient: p.into(),
            trajectory: t.into(),
        };
        let path = root.join(p).join(t).join(labels_file_name(&tid));
        let mut v: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("width");
        o.remove("height");
        std::fs::write(&path, v.to_string()).unwrap();
    }
}

fn prepare_cli(root: &Path, args: &[&str]) -> std::process::Output {
    Command::cargo_bin("sutureformer")
        .unwrap()
        .args([
            "prepare",
            "--setting",
            "kf6",
            "--crop",
            "8",
            "--frames",
            "png",
        ])
        .arg("--data")
        .arg(root)
        .arg("--out")
        .arg(root.join("cli-out"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn prepare_cli_frame_size_and_stride() {
    let (d, written) = dataset();
    // With dataset.json: a disagreeing --frame-size names both sources.
    let o = prepare_cli(d.path(), &["--frame-size", "201x150"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--frame-size says 201x150") && e.contains("dataset.json says 200x150"),
        "{e}"
    );
    // Stride 0 is refused by the parser.
    assert!(
        !prepare_cli(d.path(), &["--obs-stride", "0"])
            .status
            .success()
    );

    strip_frame_size(d.path(), &written);
    // Labels only (and PNGs): the declared size must agree with the first PNG.
    let o = prepare_cli(d.path(), &["--frame-size", "200x151"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--frame-size says 200x151") && e.contains("000000.png says 200x150"),
        "{e}"
    );
    let o = prepare_cli(d.path(), &["--frame-size", "200x150", "--obs-stride", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let index: Index = serde_json::from_slice(
        &std::fs::read(d.path().join("cli-out/kf6-window/all/index.json")).unwrap(),
    )
    .unwrap();
    // Four kf6 trajectories (no split: every one), 7 kept observed frames each.
    assert_eq!(
        (index.obs_stride, index.trajectories, index.observed_frames),
        (3, 4, 28)
    );
}
