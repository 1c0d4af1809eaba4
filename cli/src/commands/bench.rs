//! `sutureformer bench`: the native runtime against tract on the same bundle, in one run.
//!
//! Every figure is the median of `repeats` timed runs after 0.2 s of warm-up, on one
//! thread:
//!
//! - per clip: encoding a clip of `T` frames;
//! - per frame: the cost of a new frame arriving in a live clip of `T` frames — for the
//!   native runtime on a `causal` model one [`Stream`] push (one CNN pass plus attention
//!   over the cached keys and values); for `window` models, and for tract (the ONNX
//!   contract has no cache), a full re-encode of the `T` frames;
//! - policy step, and whole-clip prediction (encode plus a rollout of `P` steps);
//! - onnxruntime on the same graphs and the frames the native runtime encodes, when the
//!   training venv has it (`models/train/bench_ort.py`, run as a child process);
//! - with `--layers`, every convolution alone (GFLOP/s and the fraction of the peak), and
//!   every other kind of operation of the encoder alone, summed over one streamed push
//!   (`causal`) or clip encode (`window`), with its share of the measured whole;
//! - native convolution throughput: `2 × MACs` of the CNN over the time of one frame's
//!   CNN features (`Model::frame_features`, which also repacks the weights, a cost a
//!   stream pays once — so the figure is a slight underestimate), against this core's
//!   mul+add peak measured by [`peak_gflops`].

use std::hint::black_box;
use std::time::Instant;

use serde::Serialize;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::model::{Model, Runtime, Stream};
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::rollout::{Encode, Policy, predict};
use sutureformer_core::step_input::StepIndex;

use std::path::PathBuf;

use sutureformer_eval::bundle::{Bundle, BundleError};

use crate::error::Error;

/// Options of a bench run.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Observed frames `T` per clip.
    pub frames: usize,
    /// Predicted steps `P` of the whole-clip prediction.
    pub predict: usize,
    /// Timed runs per figure (the median is reported).
    pub repeats: usize,
    /// Also time every convolution and every other kind of operation alone.
    pub layers: bool,
    /// Also time onnxruntime (through the training venv).
    pub onnxruntime: bool,
}

/// Streamed per-frame cost at two clip lengths (causal models only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StreamScaling {
    /// Native ms per pushed frame with 7 frames already cached.
    pub ms_per_frame_at_8: f64,
    /// Native ms per pushed frame with 255 frames already cached.
    pub ms_per_frame_at_256: f64,
    /// `ms_per_frame_at_256 / ms_per_frame_at_8`.
    pub ratio: f64,
}

/// One convolution of the CNN, timed alone (`bench --layers`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayerTiming {
    /// Its index in the CNN.
    pub index: usize,
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Stride.
    pub stride: usize,
    /// Side of its square input.
    pub input: usize,
    /// Side of its square output.
    pub output: usize,
    /// Multiply-adds.
    pub macs: u64,
    /// Median ms of one `forward_packed` (repacking excluded: a stream packs once).
    pub ms: f64,
    /// `2 · macs / ms`, GFLOP/s.
    pub gflops: f64,
    /// `gflops / peak_gflops`.
    pub fraction_of_peak: f64,
}

/// Times every convolution of `model` alone on deterministic inputs: median of `repeats`
/// batches of calls (each batch at least ~0.5 ms), against `peak` GFLOP/s.
pub fn layer_timings(
    model: &Model<'_>,
    repeats: usize,
    peak: f64,
) -> Result<Vec<LayerTiming>, sutureformer_core::Error> {
    let mut out = Vec::new();
    for index in 0..model.architecture().n_convs() {
        let (conv, side) = model.conv_layer(index)?;
        let o = conv.out_size(side);
        let mut packed = vec![0.0; conv.packed_len()];
        conv.pack(&mut packed)?;
        let input: Vec<f32> = (0..conv.c_in() * side * side)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
            .collect();
        let mut work = vec![0.0; conv.packed_work_len(side, side)];
        let mut y = vec![0.0; conv.c_out() * o * o];
        let macs = (o * o * conv.c_in() * conv.c_out() * 9) as u64;
        // Calls per timed batch: about 0.5 ms at 20 GFLOP/s.
        let batch = (1e7 / (2.0 * macs as f64)).ceil().max(1.0) as usize;
        let ms = median_ms(repeats, || {
            for _ in 0..batch {
                conv.forward_packed(&packed, &input, side, side, true, &mut work, &mut y)?;
            }
            black_box(&mut y);
            Ok::<(), sutureformer_core::Error>(())
        })? / batch as f64;
        let gflops = 2.0 * macs as f64 / (ms * 1e-3) / 1e9;
        out.push(LayerTiming {
            index,
            c_in: conv.c_in(),
            c_out: conv.c_out(),
            stride: conv.stride(),
            input: side,
            output: o,
            macs,
            ms,
            gflops,
            fraction_of_peak: gflops / peak,
        });
    }
    Ok(out)
}

