//! The native model on seeded random weights: loading validation (every corruption is an
//! error, never a panic), streaming against full recomputes, limits.

mod common;

use common::{Rng, arch_json, random_weights, random_weights_with, tensors, tiny};
use sutureformer_core::Error;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::model::{
    Architecture, EncoderLinear, EncoderNorm, Model, Runtime, Stream, StreamState, kept_frame,
};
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

/// A straightforward full-sequence forward of the encoder, written independently of the
/// runtime (plain loops over the tensors as the `safetensors` crate reads them, `f64`
/// accumulation, all frames at once with a causal attention mask): the outputs after
/// the final LayerNorm of the frames `frames` (indices into `images`/`coords`), each at
/// its frame index's position-embedding row.
fn reference_outputs(
    bytes: &[u8],
    a: &Architecture,
    crop: usize,
    images: &[f32],
    coords: &[Point],
    frames: &[usize],
) -> Vec<Vec<f64>> {
    let w = tensors(bytes);
    let t = |name: &str| &w[name][..];
    let linear = |name: &str, x: &[f64]| -> Vec<f64> {
        let (wt, b) = (t(&format!("{name}.weight")), t(&format!("{name}.bias")));
        let n_out = b.len();
        (0..n_out)
            .map(|o| {
                let row = &wt[o * x.len()..][..x.len()];
                f64::from(b[o])
                    + row
                        .iter()
                        .zip(x)
                        .map(|(&w, &v)| f64::from(w) * v)
                        .sum::<f64>()
            })
            .collect()
    };
    let layer_norm = |name: &str, x: &[f64]| -> Vec<f64> {
        let (g, b) = (t(&format!("{name}.weight")), t(&format!("{name}.bias")));
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        let inv = 1.0 / (var + 1e-5).sqrt();
        x.iter()
            .enumerate()
            .map(|(i, v)| (v - mean) * inv * f64::from(g[i]) + f64::from(b[i]))
            .collect()
    };
    let coord = |name: &str, p: Point| -> Vec<f64> {
        let q = a.coord_freqs;
        let mut f = vec![0.0; 4 * q];
        for j in 0..q {
            let s = f64::from(1u32 << j);
            let (x, y) = (f64::from(p.x) * s, f64::from(p.y) * s);
            (f[j], f[q + j], f[2 * q + j], f[3 * q + j]) = (x.sin(), x.cos(), y.sin(), y.cos());
        }
        let h: Vec<f64> = linear(&format!("{name}.l0"), &f)
            .into_iter()
            .map(|v| v.max(0.0))
            .collect();
        linear(&format!("{name}.l1"), &h)
    };
    let fl = 4 * crop * crop;
    let d = a.d_model;
    // Per-frame embeddings.
    let mut h: Vec<Vec<f64>> = frames
        .iter()
        .map(|&k| {
            let ch = a.cnn_channels.as_slice();
            let mut x: Vec<f64> = images[k * fl..][..fl]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let mut size = crop;
            for (i, &s) in a.cnn_strides.as_slice().iter().enumerate() {
                let (ci, co) = (ch[i], ch[i + 1]);
                let out = (size - 1) / s + 1;
                let (wt, b) = (t(&format!("cnn.{i}.weight")), t(&format!("cnn.{i}.bias")));
                let mut y = vec![0.0; co * out * out];
                for o in 0..co {
                    for r in 0..out {
                        for c in 0..out {
                            let mut acc = f64::from(b[o]);
                            for i2 in 0..ci {
                                for dr in 0..3 {
                                    for dc in 0..3 {
                                        let (rr, cc) =
                                            ((r * s + dr) as i64 - 1, (c * s + dc) as i64 - 1);
                                        if rr < 0
                                            || cc < 0
                                            || rr >= size as i64
                                            || cc >= size as i64
                                        {
                                            continue;
                                        }
                                        let wv = wt[((o * ci + i2) * 3 + dr) * 3 + dc];
                                        acc += f64::from(wv)
                                            * x[(i2 * size + rr as usize) * size + cc as usize];
                                    }
                                }
                            }
                            y[(o * out + r) * out + c] = acc.max(0.0);
                        }
                    }
                }
                x = y;
                size = out;
            }
            let last = ch[ch.len() - 1];
            let pooled: Vec<f64> = (0..last)
                .map(|c| {
                    x[c * size * size..][..size * size].iter().sum::<f64>() / (size * size) as f64
                })
                .collect();
            let mut cat = linear("cnn_proj", &pooled);
            cat.extend(coord("coord_obs", coords[k]));
            let mut e = linear("obs_proj", &cat);
            for (v, p) in e.iter_mut().zip(&t("pos_table")[k * d..][..d]) {
                *v += f64::from(*p);
            }
            e
        })
        .collect();
    let n = frames.len();
    let (heads, dh) = (a.n_heads, d / a.n_heads);
    for l in 0..a.n_layers {
        let qkv: Vec<Vec<f64>> = h
            .iter()
            .map(|x| linear(&format!("layers.{l}.attn.in_proj"), x))
            .collect();
        let mut next = Vec::with_capacity(n);
        for i in 0..n {
            let mut o = vec![0.0; d];
            for hd in 0..heads {
                let q = &qkv[i][hd * dh..][..dh];
                // Causal mask: query i attends to keys 0..=i, all at once.
                let scores: Vec<f64> = (0..=i)
                    .map(|j| {
                        let k = &qkv[j][d + hd * dh..][..dh];
                        q.iter().zip(k).map(|(a, b)| a * b).sum::<f64>() / (dh as f64).sqrt()
                    })
                    .collect();
                let max = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
                let z: f64 = e.iter().sum();
                for (j, ej) in e.iter().enumerate() {
                    let v = &qkv[j][2 * d + hd * dh..][..dh];
                    for (oo, vv) in o[hd * dh..][..dh].iter_mut().zip(v) {
                        *oo += ej / z * vv;
                    }
                }
            }
            let attn = linear(&format!("layers.{l}.attn.out_proj"), &o);
            let x: Vec<f64> = h[i].iter().zip(&attn).map(|(a, b)| a + b).collect();
            let x = layer_norm(&format!("layers.{l}.norm1"), &x);
            let ff: Vec<f64> = linear(&format!("layers.{l}.ff.l0"), &x)
                .into_iter()
                .map(|v| 0.5 * v * (1.0 + libm::erf(v / std::f64::consts::SQRT_2)))
                .collect();
            let ff = linear(&format!("layers.{l}.ff.l1"), &ff);
            let x: Vec<f64> = x.iter().zip(&ff).map(|(a, b)| a + b).collect();
            next.push(layer_norm(&format!("layers.{l}.norm2"), &x));
        }
        h = next;
    }
    h.iter().map(|x| layer_norm("final_norm", x)).collect()
}

