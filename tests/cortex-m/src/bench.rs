//! The bundle of `SUTUREFORMER_CORTEX_M_BENCH` (copied in at build time), run the way a
//! device runs it: [`FRAMES`] synthetic frames streamed one at a time into a [`Stream`],
//! then a rollout of [`N_PRED`] policy steps on the step-only scratch, guided as the
//! bundle's `model.json` says ([`run::guide`]: its extrapolator, or the kinematic predictor
//! of its `kinematic.safetensors`, fed the keyframe flags of [`KEYFRAMES`]). Times every
//! push and the rollout; a full prediction is the pushes plus the rollout (the stream's
//! `z_ctx` equals a full `encode` bit for bit).

use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::model::{Runtime, Stream};
use sutureformer_core::nn::PlaneRead;
use sutureformer_core::rollout::rollout;
// The weights on an 8-byte boundary, so the layers read them as `f32` words.
use sutureformer_golden::run::{self, Aligned, Bundle, Error};

#[unsafe(link_section = ".golden")]
static WEIGHTS: Aligned<
    { include_bytes!(concat!(env!("OUT_DIR"), "/bench/weights.safetensors")).len() },
> = Aligned(*include_bytes!(concat!(
    env!("OUT_DIR"),
    "/bench/weights.safetensors"
)));

/// The bundle's `kinematic.safetensors` (empty: the bundle has none).
#[unsafe(link_section = ".golden")]
static KINEMATIC: [u8; include_bytes!(concat!(env!("OUT_DIR"), "/bench/kinematic.safetensors"))
    .len()] = *include_bytes!(concat!(env!("OUT_DIR"), "/bench/kinematic.safetensors"));

static BUNDLE: Bundle = Bundle::new(
    "bench",
    include_str!(concat!(env!("OUT_DIR"), "/bench/model.json")),
    &WEIGHTS.0,
    &[],
    &[],
)
.with_kinematic(&KINEMATIC);

/// Observed frames streamed (about a kf6 observation of a synthetic trajectory).
pub const FRAMES: usize = 64;
/// Rollout steps (about the frames a kf6 trajectory then predicts).
pub const N_PRED: usize = 36;
/// The observed keyframes (6, evenly spaced, the last frame one of them, as a kf6
/// observation ends on its 6th keyframe).
pub const KEYFRAMES: [usize; 6] = [0, 13, 25, 38, 50, 63];

/// What the bench measured.
pub struct Report {
    /// The guidance source `model.json` names.
    pub guide: &'static str,
    /// `kinematic.safetensors` bytes (0: none).
    pub kinematic: usize,
    /// `weights.safetensors` bytes.
    pub weights: usize,
    /// [`Model::stream_len`]`(FRAMES)`.
    pub stream: usize,
    /// One frame, `4 S²`.
    pub frame: usize,
    /// [`Model::step_scratch_len`].
    pub step: usize,
    /// Instructions of each push.
    pub push: [u64; FRAMES],
    /// Instructions of the rollout.
    pub rollout: u64,
    /// Each convolution timed alone on its own input size (`forward_packed`, weights
    /// packed beforehand, as a stream does): the first [`Report::n_convs`] entries.
    pub layers: [Layer; MAX_CONVS],
    /// Convolutions of the CNN.
    pub n_convs: usize,
}

/// The most convolutions a benched CNN may have.
pub const MAX_CONVS: usize = 8;

/// One convolution's instruction count.
#[derive(Clone, Copy, Default)]
pub struct Layer {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Stride.
    pub stride: usize,
    /// Side of its square input.
    pub input: usize,
    /// Multiply-adds.
    pub macs: u64,
    /// Instructions of one call.
    pub instructions: u64,
}

/// A deterministic frame `t` in `[0, 1]` (its content does not change the work done).
fn synthesize(t: usize, frame: &mut [f32]) {
    let mut x = 0x9E37_79B9u32 ^ (t as u32).wrapping_mul(0x85EB_CA6B);
    for v in frame {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *v = f32::from((x >> 24) as u8) / 255.0;
    }
}