/// One kind of operation of the encoder, timed alone on the model's own shapes and
/// weights and summed over one encode (`bench --layers`): a streamed push for a `causal`
/// model (one frame, attending to the cached ones), a clip encode for a `window` model
/// (every kept frame; its Linears run on all tokens at once, as the encoder does).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OpTiming {
    /// What it is.
    pub op: String,
    /// Its shape, for people.
    pub shape: String,
    /// Calls per encode (layers × tokens or frames).
    pub calls: usize,
    /// Median µs of all its calls in one encode.
    pub us: f64,
    /// Multiply-adds per encode, where it has them.
    pub macs: u64,
    /// `2 · macs / us`, GFLOP/s (0 where it has no multiply-adds).
    pub gflops: f64,
    /// `gflops / peak_gflops`.
    pub fraction_of_peak: f64,
    /// `us` over the measured encode it is part of.
    pub share: f64,
}

/// Median µs of one call of `f`: batches of calls of at least ~0.2 ms each.
fn time_us<E>(repeats: usize, mut f: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    let start = Instant::now();
    f()?;
    let once = start.elapsed().as_secs_f64().max(1e-7);
    let batch = (2e-4 / once).ceil().clamp(1.0, 1e6) as usize;
    let ms = median_ms(repeats, || {
        for _ in 0..batch {
            f()?;
        }
        Ok(())
    })?;
    Ok(ms * 1e3 / batch as f64)
}

