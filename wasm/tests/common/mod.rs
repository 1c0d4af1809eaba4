//! Inputs and checks shared by the native, Node and browser test files.

#![allow(dead_code)]

#[cfg(target_arch = "wasm32")]
pub mod tamper;

use sutureformer_bundle::{Bundle, FILES, KINEMATIC_FILE};
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::model::Runtime;
use sutureformer_core::observe::{self, Track};
use sutureformer_core::rollout::rollout;
use sutureformer_wasm::predictor::Predictor;

/// FNV-1a 64.
pub fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The test clip: `N` frames of `W×H`, a textured background drifting with `t` and a
/// bright disc at the tip, which moves along an arc (integer arithmetic only, so the
/// bytes are the same everywhere and independent of the scene generator).
pub const W: u32 = 160;
/// See [`W`].
pub const H: u32 = 120;
/// See [`W`].
pub const N: usize = 8;

/// The tip of test frame `t`, in pixels (exact binary fractions: the same on every
/// target).
pub fn tip(t: usize) -> (f64, f64) {
    let t = t as f64;
    (30.0 + 12.5 * t, 100.0 - 9.0 * t + 0.5 * t * t)
}

/// Test frame `t` as RGBA.
pub fn frame(t: usize) -> Vec<u8> {
    let (tx, ty) = tip(t);
    let (tx, ty) = (tx as i64, ty as i64);
    let mut out = vec![0u8; (W * H * 4) as usize];
    for y in 0..H as i64 {
        for x in 0..W as i64 {
            let i = ((y * W as i64 + x) * 4) as usize;
            let d2 = (x - tx) * (x - tx) + (y - ty) * (y - ty);
            let v = ((x * 7 + y * 13 + t as i64 * 5) % 97) as u8;
            let px = if d2 <= 16 {
                [250, 250, 240]
            } else {
                [120 + v, 40 + v / 2, 50 + (v % 31)]
            };
            out[i..i + 3].copy_from_slice(&px);
            out[i + 3] = 255;
        }
    }
    out
}

/// Confidence of test frame `t` (keyframes every 4th frame).
pub fn confidence(t: usize) -> f64 {
    if t.is_multiple_of(4) { 1.0 } else { 0.625 }
}

/// A golden bundle of `tests/golden/`, verified (with its `kinematic.safetensors` where
/// its manifest says `kinematic`).
pub fn golden(name: &str) -> Bundle {
    macro_rules! files {
        ($($dir:literal),*) => {
            match name {
                $($dir => (
                    &include_bytes!(concat!("../../../tests/golden/", $dir, "/model.json"))[..],
                    [
                        &include_bytes!(concat!("../../../tests/golden/", $dir, "/weights.safetensors"))[..],
                        &include_bytes!(concat!("../../../tests/golden/", $dir, "/encoder.onnx"))[..],
                        &include_bytes!(concat!("../../../tests/golden/", $dir, "/policy.onnx"))[..],
                    ],
                ),)*
                _ => panic!("no golden bundle {name}"),
            }
        };
    }
    let (manifest, contents) = files!(
        "student-causal",
        "student-causal-s3",
        "student-window",
        "student-causal-kinematic",
        "student-causal-horizon"
    );
    let kinematic: Option<&[u8]> = match name {
        "student-causal-kinematic" => Some(include_bytes!(
            "../../../tests/golden/student-causal-kinematic/kinematic.safetensors"
        )),
        "student-causal-horizon" => Some(include_bytes!(
            "../../../tests/golden/student-causal-horizon/kinematic.safetensors"
        )),
        _ => None,
    };
    Bundle::verify(manifest, |f| {
        if f == KINEMATIC_FILE {
            return kinematic.map(<[u8]>::to_vec);
        }
        FILES
            .iter()
            .position(|&n| n == f)
            .map(|i| contents[i].to_vec())
    })
    .unwrap()
}

/// Pushes the test clip into `p` and predicts after every frame (`N - 1 - t` frames, at
/// least 1); returns every prediction's positions and goals.
pub fn run(p: &mut Predictor) -> Vec<(Vec<PixelPoint>, Vec<PixelPoint>)> {
    let mut out = Vec::new();
    for t in 0..N {
        let (x, y) = tip(t);
        p.push_rgba(&frame(t), W, H, x, y, confidence(t)).unwrap();
        let pred = p.predict((N - 1 - t).max(1)).unwrap();
        out.push((pred.positions, pred.goals));
    }
    out
}

/// FNV-1a over the bit patterns of every coordinate of [`run`]'s output.
pub fn hash(runs: &[(Vec<PixelPoint>, Vec<PixelPoint>)]) -> u64 {
    fnv1a(runs.iter().flat_map(|(p, g)| {
        p.iter()
            .chain(g)
            .flat_map(|q| [q.x.to_bits().to_le_bytes(), q.y.to_bits().to_le_bytes()])
            .flatten()
            .collect::<Vec<u8>>()
    }))
}

