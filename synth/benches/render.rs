//! Rendering cost: a full 1264×902 frame, a 128×128 crop around the tip, and building a
//! clip (its tissue texture).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use sutureformer_synth::{Generator, SceneConfig};

fn bench(c: &mut Criterion) {
    let generator = Generator::new(SceneConfig::default(), 2024).expect("default config");
    let clip = generator.clip(1, 3);
    let [w, h] = clip.frame_size();
    let frame = clip.keyframes()[2].frame;
    let [tx, ty] = clip.tip(frame).expect("frame in range");
    let (x0, y0) = (tx.round() as i64 - 64, ty.round() as i64 - 64);
    let mut full = vec![0u8; (w * h * 3) as usize];
    let mut crop = vec![0u8; 128 * 128 * 3];
    c.bench_function("full_frame_1264x902", |b| {
        b.iter(|| clip.render(black_box(frame), &mut full))
    });
    c.bench_function("crop_128x128", |b| {
        b.iter(|| clip.render_window(black_box(frame), x0, y0, 128, 128, &mut crop))
    });
    let mut g = c.benchmark_group("clip");
    g.sample_size(10);
    g.bench_function("build_clip", |b| b.iter(|| generator.clip(black_box(1), 3)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