/// Deterministic values in `[-0.5, 0.5)`.
fn values(n: usize, seed: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((i + seed) * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect()
}

/// Times every kind of operation of one encode of `model` at `t` observed frames alone
/// (see [`OpTiming`]); `conv_ms` the convolutions' own timings ([`layer_timings`]) and
/// `encode_ms` the measured whole (a push or a clip) that the shares divide.
pub fn op_timings(
    model: &Model<'_>,
    t: usize,
    repeats: usize,
    peak: f64,
    conv: &[LayerTiming],
    encode_ms: f64,
) -> Result<Vec<OpTiming>, sutureformer_core::Error> {
    use sutureformer_core::model::{
        EncoderLinear as L, EncoderNorm as N, check_finite, coord_features, kept_frame,
    };
    use sutureformer_core::nn;
    let a = model.architecture();
    let stride = model.obs_stride();
    let kept = (0..t).filter(|&k| kept_frame(k, t, stride)).count();
    // Tokens encoded, and the keys each attends to.
    let causal = model.guidance() == GuidanceMode::Causal;
    let (frames, visible): (usize, Vec<usize>) = if causal {
        (1, vec![kept])
    } else {
        (kept, (1..=kept).collect())
    };
    let n = visible.len();
    let d = a.d_model;
    let mut ops = Vec::new();
    let mut push = |op: &str, shape: String, calls: usize, us: f64, macs: u64| {
        let gflops = if us > 0.0 {
            2.0 * macs as f64 / (us * 1e3)
        } else {
            0.0
        };
        ops.push(OpTiming {
            op: op.to_string(),
            shape,
            calls,
            us,
            macs,
            gflops,
            fraction_of_peak: gflops / peak,
            share: us / (encode_ms * 1e3),
        });
    };
    let conv_us: f64 = conv.iter().map(|l| l.ms * 1e3).sum::<f64>() * frames as f64;
    let conv_macs: u64 = conv.iter().map(|l| l.macs).sum::<u64>() * frames as u64;
    // Every encoded frame's values are checked finite before its convolutions.
    let frame = values(model.frame_len(), 3);
    let check_us = frames as f64 * time_us(repeats, || check_finite("frame", &frame))?;
    push(
        "input check (finite frame)",
        format!("{} values", model.frame_len()),
        frames,
        check_us,
        0,
    );
    push(
        "convolutions",
        format!("{} layers × {frames} frame(s)", conv.len()),
        conv.len() * frames,
        conv_us,
        conv_macs,
    );
    // A Linear on `rows` inputs at once (one a call where the encoder runs it so).
    let linear = |which: L,
                  rows: usize,
                  together: bool|
     -> Result<(String, f64, u64), sutureformer_core::Error> {
        let lin = model.encoder_linear(which)?;
        let (i, o) = (lin.n_in(), lin.n_out());
        let xs = values(rows * i, 1);
        let mut ys = vec![0.0; rows * o];
        let us = if together {
            time_us(repeats, || lin.forward_many(rows, &xs, &mut ys))?
        } else {
            rows as f64 * time_us(repeats, || lin.forward(&xs[..i], &mut ys[..o]))?
        };
        Ok((format!("{i} → {o}"), us, (rows * i * o) as u64))
    };
    let last = a.cnn_channels.as_slice()[a.n_convs()];
    let side = conv.last().map_or(0, |l| l.output);
    let planes = values(last * side * side, 2);
    let mut pooled = vec![0.0; last];
    let us = time_us(repeats, || {
        nn::mean_pool(&planes, last, side * side, &mut pooled)
    })?;
    push(
        "mean pool",
        format!("{last} × {side}²"),
        frames,
        us * frames as f64,
        0,
    );
    let (shape, us, macs) = linear(L::CnnProj, frames, false)?;
    push("cnn_proj", shape, frames, us, macs);
    let mut feats = vec![0.0; a.coord_freqs * 4];
    let p = Point::new(0.41, 0.57);
    let us = time_us(repeats, || coord_features(p, &mut feats))?;
    push(
        "coordinate features (sin, cos)",
        format!("4 × {}", a.coord_freqs),
        n,
        us * n as f64,
        0,
    );
    let (s0, u0, m0) = linear(L::CoordHidden, n, false)?;
    let (s1, u1, m1) = linear(L::CoordOut, n, false)?;
    push(
        "coordinate encoder",
        format!("{s0}, {s1}"),
        2 * n,
        u0 + u1,
        m0 + m1,
    );
    let (shape, us, macs) = linear(L::ObsProj, n, true)?;
    push("obs_proj", shape, n, us, macs);
    let (mut qkv, mut out, mut ff, mut ffo) = (
        (String::new(), 0.0, 0),
        (String::new(), 0.0, 0),
        (String::new(), 0.0, 0),
        (String::new(), 0.0, 0),
    );
    let add = |acc: &mut (String, f64, u64), (s, u, m): (String, f64, u64)| {
        acc.0 = s;
        acc.1 += u;
        acc.2 += m;
    };
    let mut attn_us = 0.0;
    let mut norm_us = 0.0;
    let mut gelu_us = 0.0;
    let heads = a.n_heads;
    let kv = values(2 * d * kept.max(1), 3);
    let q = values(d, 4);
    let mut scores = vec![0.0; kept.max(1)];
    let mut o = vec![0.0; d];
    let mut h = values(d, 5);
    let pre_gelu = values(n * a.d_ff, 6);
    let mut hidden = pre_gelu.clone();
    for l in 0..a.n_layers {
        add(&mut qkv, linear(L::InProj(l), n, true)?);
        add(&mut out, linear(L::OutProj(l), n, true)?);
        add(&mut ff, linear(L::FeedForward(l), n, true)?);
        add(&mut ffo, linear(L::FeedForwardOut(l), n, true)?);
        for &v in &visible {
            attn_us += time_us(repeats, || {
                nn::attend(&q, &kv[..2 * d * v], heads, &mut scores, &mut o)
            })?;
        }
        for which in [N::Attention(l), N::FeedForward(l)] {
            let (w, b) = model.encoder_norm(which)?;
            norm_us += n as f64 * time_us(repeats, || nn::layer_norm(&mut h, w, b))?;
        }
        gelu_us += time_us(repeats, || {
            hidden.copy_from_slice(&pre_gelu);
            nn::gelu(&mut hidden);
            Ok::<(), sutureformer_core::Error>(())
        })?;
    }
    let layers = a.n_layers;
    push("q, k, v projection", qkv.0, layers * n, qkv.1, qkv.2);
    let attn_macs: u64 = visible.iter().map(|&v| (2 * v * d) as u64).sum::<u64>() * layers as u64;
    push(
        "attention",
        format!(
            "{heads} heads over {} key(s)",
            visible.last().copied().unwrap_or(0)
        ),
        layers * n,
        attn_us,
        attn_macs,
    );
    push("attention output", out.0, layers * n, out.1, out.2);
    push("feed-forward in", ff.0, layers * n, ff.1, ff.2);
    push(
        "GELU (libm erff)",
        format!("{n} × {}", a.d_ff),
        layers,
        gelu_us,
        0,
    );
    push("feed-forward out", ffo.0, layers * n, ffo.1, ffo.2);
    let (w, b) = model.encoder_norm(N::Final)?;
    norm_us += n as f64 * time_us(repeats, || nn::layer_norm(&mut h, w, b))?;
    push(
        "LayerNorm",
        format!("{d}"),
        (2 * layers + 1) * n,
        norm_us,
        0,
    );
    Ok(ops)
}

/// What `bench` measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The bundle's name.
    pub model: String,
    /// Its guidance mode.
    pub guidance: String,
    /// `T`.
    pub frames: usize,
    /// `P`.
    pub predict: usize,
    /// Native encode of a `T`-frame clip, ms.
    pub native_ms_per_clip: f64,
    /// tract encode of a `T`-frame clip, ms.
    pub onnx_ms_per_clip: f64,
    /// Native cost of one new frame, ms.
    pub native_ms_per_frame: f64,
    /// tract cost of one new frame (a full re-encode), ms.
    pub onnx_ms_per_frame: f64,
    /// Native policy step, ms.
    pub native_ms_per_step: f64,
    /// tract policy step, ms.
    pub onnx_ms_per_step: f64,
    /// Native whole-clip prediction, ms.
    pub native_ms_per_prediction: f64,
    /// tract whole-clip prediction, ms.
    pub onnx_ms_per_prediction: f64,
    /// `onnx_ms_per_clip / native_ms_per_clip` (above 1: native is faster).
    pub ratio: f64,
    /// `onnx_ms_per_frame / native_ms_per_frame`.
    pub ratio_per_frame: f64,
    /// `onnx_ms_per_prediction / native_ms_per_prediction`.
    pub ratio_per_prediction: f64,
    /// Native CNN time of one frame, ms.
    pub native_cnn_ms_per_frame: f64,
    /// Native convolution throughput, GFLOP/s (2 per multiply-add).
    pub native_conv_gflops: f64,
    /// This core's measured mul+add peak, GFLOP/s.
    pub peak_gflops: f64,
    /// `native_conv_gflops / peak_gflops`.
    pub conv_fraction_of_peak: f64,
    /// Streamed per-frame scaling with clip length (causal models).
    pub stream: Option<StreamScaling>,
    /// Every convolution timed alone (`--layers`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub layers: Vec<LayerTiming>,
    /// Every kind of operation of one push (causal) or clip (window) timed alone
    /// (`--layers`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub ops: Vec<OpTiming>,
    /// onnxruntime on the same bundle, when the training venv has it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub onnxruntime: Option<OrtTiming>,
}