/// `max |got - want| / max |want|`.
fn rel_err(got: &[f32], want: &[f64]) -> f64 {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = got
        .iter()
        .zip(want)
        .fold(0.0f64, |m, (g, w)| m.max((f64::from(*g) - w).abs()));
    err / scale
}

/// Streams `n` frames through a causal model of stride `stride` and checks, after every
/// push, the streamed `z_ctx` against the independent full-sequence forward of the
/// observation that ends there (frames [`kept_frame`] selects) and, bit for bit, against
/// `encode`; then rewinds.
fn check_stream(stride: usize) {
    let a = tiny();
    let s = stride.to_string();
    let meta = [("guidance_mode", "causal"), ("obs_stride", s.as_str())];
    let bytes = random_weights_with(&a, 4, Some(&meta));
    let model = Model::from_safetensors(&bytes, 0.07)
        .unwrap()
        .with_crop(CROP)
        .unwrap();
    assert_eq!(
        (model.guidance(), model.obs_stride()),
        (GuidanceMode::Causal, stride)
    );
    let n = 12;
    let (images, coords) = frames(n, 9);
    let fl = model.frame_len();
    let mut memory = vec![0.0; model.stream_len(n)];
    let mut stream = Stream::new(&model, n, &mut memory).unwrap();
    assert!(stream.z_ctx().is_none());
    let mut scratch = vec![0.0; model.scratch_len(n)];
    let mut z = vec![0.0; model.d_model()];
    let mut streamed = Vec::new();
    for t in 0..n {
        stream.push(&images[t * fl..][..fl], coords[t]).unwrap();
        let kept: Vec<usize> = (0..=t).filter(|&k| kept_frame(k, t + 1, stride)).collect();
        let want = reference_outputs(&bytes, &a, CROP, &images, &coords, &kept);
        let got = stream.z_ctx().unwrap();
        let err = rel_err(got, want.last().unwrap());
        assert!(err < 1e-5, "stride {stride} frame {t}: rel err {err:e}");
        model
            .encode(&images[..(t + 1) * fl], &coords[..=t], &mut scratch, &mut z)
            .unwrap();
        assert!(
            got.iter().zip(&z).all(|(a, b)| a.to_bits() == b.to_bits()),
            "stride {stride} frame {t}: stream and encode differ"
        );
        streamed.push(got.to_vec());
    }
    // Cached outputs are final: later frames do not change them (causal). Off-stride
    // frames other than the newest are not kept.
    for (t, want) in streamed.iter().enumerate() {
        match stream.output(t) {
            Some(o) => assert_eq!(o, &want[..]),
            None => assert!(t % stride != 0 && t + 1 < n, "frame {t} lost"),
        }
    }
    assert!(matches!(
        stream.push(&images[..fl], coords[0]),
        Err(Error::CapacityExceeded { .. })
    ));
    // Rewind to the frame after an on-stride one (frame 6 is on every tested stride).
    stream.rewind(7).unwrap();
    assert!(stream.rewind(8).is_err());
    for t in 7..n {
        stream.push(&images[t * fl..][..fl], coords[t]).unwrap();
    }
    assert_eq!(stream.z_ctx().unwrap(), &streamed[n - 1][..]);
    if stride > 1 {
        // Frame 7 is off the stride: its output is gone once frame 8 arrives.
        assert!(stream.rewind(8).is_err());
    }
}

