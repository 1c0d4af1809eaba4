//! The native side of the browser bench (web/bench.html): the same work per frame — a full
//! RGBA frame of the embedded clip pushed into the embedded student, then a prediction of
//! `predict` frames — timed on this machine's native runtime.
//!
//! `cargo run --release -p sutureformer-wasm --example bench_native -- [frames] [predict]`
//! prints `{"frames": .., "predict": .., "ms_per_frame_median": .., "ms_per_frame": [..]}`.

use std::time::Instant;

use sutureformer_wasm::clip::SynthClip;
use sutureformer_wasm::embedded;
use sutureformer_wasm::predictor::Predictor;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let frames: usize = args.next().map_or(Ok(24), |a| a.parse())?;
    let predict: usize = args.next().map_or(Ok(40), |a| a.parse())?;
    let mut clip = SynthClip::embedded()?;
    let f = clip.frame_size();
    let (w, h) = (f.width(), f.height());
    let labels = clip.labels().to_vec();
    let mut rgba = Vec::new();
    for t in 0..frames.min(labels.len()) {
        let mut out = vec![0u8; w as usize * h as usize * 4];
        clip.render_rgba(t as u32, &mut out)?;
        rgba.push(out);
    }
    let mut p = Predictor::new(embedded::bundle()?, None)?;
    let mut ms = Vec::new();
    for (t, frame) in rgba.iter().enumerate() {
        let l = labels[t];
        let start = Instant::now();
        p.push_rgba(frame, w, h, l.x as f64, l.y as f64, l.confidence)?;
        p.predict(predict)?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    let mut sorted = ms.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
    let list: Vec<String> = ms.iter().map(|v| format!("{v:.4}")).collect();
    println!(
        "{{\"frames\": {}, \"predict\": {predict}, \"ms_per_frame_median\": {median:.4}, \"ms_per_frame\": [{}]}}",
        ms.len(),
        list.join(", ")
    );
    Ok(())
}