/// onnxruntime's timing of the bundle's graphs (`models/train/bench_ort.py`, one thread,
/// on the frames the native runtime encodes).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, Serialize)]
pub struct OrtTiming {
    /// Its version.
    pub onnxruntime: String,
    /// Frames it encoded (the kept frames of `T` under the bundle's stride).
    pub frames_encoded: usize,
    /// Median ms per clip.
    pub ms_per_clip: f64,
    /// Median ms per policy step.
    pub ms_per_step: f64,
}

/// The venv Python and the script that time onnxruntime: `SUTUREFORMER_VENV` (default
/// `~/.cache/sutureformer/venv`) and `models/train/bench_ort.py` of this source tree.
fn ort_command() -> Option<(PathBuf, PathBuf)> {
    let venv = std::env::var_os("SUTUREFORMER_VENV")
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/sutureformer/venv"))
        })?;
    let python = venv.join("bin/python");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/train/bench_ort.py");
    (python.is_file() && script.is_file()).then_some((python, script))
}

/// Runs `bench_ort.py` on `dir`; `None` (with the reason on stderr) when it cannot.
fn time_onnxruntime(dir: &std::path::Path, frames: usize, repeats: usize) -> Option<OrtTiming> {
    let Some((python, script)) = ort_command() else {
        eprintln!(
            "bench: no training venv, so no onnxruntime column (models/train/setup-venv.sh, then ~/.cache/sutureformer/venv/bin/python models/train/bench_ort.py --model DIR)"
        );
        return None;
    };
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg("--model")
        .arg(dir)
        .args([
            "--frames",
            &frames.to_string(),
            "--repeats",
            &repeats.to_string(),
        ])
        .output();
    match out {
        Ok(o) if o.status.success() => match serde_json::from_slice(&o.stdout) {
            Ok(t) => Some(t),
            Err(e) => {
                eprintln!("bench: {}: unreadable output: {e}", script.display());
                None
            }
        },
        Ok(o) => {
            eprintln!(
                "bench: {} failed: {}",
                script.display(),
                String::from_utf8_lossy(&o.stderr).trim()
            );
            None
        }
        Err(e) => {
            eprintln!("bench: {}: {e}", python.display());
            None
        }
    }
}