#[test]
fn streaming_equals_an_independent_full_forward() {
    check_stream(1);
}

#[test]
fn strided_streaming_equals_an_independent_full_forward() {
    check_stream(3);
    check_stream(2);
}

#[test]
fn the_guidance_mode_and_stride_come_from_the_model() {
    let a = tiny();
    let window = random_weights(&a, 4, true);
    let model = Model::from_safetensors(&window, 0.07)
        .unwrap()
        .with_crop(CROP)
        .unwrap();
    // No mode in the metadata: window (the reference), which never streams.
    assert_eq!(
        (model.guidance(), model.obs_stride()),
        (GuidanceMode::Window, 1)
    );
    let mut memory = vec![0.0; model.stream_len(4)];
    assert!(matches!(
        Stream::new(&model, 4, &mut memory),
        Err(Error::Unsupported { .. })
    ));
    // A manifest may set what the metadata leaves open ...
    let causal = model.clone().with_guidance(GuidanceMode::Causal).unwrap();
    Stream::new(&causal, 4, &mut memory).unwrap();
    assert_eq!(model.clone().with_obs_stride(4).unwrap().obs_stride(), 4);
    assert!(model.clone().with_obs_stride(0).is_err());
    // ... but not contradict it.
    let stated = random_weights_with(
        &a,
        4,
        Some(&[("guidance_mode", "causal"), ("obs_stride", "2")]),
    );
    let m = Model::from_safetensors(&stated, 0.07).unwrap();
    assert!(m.clone().with_guidance(GuidanceMode::Window).is_err());
    assert!(m.clone().with_guidance(GuidanceMode::Causal).is_ok());
    assert!(m.clone().with_obs_stride(3).is_err());
    assert!(m.with_obs_stride(2).is_ok());
    for (k, v) in [
        ("guidance_mode", "sliding"),
        ("obs_stride", "0"),
        ("obs_stride", "-1"),
        ("obs_stride", "3x"),
        ("obs_stride", "100000"),
    ] {
        let bad = random_weights_with(&a, 4, Some(&[(k, v)]));
        assert!(Model::from_safetensors(&bad, 0.07).is_err(), "{k} = {v}");
    }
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
    let causal = model.clone().with_guidance(GuidanceMode::Causal).unwrap();
    assert!(Stream::new(&causal, m + 1, &mut memory).is_err());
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
    assert!(model.step(&z[1..], p, p, &[0.0], &mut scratch).is_err());
    assert!(
        model
            .step(&z, Point::new(f32::NAN, 0.0), p, &[0.0], &mut scratch)
            .is_err()
    );
    assert!(
        model
            .step(&z, p, p, &[f32::INFINITY], &mut scratch)
            .is_err()
    );
    let mut tiny_scratch = vec![0.0; 10];
    assert!(model.step(&z, p, p, &[0.0], &mut tiny_scratch).is_err());
    let out = model.step(&z, p, p, &[0.0], &mut scratch).unwrap();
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
        &[false; 6],
        frame,
        &Guide::Extrapolator(Extrapolator::Quadratic),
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
            &[false; 6],
            frame,
            &Guide::Extrapolator(Extrapolator::Quadratic),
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
    let want = model.step(&z, pos, goal, &[0.25], &mut big).unwrap();
    let mut exact = vec![0.0; n];
    let got = model.step(&z, pos, goal, &[0.25], &mut exact).unwrap();
    assert_eq!(got.logits.map(f32::to_bits), want.logits.map(f32::to_bits));
    assert_eq!(got.magnitude.to_bits(), want.magnitude.to_bits());
    let mut short = vec![0.0; n - 1];
    assert!(matches!(
        model.step(&z, pos, goal, &[0.25], &mut short),
        Err(Error::BufferTooSmall { .. })
    ));
}

