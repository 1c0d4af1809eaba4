//! The native model on seeded random weights: loading validation (every corruption is an
//! error, never a panic), streaming against full recomputes, limits.

mod common;

use common::{Rng, arch_json, random_weights, tiny};
use sutureformer_core::Error;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::model::{Model, Runtime, Stream};
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::rollout::{Encode, predict};

const CROP: usize = 16;

fn frames(n: usize, seed: u64) -> (Vec<f32>, Vec<Point>) {
    let mut rng = Rng(seed | 1);
    let images = (0..n * 4 * CROP * CROP)
        .map(|_| 0.5 + 0.5 * rng.uniform())
        .collect();
    let coords = (0..n)
        .map(|_| Point::new(0.5 + 0.4 * rng.uniform(), 0.5 + 0.4 * rng.uniform()))
        .collect();
    (images, coords)
}

fn invalid(r: Result<Model<'_>, Error>) -> &'static str {
    match r {
        Err(Error::InvalidWeights { what, .. }) => what,
        Err(e) => panic!("expected InvalidWeights, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn loads_with_and_without_metadata() {
    let a = tiny();
    let with = random_weights(&a, 1, true);
    let without = random_weights(&a, 1, false);
    let m = Model::from_safetensors(&with, 0.05).unwrap();
    assert_eq!(*m.architecture(), a);
    Model::with_architecture(&with, &a, 0.05).unwrap();
    Model::with_architecture(&without, &a, 0.05).unwrap();
    assert_eq!(
        invalid(Model::from_safetensors(&without, 0.05)),
        "no architecture in __metadata__"
    );
    let mut other = a;
    other.d_ff = 21;
    assert!(Model::with_architecture(&with, &other, 0.05).is_err());
    assert!(Model::from_safetensors(&with, 0.0).is_err());
    assert!(Model::from_safetensors(&with, f32::NAN).is_err());
    assert!(m.clone().with_crop(15).is_err());
    // The metadata JSON of the test writer is accepted by the parser on its own too.
    let parsed = sutureformer_core::model::Architecture::from_json(arch_json(&a).as_bytes(), 0);
    assert_eq!(parsed.unwrap(), a);
}

#[test]
fn truncated_or_corrupted_files_are_errors_not_panics() {
    let a = tiny();
    let bytes = random_weights(&a, 2, true);
    let header_end = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    for len in (0..header_end + 64).chain((header_end..bytes.len()).step_by(97)) {
        assert!(
            Model::from_safetensors(&bytes[..len], 0.05).is_err(),
            "truncated to {len}"
        );
    }
    // Every header byte replaced by a few others: no panic, and never a model whose
    // tensors differ (strides are not visible in the tensors, so an edited stride can
    // load: it is a different, valid architecture).
    let mut copy = bytes.clone();
    for i in 0..header_end {
        for v in [b'"', b'1', b'{', b' ', 0xff] {
            let old = copy[i];
            copy[i] = v;
            if let Ok(m) = Model::from_safetensors(&copy, 0.05) {
                let b = m.architecture();
                assert_eq!(b.tensor_count(), a.tensor_count());
                for k in 0..a.tensor_count() {
                    assert_eq!(b.tensor(k), a.tensor(k), "byte {i} -> {v}");
                }
            }
            copy[i] = old;
        }
    }
}

/// `random_weights` with its header text edited.
fn edited(a: &sutureformer_core::model::Architecture, from: &str, to: &str) -> Vec<u8> {
    let bytes = random_weights(a, 3, true);
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
    assert!(header.contains(from), "{from}");
    let mut h = header.replacen(from, to, 1).trim_end().to_string();
    while !h.len().is_multiple_of(8) {
        h.push(' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(&bytes[8 + n..]);
    out
}

#[test]
fn inconsistent_files_name_the_problem() {
    let a = tiny();
    let cases = [
        (
            "\"step.bias\":{\"dtype\":\"F32\"",
            "\"step.bias\":{\"dtype\":\"F16\"",
            "dtype is not F32",
        ),
        (
            "\"step.bias\":{\"dtype\":\"F32\",\"shape\":[5]",
            "\"step.bias\":{\"dtype\":\"F32\",\"shape\":[1,5]",
            "shape does not match the architecture",
        ),
        ("\"step.bias\"", "\"step.biases\"", "unexpected tensor name"),
        (
            "\"cnn.0.bias\"",
            "\"cnn.00.bias\"",
            "unexpected tensor name",
        ),
        ("\"step.weight\"", "\"step.bias\"", "duplicate tensor"),
    ];
    for (from, to, what) in cases {
        let bytes = edited(&a, from, to);
        assert_eq!(invalid(Model::from_safetensors(&bytes, 0.05)), what, "{to}");
    }
    // Offsets: out of range, overlapping, leaving a hole.
    let bytes = random_weights(&a, 3, true);
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap().to_string();
    let key = "\"cnn.0.bias\":{\"dtype\":\"F32\",\"shape\":[8],\"data_offsets\":[0,32]}";
    assert!(header.contains(key));
    let data_len = bytes.len() - 8 - n;
    for (to, what) in [
        (
            format!(
                "\"cnn.0.bias\":{{\"dtype\":\"F32\",\"shape\":[8],\"data_offsets\":[{data_len},{}]}}",
                data_len + 32
            ),
            "data offsets outside the data section",
        ),
        (
            "\"cnn.0.bias\":{\"dtype\":\"F32\",\"shape\":[8],\"data_offsets\":[32,64]}".to_string(),
            "tensors overlap",
        ),
        (
            "\"cnn.0.bias\":{\"dtype\":\"F32\",\"shape\":[8],\"data_offsets\":[0,28]}".to_string(),
            "data size does not match the shape",
        ),
    ] {
        let bytes = edited(&a, key, &to);
        assert_eq!(invalid(Model::from_safetensors(&bytes, 0.05)), what);
    }
    // A missing tensor (its bytes then belong to nobody).
    let bytes = edited(&a, &format!("{key},"), "");
    assert_eq!(
        invalid(Model::from_safetensors(&bytes, 0.05)),
        "missing tensor"
    );
    // A non-finite weight.
    let mut bytes = random_weights(&a, 3, true);
    let at = 8 + n + 4;
    bytes[at..at + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    assert_eq!(
        invalid(Model::from_safetensors(&bytes, 0.05)),
        "non-finite weight"
    );
}

#[test]
fn streaming_equals_full_recompute_and_rewinds() {
    let a = tiny();
    let bytes = random_weights(&a, 4, true);
    let model = Model::from_safetensors(&bytes, 0.07)
        .unwrap()
        .with_crop(CROP)
        .unwrap();
    let n = 12;
    let (images, coords) = frames(n, 9);
    let fl = model.frame_len();
    let mut memory = vec![0.0; model.stream_len(n)];
    let mut stream = Stream::new(&model, GuidanceMode::Causal, n, &mut memory).unwrap();
    assert!(stream.z_ctx().is_none());
    let mut scratch = vec![0.0; model.scratch_len(n)];
    let mut z = vec![0.0; model.d_model()];
    let mut streamed = Vec::new();
    for t in 0..n {
        stream.push(&images[t * fl..][..fl], coords[t]).unwrap();
        model
            .encode(&images[..(t + 1) * fl], &coords[..=t], &mut scratch, &mut z)
            .unwrap();
        let s = stream.z_ctx().unwrap();
        assert!(
            s.iter().zip(&z).all(|(a, b)| a.to_bits() == b.to_bits()),
            "frame {t}"
        );
        streamed.push(s.to_vec());
    }
    // The output at t is final: later frames do not change it (causal).
    for (t, want) in streamed.iter().enumerate() {
        assert_eq!(stream.output(t).unwrap(), &want[..]);
    }
    assert!(matches!(
        stream.push(&images[..fl], coords[0]),
        Err(Error::CapacityExceeded { .. })
    ));
    stream.rewind(5).unwrap();
    assert!(stream.rewind(6).is_err());
    for t in 5..n {
        stream.push(&images[t * fl..][..fl], coords[t]).unwrap();
    }
    assert_eq!(stream.z_ctx().unwrap(), &streamed[n - 1][..]);
    assert!(Stream::new(&model, GuidanceMode::Window, n, &mut memory).is_err());
}

#[test]
fn limits_and_bad_inputs_are_errors() {
    let a = tiny();
    let bytes = random_weights(&a, 5, true);
    let model = Model::from_safetensors(&bytes, 0.05)
        .unwrap()
        .with_crop(CROP)
        .unwrap();
    let fl = model.frame_len();
    let m = a.max_len;
    let (images, coords) = frames(m + 1, 3);
    let mut scratch = vec![0.0; model.scratch_len(m + 1)];
    let mut z = vec![0.0; model.d_model()];
    // The position table holds m frames: m works, m + 1 is an error.
    model
        .encode(&images[..m * fl], &coords[..m], &mut scratch, &mut z)
        .unwrap();
    assert!(matches!(
        model.encode(&images, &coords, &mut scratch, &mut z),
        Err(Error::CapacityExceeded {
            capacity: 24,
            requested: 25,
            ..
        })
    ));
    let mut memory = vec![0.0; model.stream_len(m + 1)];
    assert!(Stream::new(&model, GuidanceMode::Causal, m + 1, &mut memory).is_err());
    // Wrong lengths, non-finite values, small buffers.
    assert!(
        model
            .encode(&images[..fl - 1], &coords[..1], &mut scratch, &mut z)
            .is_err()
    );
    assert!(model.encode(&[], &[], &mut scratch, &mut z).is_err());
    let mut small = vec![0.0; model.scratch_len(3) - 1];
    assert!(matches!(
        model.encode(&images[..3 * fl], &coords[..3], &mut small, &mut z),
        Err(Error::BufferTooSmall { .. })
    ));
    let mut bad = images[..fl].to_vec();
    bad[7] = f32::NAN;
    assert!(matches!(
        model.encode(&bad, &coords[..1], &mut scratch, &mut z),
        Err(Error::NonFinite {
            what: "frame",
            index: 7
        })
    ));
    let p = Point::new(0.5, 0.5);
    assert!(model.step(&z[1..], p, p, 0.0, &mut scratch).is_err());
    assert!(
        model
            .step(&z, Point::new(f32::NAN, 0.0), p, 0.0, &mut scratch)
            .is_err()
    );
    assert!(model.step(&z, p, p, f32::INFINITY, &mut scratch).is_err());
    let mut tiny_scratch = vec![0.0; 10];
    assert!(model.step(&z, p, p, 0.0, &mut tiny_scratch).is_err());
    let out = model.step(&z, p, p, 0.0, &mut scratch).unwrap();
    assert!(out.magnitude > 0.0 && out.magnitude < 0.05);
}

#[test]
fn predict_runs_the_whole_pipeline() {
    let a = tiny();
    let bytes = random_weights(&a, 6, true);
    let model = Model::from_safetensors(&bytes, 0.05)
        .unwrap()
        .with_crop(CROP)
        .unwrap();
    let (images, coords) = frames(6, 4);
    let mut scratch = vec![0.0; model.scratch_len(6)];
    let mut rt = Runtime::new(&model, &mut scratch);
    assert_eq!(rt.z_len(), 12);
    let mut z = vec![0.0; 12];
    let (mut goals, mut path) = (vec![Point::default(); 5], vec![Point::default(); 5]);
    let frame = FrameSize::new(320, 240).unwrap();
    predict(
        &mut rt,
        &images,
        &coords,
        frame,
        Extrapolator::Quadratic,
        &mut z,
        &mut goals,
        &mut path,
    )
    .unwrap();
    // Each step moves at most δ_max.
    let mut prev = coords[5];
    for p in &path {
        assert!((*p - prev).norm() <= 0.05 + 1e-6);
        assert!((0.0..=1.0).contains(&p.x) && (0.0..=1.0).contains(&p.y));
        prev = *p;
    }
    let mut short = vec![Point::default(); 4];
    assert!(
        predict(
            &mut rt,
            &images,
            &coords,
            frame,
            Extrapolator::Quadratic,
            &mut z,
            &mut short,
            &mut path
        )
        .is_err()
    );
}

#[test]
fn step_needs_only_step_scratch_len() {
    let a = tiny();
    let bytes = random_weights(&a, 5, true);
    let model = Model::from_safetensors(&bytes, 0.05).unwrap();
    let n = model.step_scratch_len();
    assert!(n < model.scratch_len(1));
    let mut rng = Rng(17);
    let z: Vec<f32> = (0..model.d_model()).map(|_| rng.uniform() - 0.5).collect();
    let (pos, goal) = (Point::new(0.3, 0.6), Point::new(0.5, 0.4));
    let mut big = vec![0.0; model.scratch_len(4)];
    let want = model.step(&z, pos, goal, 0.25, &mut big).unwrap();
    let mut exact = vec![0.0; n];
    let got = model.step(&z, pos, goal, 0.25, &mut exact).unwrap();
    assert_eq!(got.logits.map(f32::to_bits), want.logits.map(f32::to_bits));
    assert_eq!(got.magnitude.to_bits(), want.magnitude.to_bits());
    let mut short = vec![0.0; n - 1];
    assert!(matches!(
        model.step(&z, pos, goal, 0.25, &mut short),
        Err(Error::BufferTooSmall { .. })
    ));
}
