//! Benchmarks of the native runtime: `cargo bench -p sutureformer-core --bench model`.
//!
//! For the golden-shaped teacher and student bundles and for random weights of the
//! reference sizes (WEIGHTS.md; generated in memory): the CNN of one frame (throughput in
//! convolution FLOPs, 2 per multiply-accumulate, so criterion's `elem/s` reads as
//! FLOP/s), `encode` of a clip of T = 8 and 16 frames, one streamed frame at T = 8 and
//! T = 256, and one policy step.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sutureformer_core::geometry::Point;
use sutureformer_core::model::{Architecture, Dims, Model, Stream};
use sutureformer_core::observe::GuidanceMode;

/// The reference student of WEIGHTS.md.
fn reference_student() -> Architecture {
    Architecture {
        cnn_channels: Dims::new(&[4, 16, 16, 32, 32, 64, 64]).unwrap(),
        cnn_strides: Dims::new(&[2, 2, 1, 2, 1, 2]).unwrap(),
        cnn_feat: 128,
        coord_freqs: 16,
        coord_hidden: 64,
        coord_out: 32,
        d_model: 128,
        n_heads: 4,
        d_ff: 256,
        n_layers: 2,
        max_len: 512,
        step_dim: 16,
        step_inputs: 1,
        dir_hidden: Dims::new(&[128, 64]).unwrap(),
        mag_hidden: Dims::new(&[64, 32]).unwrap(),
    }
}

fn bench_model(c: &mut Criterion, label: &str, bytes: &[u8], heavy: bool) {
    let model = Model::from_safetensors(bytes, 0.05)
        .unwrap()
        .with_guidance(GuidanceMode::Causal)
        .unwrap();
    let fl = model.frame_len();
    let max_t = 256;
    let mut rng = common::Rng(7);
    let images: Vec<f32> = (0..16 * fl).map(|_| 0.5 + 0.5 * rng.uniform()).collect();
    let coords: Vec<Point> = (0..max_t)
        .map(|i| Point::new(0.3 + 0.001 * i as f32, 0.6 - 0.001 * i as f32))
        .collect();
    let mut scratch = vec![0.0f32; model.scratch_len(16)];
    let mut z = vec![0.0f32; model.d_model()];
    let flops = 2 * model.conv_macs();

    let mut g = c.benchmark_group(label);
    if heavy {
        g.sample_size(10)
            .warm_up_time(Duration::from_secs(1))
            .measurement_time(Duration::from_secs(5));
    }
    let mut feat = vec![0.0f32; model.architecture().cnn_feat];
    g.throughput(Throughput::Elements(flops));
    g.bench_function("cnn per frame (conv FLOP/s)", |b| {
        b.iter(|| {
            model
                .frame_features(black_box(&images[..fl]), &mut scratch, &mut feat)
                .unwrap()
        })
    });
    for t in [8, 16] {
        g.throughput(Throughput::Elements(flops * t as u64));
        g.bench_function(format!("encode T={t} (conv FLOP/s)"), |b| {
            b.iter(|| {
                model
                    .encode(
                        black_box(&images[..t * fl]),
                        &coords[..t],
                        &mut scratch,
                        &mut z,
                    )
                    .unwrap()
            })
        });
    }
    let mut memory = vec![0.0f32; model.stream_len(max_t)];
    let mut stream = Stream::new(&model, max_t, &mut memory).unwrap();
    let frame = |i: usize| &images[(i % 16) * fl..][..fl];
    for t in [8usize, 256] {
        while stream.len() < t - 1 {
            let i = stream.len();
            stream.push(frame(i), coords[i]).unwrap();
        }
        stream.rewind(t - 1).unwrap();
        g.throughput(Throughput::Elements(flops));
        g.bench_function(format!("stream frame at T={t} (conv FLOP/s)"), |b| {
            b.iter(|| {
                stream.rewind(t - 1).unwrap();
                stream.push(black_box(frame(t - 1)), coords[t - 1]).unwrap();
            })
        });
    }
    g.throughput(Throughput::Elements(1));
    let (pos, goal) = (Point::new(0.4, 0.5), Point::new(0.45, 0.48));
    g.bench_function("policy step", |b| {
        b.iter(|| {
            model
                .step(black_box(&z), pos, goal, &[3.0 / 7.0], &mut scratch)
                .unwrap()
        })
    });
    g.finish();
}

fn golden(c: &mut Criterion) {
    bench_model(
        c,
        "golden teacher-shaped",
        include_bytes!("../../tests/golden/teacher-causal/weights.safetensors"),
        false,
    );
    bench_model(
        c,
        "golden student-shaped",
        include_bytes!("../../tests/golden/student-causal/weights.safetensors"),
        false,
    );
}

fn reference(c: &mut Criterion) {
    let student = common::random_weights(&reference_student(), 11, true);
    bench_model(c, "reference student", &student, true);
    let teacher = common::random_weights(&Architecture::teacher(), 12, true);
    bench_model(c, "reference teacher", &teacher, true);
}

criterion_group!(benches, golden, reference);
criterion_main!(benches);