/// Median wall time in ms of `repeats` runs of `f`, after warming up (caches, page
/// faults, the CPU's clock) by running it for at least 0.2 s.
fn median_ms<E>(repeats: usize, mut f: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    let warm = Instant::now();
    while warm.elapsed().as_secs_f64() < 0.2 {
        f()?;
    }
    let mut times = Vec::with_capacity(repeats.max(1));
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// Deterministic inputs: `T` frames of values in `[0, 1)` and coordinates on a diagonal.
fn inputs(model: &Model<'_>, t: usize) -> (Vec<f32>, Vec<Point>) {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let images = (0..t * model.frame_len())
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect();
    let coords = (0..t)
        .map(|i| Point::new(0.3 + 0.002 * i as f32, 0.4 + 0.001 * i as f32))
        .collect();
    (images, coords)
}

/// This core's f32 mul+add peak in GFLOP/s, measured with register-resident independent
/// `acc = acc * m + a` chains (separate multiply and add, as the runtime computes them).
/// The chains are compiled for the baseline target and, on x86-64, written with AVX2 and
/// AVX-512F intrinsics (the code paths the runtime's convolution dispatches to); the best
/// of a few chain counts and vector widths the CPU supports is reported.
///
/// The vector chains are intrinsics, not arrays left to the auto-vectoriser: on a Zen 5
/// core (2026-12-21) the array loops ran at 70–105 GFLOP/s, the intrinsics at 228, and
/// the runtime's own convolutions reached 155: the array version had turned the "peak"
/// into a figure the kernels exceeded by half.
pub fn peak_gflops() -> f64 {
    let mut best = chains::<4, 8>()
        .max(chains::<4, 12>())
        .max(chains::<4, 16>());
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            best = best.max(unsafe { peak_avx2() });
        }
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            best = best.max(unsafe { peak_avx512() });
        }
    }
    best
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn peak_avx2() -> f64 {
    use std::arch::x86_64::{__m256, _mm256_add_ps, _mm256_mul_ps, _mm256_set1_ps};
    /// `N` chains of 8 lanes.
    #[target_feature(enable = "avx2")]
    fn run<const N: usize>() -> f64 {
        let (m, a) = (
            _mm256_set1_ps(black_box(0.999_99)),
            _mm256_set1_ps(black_box(1e-6)),
        );
        let mut acc: [__m256; N] = [_mm256_set1_ps(1e-3); N];
        timed_rounds(8 * N, || {
            for _ in 0..ROUND {
                for v in acc.iter_mut() {
                    *v = _mm256_add_ps(_mm256_mul_ps(*v, m), a);
                }
            }
            black_box(&mut acc);
        })
    }
    run::<8>().max(run::<12>()).max(run::<16>())
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn peak_avx512() -> f64 {
    use std::arch::x86_64::{__m512, _mm512_add_ps, _mm512_mul_ps, _mm512_set1_ps};
    /// `N` chains of 16 lanes.
    #[target_feature(enable = "avx512f")]
    fn run<const N: usize>() -> f64 {
        let (m, a) = (
            _mm512_set1_ps(black_box(0.999_99)),
            _mm512_set1_ps(black_box(1e-6)),
        );
        let mut acc: [__m512; N] = [_mm512_set1_ps(1e-3); N];
        timed_rounds(16 * N, || {
            for _ in 0..ROUND {
                for v in acc.iter_mut() {
                    *v = _mm512_add_ps(_mm512_mul_ps(*v, m), a);
                }
            }
            black_box(&mut acc);
        })
    }
    run::<8>().max(run::<16>()).max(run::<24>())
}

/// Iterations of one timed round of a peak measurement.
const ROUND: usize = 100_000;

/// GFLOP/s of `round`, which runs [`ROUND`] mul+add steps of `lanes` values, repeated
/// until 0.2 s have passed.
#[inline(always)]
fn timed_rounds(lanes: usize, mut round: impl FnMut()) -> f64 {
    let (start, mut iters) = (Instant::now(), 0usize);
    while start.elapsed().as_secs_f64() < 0.2 {
        round();
        iters += ROUND;
    }
    (2 * lanes * iters) as f64 / start.elapsed().as_secs_f64() / 1e9
}

/// GFLOP/s of `N` independent chains of `L` lanes, run in rounds until 0.2 s have passed.
#[inline(always)]
fn chains<const L: usize, const N: usize>() -> f64 {
    let mut acc = [[0.0f32; L]; N];
    for (i, r) in acc.iter_mut().enumerate() {
        *r = [i as f32 * 1e-3; L];
    }
    let (m, a) = (black_box(0.999_99f32), black_box(1e-6f32));
    timed_rounds(L * N, || {
        for _ in 0..ROUND {
            for r in acc.iter_mut() {
                for v in r.iter_mut() {
                    *v = *v * m + a;
                }
            }
        }
        black_box(&mut acc);
    })
}

/// Runs every measurement on `bundle`.
pub fn measure(bundle: &Bundle, options: Options) -> Result<Report, BundleError> {
    let model = bundle.native()?;
    let mut onnx = bundle.onnx()?;
    let (t, p, n) = (
        options.frames.max(1),
        options.predict.max(1),
        options.repeats,
    );
    let core_err = |source| BundleError::Invalid {
        dir: bundle.dir().to_path_buf(),
        source: sutureformer_bundle::BundleError::Weights { source },
    };
    let (images, coords) = inputs(&model, t);
    let frame = FrameSize::new(1264, 902).map_err(core_err)?;
    let d = model.d_model();
    let mut scratch = vec![0.0; model.scratch_len(t)];
    let mut z = vec![0.0; d];

    let native_clip =
        median_ms(n, || model.encode(&images, &coords, &mut scratch, &mut z)).map_err(core_err)?;
    let onnx_clip = median_ms(n, || onnx.encode(&images, &coords, &mut z))?;

    let causal = bundle.guidance() == GuidanceMode::Causal;
    let frame_len = model.frame_len();
    // A stream rewinds only to just after a frame it keeps (on the stride), so under
    // stride S the timed push is frame `len - 1` with `len - 2` on the stride: `len` is
    // rounded down to the nearest such length (16 -> 14, 256 -> 254 at S = 3).
    let stride = model.obs_stride();
    let push_ms = |len: usize| -> Result<f64, sutureformer_core::Error> {
        let len = if len >= 2 {
            len - (len - 2) % stride
        } else {
            len
        };
        let (imgs, pts) = inputs(&model, len);
        let mut memory = vec![0.0; model.stream_len(len)];
        let mut stream = Stream::new(&model, len, &mut memory)?;
        for (i, pt) in pts.iter().enumerate().take(len - 1) {
            stream.push(&imgs[i * frame_len..(i + 1) * frame_len], *pt)?;
        }
        median_ms(n, || {
            stream.rewind(len - 1)?;
            stream.push(&imgs[(len - 1) * frame_len..], pts[len - 1])
        })
    };
    let native_frame = if causal {
        push_ms(t).map_err(core_err)?
    } else {
        native_clip
    };
    let stream = if causal && model.architecture().max_len >= 256 {
        let (a, b) = (
            push_ms(8).map_err(core_err)?,
            push_ms(256).map_err(core_err)?,
        );
        Some(StreamScaling {
            ms_per_frame_at_8: a,
            ms_per_frame_at_256: b,
            ratio: b / a,
        })
    } else {
        None
    };

    let (pos, goal) = (Point::new(0.4, 0.5), Point::new(0.45, 0.52));
    model
        .encode(&images, &coords, &mut scratch, &mut z)
        .map_err(core_err)?;
    // Step 1 of 2 (the step input k / P = 0.5, and the horizon where the model reads it).
    let step = StepIndex::new(1, 2).map_err(core_err)?;
    let input = step
        .input(model.architecture().step_inputs)
        .map_err(core_err)?;
    let native_step = median_ms(n, || {
        model
            .step(&z, pos, goal, input.as_slice(), &mut scratch)
            .map(drop)
    })
    .map_err(core_err)?;
    let onnx_step = median_ms(n, || onnx.step(&z, pos, goal, step).map(drop))?;

    let guide = bundle.guide()?;
    // Keyframe flags of the synthetic observation (read by kinematic guidance only).
    let is_kf: Vec<bool> = (0..coords.len())
        .map(|t| t == 0 || t + 1 == coords.len())
        .collect();
    let (mut goals, mut path) = (vec![Point::default(); p], vec![Point::default(); p]);
    let mut runtime = Runtime::new(&model, &mut scratch);
    let native_pred = median_ms(n, || {
        predict(
            &mut runtime,
            &images,
            &coords,
            &is_kf,
            frame,
            &guide,
            &mut z,
            &mut goals,
            &mut path,
        )
    })
    .map_err(core_err)?;
    let onnx_pred = median_ms(n, || {
        predict(
            &mut onnx, &images, &coords, &is_kf, frame, &guide, &mut z, &mut goals, &mut path,
        )
    })?;

    let mut feature = vec![0.0; model.architecture().cnn_feat];
    let mut cnn_scratch = vec![0.0; model.scratch_len(1)];
    let cnn = median_ms(n, || {
        model.frame_features(&images[..frame_len], &mut cnn_scratch, &mut feature)
    })
    .map_err(core_err)?;
    let conv_gflops = 2.0 * model.conv_macs() as f64 / (cnn * 1e-3) / 1e9;
    let peak = peak_gflops();
    let layers = if options.layers {
        layer_timings(&model, n, peak).map_err(core_err)?
    } else {
        Vec::new()
    };
    let ops = if options.layers {
        op_timings(&model, t, n, peak, &layers, native_frame).map_err(core_err)?
    } else {
        Vec::new()
    };
    Ok(Report {
        model: bundle.manifest().name.clone(),
        guidance: bundle.guidance().to_string(),
        frames: t,
        predict: p,
        native_ms_per_clip: native_clip,
        onnx_ms_per_clip: onnx_clip,
        native_ms_per_frame: native_frame,
        onnx_ms_per_frame: onnx_clip,
        native_ms_per_step: native_step,
        onnx_ms_per_step: onnx_step,
        native_ms_per_prediction: native_pred,
        onnx_ms_per_prediction: onnx_pred,
        ratio: onnx_clip / native_clip,
        ratio_per_frame: onnx_clip / native_frame,
        ratio_per_prediction: onnx_pred / native_pred,
        native_cnn_ms_per_frame: cnn,
        native_conv_gflops: conv_gflops,
        peak_gflops: peak,
        conv_fraction_of_peak: conv_gflops / peak,
        stream,
        layers,
        ops,
        onnxruntime: if options.onnxruntime {
            time_onnxruntime(bundle.dir(), t, n)
        } else {
            None
        },
    })
}

impl Report {
    /// A Markdown table for people.
    pub fn table(&self) -> String {
        let mut out = format!(
            "model {} ({} guidance), T = {}, P = {}; median ms, one thread\n\n",
            self.model, self.guidance, self.frames, self.predict
        );
        out.push_str("| measure | native | tract | tract / native |\n|---|---:|---:|---:|\n");
        for (name, a, b) in [
            (
                "encode clip",
                self.native_ms_per_clip,
                self.onnx_ms_per_clip,
            ),
            (
                "new frame",
                self.native_ms_per_frame,
                self.onnx_ms_per_frame,
            ),
            (
                "policy step",
                self.native_ms_per_step,
                self.onnx_ms_per_step,
            ),
            (
                "whole prediction",
                self.native_ms_per_prediction,
                self.onnx_ms_per_prediction,
            ),
        ] {
            out.push_str(&format!("| {name} | {a:.3} | {b:.3} | {:.2} |\n", b / a));
        }
        if let Some(o) = &self.onnxruntime {
            out.push_str(&format!(
                "| encode clip, onnxruntime {} ({} frames encoded) | {:.3} | {:.3} | {:.2} (onnxruntime / native) |\n| policy step, onnxruntime | {:.3} | {:.3} | {:.2} |\n",
                o.onnxruntime,
                o.frames_encoded,
                self.native_ms_per_clip,
                o.ms_per_clip,
                o.ms_per_clip / self.native_ms_per_clip,
                self.native_ms_per_step,
                o.ms_per_step,
                o.ms_per_step / self.native_ms_per_step
            ));
        }
        out.push_str(&format!(
            "\nnative CNN: {:.3} ms per frame, {:.1} GFLOP/s = {:.0} % of the measured mul+add peak {:.1} GFLOP/s\n",
            self.native_cnn_ms_per_frame,
            self.native_conv_gflops,
            100.0 * self.conv_fraction_of_peak,
            self.peak_gflops
        ));
        if let Some(s) = self.stream {
            out.push_str(&format!(
                "streamed frame: {:.3} ms at T = 8, {:.3} ms at T = 256 (x{:.2})\n",
                s.ms_per_frame_at_8, s.ms_per_frame_at_256, s.ratio
            ));
        }
        if !self.layers.is_empty() {
            out.push_str(
                "\n| conv | c_in → c_out | stride | input → output | MMAC | µs | GFLOP/s | % of peak |\n|---:|---|---:|---|---:|---:|---:|---:|\n",
            );
            for l in &self.layers {
                out.push_str(&format!(
                    "| {} | {} → {} | {} | {}² → {}² | {:.3} | {:.1} | {:.1} | {:.0} |\n",
                    l.index,
                    l.c_in,
                    l.c_out,
                    l.stride,
                    l.input,
                    l.output,
                    l.macs as f64 / 1e6,
                    l.ms * 1e3,
                    l.gflops,
                    100.0 * l.fraction_of_peak
                ));
            }
        }
        if !self.ops.is_empty() {
            let whole = if self.guidance == "causal" {
                ("streamed push", self.native_ms_per_frame)
            } else {
                ("clip encode", self.native_ms_per_clip)
            };
            out.push_str(&format!(
                "\nper operation, each timed alone and summed over one {} ({:.1} µs measured):\n\n| operation | shape | calls | µs | % of the {} | GFLOP/s | % of peak |\n|---|---|---:|---:|---:|---:|---:|\n",
                whole.0,
                whole.1 * 1e3,
                whole.0
            ));
            for o in &self.ops {
                let rate = if o.macs > 0 {
                    format!("{:.1} | {:.0}", o.gflops, 100.0 * o.fraction_of_peak)
                } else {
                    "– | –".to_string()
                };
                out.push_str(&format!(
                    "| {} | {} | {} | {:.2} | {:.1} | {rate} |\n",
                    o.op,
                    o.shape,
                    o.calls,
                    o.us,
                    100.0 * o.share
                ));
            }
            let sum: f64 = self.ops.iter().map(|o| o.us).sum();
            out.push_str(&format!(
                "| the rest (residual adds, copies, coordinate checks, weight packing) | | | {:.2} | {:.1} | – | – |\n",
                whole.1 * 1e3 - sum,
                100.0 * (1.0 - sum / (whole.1 * 1e3))
            ));
        }
        out
    }
}

/// Output formats of `bench`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchFormat {
    /// A Markdown table.
    Table,
    /// One JSON object.
    Json,
}