/// The same predictions computed independently of the predictor: core's `crop_rgb` on
/// the RGB frame, `observation`, a full `Model::encode` of the prefix and `rollout`.
pub fn reference(bundle: &Bundle) -> Vec<(Vec<PixelPoint>, Vec<PixelPoint>)> {
    let model = bundle.native().unwrap();
    let frame_size = FrameSize::new(W, H).unwrap();
    let s = model.crop();
    let fl = model.frame_len();
    let mut scratch = vec![0.0; model.scratch_len(N)];
    let mut images = vec![0.0f32; N * fl];
    let mut crops = Vec::new();
    let (mut points, mut conf, mut coords) = (Vec::new(), Vec::new(), Vec::new());
    let mut out = Vec::new();
    for t in 0..N {
        let rgba = frame(t);
        let rgb: Vec<u8> = rgba
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        let (x, y) = tip(t);
        let (px, py) = frame_size.clamp_int(x.round() as i64, y.round() as i64);
        let mut crop = vec![0u8; 3 * s * s];
        observe::crop_rgb(&rgb, frame_size, px, py, s, &mut crop).unwrap();
        crops.push(crop);
        points.push((px, py));
        conf.push(confidence(t) as f32);
        coords.push(frame_size.to_normalized(PixelPoint::new(px as f64, py as f64)));
        let track = Track {
            points: &points,
            confidence: &conf,
        };
        for (k, crop) in crops.iter().enumerate() {
            observe::observation(
                crop,
                track,
                k,
                model.guidance(),
                s,
                &mut images[k * fl..][..fl],
            )
            .unwrap();
        }
        let mut z = vec![0.0; model.d_model()];
        model
            .encode(&images[..(t + 1) * fl], &coords, &mut scratch, &mut z)
            .unwrap();
        let n = (N - 1 - t).max(1);
        let (mut goals, mut pos) = (vec![Point::default(); n], vec![Point::default(); n]);
        let mut rt = Runtime::new(&model, &mut scratch);
        let is_kf: Vec<bool> = conf.iter().map(|&c| c >= 1.0).collect();
        rollout(
            &mut rt,
            &z,
            &coords,
            &is_kf,
            frame_size,
            &bundle.guide().unwrap(),
            &mut goals,
            &mut pos,
        )
        .unwrap();
        let px = |v: &[Point]| {
            v.iter()
                .map(|&q| frame_size.to_pixels(q))
                .collect::<Vec<_>>()
        };
        out.push((px(&pos), px(&goals)));
    }
    out
}

/// The committed hash of [`run`] on a golden bundle (`wasm/tests/pipeline-hash.txt`).
pub fn committed(name: &str) -> Option<u64> {
    include_str!("../pipeline-hash.txt")
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| l.split_once(' '))
        .find(|(n, _)| *n == name)
        .and_then(|(_, h)| u64::from_str_radix(h.trim(), 16).ok())
}

/// The bundles whose pipeline hash is committed (`student-causal-kinematic`: guided by
/// its kinematic predictor, which reads the clip's keyframes, the frames of confidence 1;
/// `student-causal-horizon`: the same with the horizon in the policy's step input).
pub const PIPELINE_BUNDLES: [&str; 5] = [
    "student-causal",
    "student-causal-s3",
    "student-window",
    "student-causal-kinematic",
    "student-causal-horizon",
];

/// Checks [`run`] against [`reference`] bit for bit and against the committed hash for
/// every bundle of [`PIPELINE_BUNDLES`]; returns the report lines.
pub fn check_pipeline() -> String {
    let mut report = String::new();
    let mut equal = true;
    for name in PIPELINE_BUNDLES {
        let bundle = golden(name);
        let want = reference(&bundle);
        let mut p = Predictor::new(bundle, None).unwrap();
        let got = run(&mut p);
        let same = |a: &[PixelPoint], b: &[PixelPoint]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(p, q)| p.x.to_bits() == q.x.to_bits() && p.y.to_bits() == q.y.to_bits())
        };
        for (t, ((gp, gg), (wp, wg))) in got.iter().zip(&want).enumerate() {
            assert!(
                same(gp, wp),
                "{name}: frame {t}: positions differ from the reference"
            );
            assert!(
                same(gg, wg),
                "{name}: frame {t}: goals differ from the reference"
            );
        }
        let h = hash(&got);
        equal &= committed(name) == Some(h);
        report.push_str(&format!("{name} {h:016x}\n"));
    }
    assert!(
        equal,
        "pipeline hashes differ from wasm/tests/pipeline-hash.txt:\n{report}"
    );
    report
}