#[test]
fn a_layout_reopens_the_same_model_over_the_same_bytes() {
    let a = tiny();
    let meta = [("guidance_mode", "causal"), ("obs_stride", "2")];
    let bytes = random_weights_with(&a, 6, Some(&meta));
    let model = Model::from_safetensors(&bytes, 0.07)
        .unwrap()
        .with_crop(CROP)
        .unwrap();
    let layout = model.layout(&bytes).unwrap();
    // The same contents at another address open too; everything the model knew is kept.
    let copy = bytes.clone();
    let again = layout.open(&copy).unwrap();
    assert_eq!(again.architecture(), model.architecture());
    assert_eq!(
        (
            again.crop(),
            again.delta_max(),
            again.guidance(),
            again.obs_stride()
        ),
        (CROP, 0.07, GuidanceMode::Causal, 2)
    );
    let n = 5;
    let (images, coords) = frames(n, 2);
    let mut scratch = vec![0.0; model.scratch_len(n)];
    let (mut z1, mut z2) = (vec![0.0; model.d_model()], vec![0.0; model.d_model()]);
    model
        .encode(&images, &coords, &mut scratch, &mut z1)
        .unwrap();
    again
        .encode(&images, &coords, &mut scratch, &mut z2)
        .unwrap();
    assert_eq!(z1, z2);
    let step =
        |m: &Model<'_>, s: &mut [f32]| m.step(&z1, coords[0], Point::new(0.5, 0.5), &[0.25], s);
    assert_eq!(step(&model, &mut scratch), step(&again, &mut scratch));
    // Bytes of another length are refused, and so is a layout taken against bytes that
    // do not hold the tensors.
    assert!(matches!(
        layout.open(&bytes[1..]),
        Err(Error::LengthMismatch { .. })
    ));
    assert!(matches!(
        model.layout(&copy),
        Err(Error::InvalidWeights { .. })
    ));
}