/// The arguments of `sutureformer bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Model bundle folder (model.json, weights.safetensors, encoder.onnx, policy.onnx).
    #[arg(long)]
    pub model: PathBuf,
    /// Observed frames T per clip.
    #[arg(long, default_value_t = 16)]
    pub frames: usize,
    /// Predicted steps P of the whole-clip prediction.
    #[arg(long, default_value_t = 16)]
    pub predict: usize,
    /// Timed runs per figure.
    #[arg(long, default_value_t = 9)]
    pub repeats: usize,
    /// Output format.
    #[arg(long, value_enum, default_value_t = BenchFormat::Table)]
    pub format: BenchFormat,
    /// Also time every convolution and every other kind of operation of the encoder alone
    /// and print a per-layer and a per-operation table.
    #[arg(long)]
    pub layers: bool,
    /// Skip onnxruntime (timed by default when the training venv,
    /// ~/.cache/sutureformer/venv or $SUTUREFORMER_VENV, exists).
    #[arg(long)]
    pub no_onnxruntime: bool,
}

/// Opens the bundle, measures and prints the report.
pub fn run(args: &Args) -> Result<(), Error> {
    let bundle = Bundle::open(&args.model)?;
    let report = measure(
        &bundle,
        Options {
            frames: args.frames,
            predict: args.predict,
            repeats: args.repeats,
            layers: args.layers,
            onnxruntime: !args.no_onnxruntime,
        },
    )?;
    match args.format {
        BenchFormat::Table => print!("{}", report.table()),
        BenchFormat::Json => println!("{}", serde_json::to_string(&report)?),
    }
    Ok(())
}
