//! Benchmarks of the core's hot spots: `cargo bench -p sutureformer-core`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use sutureformer_core::annotate::{Keyframe, Label, densify, scratch_len};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::metrics::frechet;

fn bench_frechet(c: &mut Criterion) {
    let n = 1000;
    let p: Vec<PixelPoint> = (0..n)
        .map(|i| {
            let t = i as f64 * 0.01;
            PixelPoint::new(600.0 + 300.0 * libm::cos(t), 450.0 + 300.0 * libm::sin(t))
        })
        .collect();
    let q: Vec<PixelPoint> = p
        .iter()
        .map(|a| PixelPoint::new(a.x + 3.0, a.y - 2.0))
        .collect();
    let mut row = vec![0.0; n];
    c.bench_function("frechet n=m=1000", |b| {
        b.iter(|| frechet(black_box(&p), black_box(&q), &mut row).unwrap())
    });
}

fn bench_densify(c: &mut Criterion) {
    let frame = FrameSize::new(1264, 902).unwrap();
    let keys: Vec<Keyframe> = (0..9)
        .map(|i| Keyframe {
            frame_index: (i * 299 / 8) as u32,
            x: 300.0 + 80.0 * i as f64,
            y: 450.0 + 120.0 * libm::sin(i as f64),
        })
        .collect();
    let mut scratch = vec![0.0; scratch_len(keys.len())];
    let mut out = vec![Label::default(); 300];
    c.bench_function("densify 9 keyframes over 300 frames", |b| {
        b.iter(|| densify(black_box(&keys), frame, &mut scratch, &mut out).unwrap())
    });
}

fn bench_extrapolate(c: &mut Criterion) {
    let frame = FrameSize::new(1264, 902).unwrap();
    let obs: Vec<Point> = (0..40)
        .map(|i| {
            let t = i as f32 * 0.05;
            Point::new(0.5 + 0.2 * libm::cosf(t), 0.5 + 0.2 * libm::sinf(t))
        })
        .collect();
    let mut out = vec![Point::default(); 60];
    for e in [Extrapolator::Quadratic, Extrapolator::Circle] {
        c.bench_function(
            &format!("extrapolate {} 40 obs -> 60 goals", e.name()),
            |b| b.iter(|| e.extrapolate(black_box(&obs), frame, &mut out).unwrap()),
        );
    }
}

criterion_group!(benches, bench_frechet, bench_densify, bench_extrapolate);
criterion_main!(benches);