#[test]
fn a_stream_state_borrows_nothing_and_refuses_another_model() {
    let a = tiny();
    let bytes = random_weights_with(&a, 4, Some(&[("guidance_mode", "causal")]));
    let model = Model::from_safetensors(&bytes, 0.07)
        .unwrap()
        .with_crop(CROP)
        .unwrap();
    let n = 4;
    let (images, coords) = frames(n, 5);
    let fl = model.frame_len();
    let mut memory = vec![0.0; model.stream_len(n)];
    let mut state = StreamState::new(&model, n, &mut memory).unwrap();
    let mut other = vec![0.0; model.stream_len(n)];
    let mut stream = Stream::new(&model, n, &mut other).unwrap();
    for t in 0..n {
        let image = &images[t * fl..][..fl];
        state.push(&model, &mut memory, image, coords[t]).unwrap();
        stream.push(image, coords[t]).unwrap();
        assert_eq!(state.z_ctx(&memory), stream.z_ctx());
    }
    assert_eq!(state.features(&memory, 2), stream.features(2));
    // A model of another stride (another cache layout) is refused, not misread.
    let strided = model.clone().with_obs_stride(2).unwrap();
    state.rewind(1).unwrap();
    assert!(matches!(
        state.push(&strided, &mut memory, &images[..fl], coords[1]),
        Err(Error::Unsupported { .. })
    ));
    // Memory too short for the layout is an error; so are reads past it.
    assert!(matches!(
        state.push(&model, &mut memory[1..], &images[..fl], coords[1]),
        Err(Error::BufferTooSmall { .. })
    ));
    assert_eq!(state.z_ctx(&[]), None);
    state.clear();
    assert!(state.is_empty() && state.z_ctx(&memory).is_none());
}

/// Every encoder part has the shape the architecture gives it, and layer indices past the
/// encoder are errors.
#[test]
fn encoder_parts_have_the_architecture_shapes() {
    let a = tiny();
    let bytes = random_weights(&a, 3, true);
    let m = Model::from_safetensors(&bytes, 0.05).unwrap();
    let last = a.cnn_channels.as_slice()[a.n_convs()];
    let coord_in = 4 * a.coord_freqs;
    for (which, n_in, n_out) in [
        (EncoderLinear::CnnProj, last, a.cnn_feat),
        (EncoderLinear::CoordHidden, coord_in, a.coord_hidden),
        (EncoderLinear::CoordOut, a.coord_hidden, a.coord_out),
        (EncoderLinear::ObsProj, a.cnn_feat + a.coord_out, a.d_model),
        (EncoderLinear::InProj(1), a.d_model, 3 * a.d_model),
        (EncoderLinear::OutProj(0), a.d_model, a.d_model),
        (EncoderLinear::FeedForward(0), a.d_model, a.d_ff),
        (EncoderLinear::FeedForwardOut(1), a.d_ff, a.d_model),
    ] {
        let l = m.encoder_linear(which).unwrap();
        assert_eq!((l.n_in(), l.n_out()), (n_in, n_out), "{which:?}");
    }
    for which in [
        EncoderNorm::Attention(0),
        EncoderNorm::FeedForward(1),
        EncoderNorm::Final,
    ] {
        let (w, b) = m.encoder_norm(which).unwrap();
        assert_eq!((w.len(), b.len()), (a.d_model, a.d_model), "{which:?}");
    }
    let past = a.n_layers;
    assert!(m.encoder_linear(EncoderLinear::InProj(past)).is_err());
    assert!(
        m.encoder_linear(EncoderLinear::FeedForwardOut(past))
            .is_err()
    );
    assert!(m.encoder_norm(EncoderNorm::Attention(past)).is_err());
}
