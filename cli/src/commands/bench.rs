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
//! - with `--layers`, every convolution alone: GFLOP/s and the fraction of the peak;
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
    /// Also time every convolution alone.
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
    /// Also time every convolution alone and print a per-layer table.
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