/// Runs the bench in `work` (at least the three buffers of [`Report`] plus `D`).
pub fn bench(work: &mut [f32], clock: &mut dyn FnMut() -> u64) -> Result<Report, Error> {
    let core = |during| {
        move |error| Error::Core {
            bundle: "bench",
            during,
            error,
        }
    };
    let (m, model) = run::model(&BUNDLE)?;
    let guide = run::guide(&BUNDLE, &m)?;
    let (stream_len, fl, step, d) = (
        model.stream_len(FRAMES),
        model.frame_len(),
        model.step_scratch_len(),
        model.d_model(),
    );
    let needed = stream_len + fl + step + d;
    if work.len() < needed {
        return Err(Error::WorkTooSmall {
            bundle: "bench",
            needed,
            available: work.len(),
        });
    }
    let (memory, rest) = work.split_at_mut(stream_len);
    let (frame, rest) = rest.split_at_mut(fl);
    let (scratch, rest) = rest.split_at_mut(step);
    let z = &mut rest[..d];
    let coords: [Point; FRAMES] =
        core::array::from_fn(|t| Point::new(0.3 + 0.004 * t as f32, 0.6 - 0.003 * t as f32));
    let is_keyframe: [bool; FRAMES] = core::array::from_fn(|t| KEYFRAMES.contains(&t));
    let mut report = Report {
        guide: guide.name(),
        kinematic: KINEMATIC.len(),
        weights: WEIGHTS.0.len(),
        stream: stream_len,
        frame: fl,
        step,
        push: [0; FRAMES],
        rollout: 0,
        layers: [Layer::default(); MAX_CONVS],
        n_convs: 0,
    };
    let mut stream = Stream::new(&model, FRAMES, memory).map_err(core("opening the stream"))?;
    for (t, &c) in coords.iter().enumerate() {
        synthesize(t, frame);
        let start = clock();
        stream.push(frame, c).map_err(core("streamed push"))?;
        report.push[t] = clock() - start;
    }
    z.copy_from_slice(stream.z_ctx().ok_or(Error::StreamMismatch {
        bundle: "bench",
        sample: 0,
        frame: FRAMES - 1,
    })?);
    let mut rt = Runtime::new(&model, scratch);
    let mut goals = [Point::default(); N_PRED];
    let mut positions = [Point::default(); N_PRED];
    let frame_size = FrameSize::new(1264, 902).map_err(core("frame size"))?;
    let start = clock();
    rollout(
        &mut rt,
        z,
        &coords,
        &is_keyframe,
        frame_size,
        &guide,
        &mut goals,
        &mut positions,
    )
    .map_err(core("rollout"))?;
    report.rollout = clock() - start;
    // The convolutions one by one, in the stream's memory (no longer needed) with the
    // last synthetic frame as the input (each layer reads its first c_in · side² values).
    let n = model.architecture().n_convs().min(MAX_CONVS);
    for i in 0..n {
        let (conv, side) = model.conv_layer(i).map_err(core("convolution layer"))?;
        let o = conv.out_size(side);
        // The planes as the encoder's CNN lays them out: padded between layers.
        let layout = model.padded_chain_layout(i, side);
        let (in_side, out_side) = (
            if layout.read == PlaneRead::Padded {
                side + 2
            } else {
                side
            },
            if layout.pad_out { o + 2 } else { o },
        );
        let work_len = if layout.read == PlaneRead::Copy {
            conv.c_in() * (side + 2) * (side + 2)
        } else {
            0
        };
        let out_len = conv.c_out() * out_side * out_side;
        let needed = conv.packed_len() + work_len + out_len;
        if memory.len() < needed {
            return Err(Error::WorkTooSmall {
                bundle: "bench",
                needed,
                available: memory.len(),
            });
        }
        let (packed, rest) = memory.split_at_mut(conv.packed_len());
        let (cw, rest) = rest.split_at_mut(work_len);
        conv.pack(packed).map_err(core("packing a convolution"))?;
        let input = &frame[..conv.c_in() * in_side * in_side];
        let start = clock();
        conv.forward_registers_into(
            layout,
            packed,
            input,
            side,
            side,
            true,
            cw,
            &mut rest[..out_len],
        )
        .map_err(core("convolution layer"))?;
        report.layers[i] = Layer {
            c_in: conv.c_in(),
            c_out: conv.c_out(),
            stride: conv.stride(),
            input: side,
            macs: (o * o * conv.c_in() * conv.c_out() * 9) as u64,
            instructions: clock() - start,
        };
    }
    report.n_convs = n;
    Ok(report)
}
