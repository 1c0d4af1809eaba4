//! A minimal firmware calling the core, for an embedded engineer to start from: no
//! allocator, every buffer a static the firmware owns, the weights in flash.
//!
//! Order of calls:
//! 1. [`Model::from_safetensors`] on the `weights.safetensors` bytes (borrowed, zero-copy:
//!    keep them in flash), with `δ_max` from the bundle's `model.json`, then the rest of
//!    `model.json`: [`Model::with_crop`], [`Model::with_guidance`] and (when not 1)
//!    [`Model::with_obs_stride`]. The guidance source is `model.json`'s `extrapolator`:
//!    for `kinematic` (format version 2), [`Kinematic::from_safetensors`] on the bundle's
//!    `kinematic.safetensors` bytes (zero-copy too: keep them in flash) and
//!    [`Guide::Kinematic`]; otherwise [`Guide::Extrapolator`] of that name
//!    (`"quadratic".parse::<Extrapolator>()`).
//! 2. Buffers, sized from the model (check them once at start-up):
//!    - stream memory, [`Model::stream_len`]`(MAX_T)` `f32` (keys/values and features of
//!      up to `MAX_T` observed frames, the CNN's working space);
//!    - one observation, [`Model::frame_len`] `f32` (`4×S×S`: RGB / 255 and guidance);
//!    - one RGB crop, `3×S×S` bytes;
//!    - the policy's scratch, [`Model::step_scratch_len`] `f32` (or
//!      [`Model::scratch_len`]`(T)` to also run [`Model::encode`] of `T` frames at once).
//! 3. [`StreamState::new`] over the stream memory once per clip (it borrows nothing: the
//!    model and the memory come with each call, so it can live in any static or struct
//!    beside them); per camera frame: [`observe::crop_rgb`] around the tip,
//!    [`observe::observation`] (adds the guidance channel from the tip track), then
//!    [`StreamState::push`] with the tip's normalised coordinates.
//! 4. To predict: [`StreamState::z_ctx`] (read in the stream memory, no copy), then
//!    [`rollout`] on a [`Runtime`] over the policy scratch with the guide of step 1 and
//!    the observed frames' keyframe flags (which the kinematic predictor reads; the
//!    extrapolators ignore them); `goals` receives the guidance and `positions` one
//!    normalised point per predicted frame. (With an allocator, core's `session::Session`
//!    does steps 2 to 4 for you: feature `alloc`.)
//!
//! This one runs the golden kinematic-guided student (`tests/golden/student-causal-kinematic`,
//! kf6, random weights, a seeded kinematic predictor) on a drawn 320×240 clip of a moving
//! tip with a keyframe every third frame (6 observed, as kf6 observes), and prints the
//! guidance, the predicted path and the stack's high-water mark: `cargo run --release
//! --example firmware` in `tests/cortex-m` runs it under QEMU.

#![no_std]
#![no_main]

use core::ptr::addr_of_mut;
use core::sync::atomic::{AtomicBool, Ordering};

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
// Measuring only (the stack's high-water mark); a firmware of your own does not need it.
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::model::{Model, Runtime, StreamState};
use sutureformer_core::observe::{self, GuidanceMode, Track};
use sutureformer_core::rollout::rollout;
use sutureformer_cortex_m::stack;

/// The bundle's weights, in flash.
/// On an 8-byte boundary, so that the layers read the weights as `f32` words (core's
/// `Tensor::as_f32s`; safetensors pads its header to 8 bytes): a firmware should align
/// its weights the same way.
#[repr(C, align(8))]
struct Aligned<const N: usize>([u8; N]);
static WEIGHTS_ALIGNED: Aligned<
    { include_bytes!("../../golden/student-causal-kinematic/weights.safetensors").len() },
> = Aligned(*include_bytes!(
    "../../golden/student-causal-kinematic/weights.safetensors"
));
static WEIGHTS: &[u8] = &WEIGHTS_ALIGNED.0;
/// The bundle's kinematic predictor (its `model.json` says `"extrapolator": "kinematic"`),
/// in flash.
static KINEMATIC: &[u8] =
    include_bytes!("../../golden/student-causal-kinematic/kinematic.safetensors");
/// `delta_max` of the bundle's `model.json` (setting kf6).
const DELTA_MAX: f32 = 0.05;
/// `guidance_mode` of `model.json` (streaming needs `causal`).
const MODE: GuidanceMode = GuidanceMode::Causal;
/// `crop_size` of `model.json`.
const CROP: usize = 128;

/// The clip (drawn frames, tip track, keyframes; shared with the native check of its
/// predicted path, `sutureformer_golden::firmware`).
use sutureformer_golden::firmware::{self as clip, HEIGHT, MAX_T, N_PRED, WIDTH};

/// Buffer sizes for this model (start-up checks them against the model's own numbers:
/// `stream_len(16)` is 41,264 values on the Cortex-M, whose CNN chains its layers through
/// padded planes and so needs no padded copy of any layer's input).
const MEMORY_LEN: usize = 44_000;
const FRAME_LEN: usize = 4 * CROP * CROP;
const STEP_LEN: usize = 1_024;

/// Every buffer the firmware needs, in `.bss` (zeroed at reset, no allocator).
struct Buffers {
    memory: [f32; MEMORY_LEN],
    observation: [f32; FRAME_LEN],
    rgb_crop: [u8; 3 * CROP * CROP],
    step: [f32; STEP_LEN],
    camera: [u8; WIDTH * HEIGHT * 3],
}

static mut BUFFERS: Buffers = Buffers {
    memory: [0.0; MEMORY_LEN],
    observation: [0.0; FRAME_LEN],
    rgb_crop: [0; 3 * CROP * CROP],
    step: [0.0; STEP_LEN],
    camera: [0; WIDTH * HEIGHT * 3],
};

/// The buffers, handed out once.
fn buffers() -> Option<&'static mut Buffers> {
    static TAKEN: AtomicBool = AtomicBool::new(false);
    if TAKEN.swap(true, Ordering::AcqRel) {
        return None;
    }
    // SAFETY: TAKEN makes this the only reference ever made to BUFFERS.
    Some(unsafe { &mut *addr_of_mut!(BUFFERS) })
}

fn run() -> sutureformer_core::Result<()> {
    let model = Model::from_safetensors(WEIGHTS, DELTA_MAX)?
        .with_crop(CROP)?
        .with_guidance(MODE)?;
    let guide = Guide::Kinematic(Kinematic::from_safetensors(KINEMATIC)?);
    hprintln!("guidance: {}", guide.name());
    let b = buffers().ok_or(sutureformer_core::Error::Unsupported {
        what: "taking the buffers twice",
    })?;
    let needs = [
        ("memory", model.stream_len(MAX_T), MEMORY_LEN),
        ("observation", model.frame_len(), FRAME_LEN),
        ("step", model.step_scratch_len(), STEP_LEN),
    ];
    for (what, needed, available) in needs {
        hprintln!("buffer {}: {} of {} f32", what, needed, available);
        if needed > available {
            return Err(sutureformer_core::Error::BufferTooSmall {
                what,
                needed,
                available,
            });
        }
    }
    let size = FrameSize::new(WIDTH as u32, HEIGHT as u32)?;
    let mut track = [(0i64, 0i64); MAX_T];
    let keyframes: [bool; MAX_T] = core::array::from_fn(clip::is_keyframe);
    let confidence: [f32; MAX_T] = core::array::from_fn(clip::confidence);
    let mut observed = [Point::default(); MAX_T];
    let mut stream = StreamState::new(&model, MAX_T, &mut b.memory)?;
    for t in 0..MAX_T {
        clip::capture(t, &mut b.camera);
        let (x, y) = clip::tip(t);
        track[t] = (x, y);
        observed[t] = size.to_normalized(PixelPoint::new(x as f64, y as f64));
        observe::crop_rgb(&b.camera, size, x, y, CROP, &mut b.rgb_crop)?;
        let track = Track {
            points: &track[..=t],
            confidence: &confidence[..=t],
        };
        observe::observation(&b.rgb_crop, track, t, MODE, CROP, &mut b.observation)?;
        stream.push(&model, &mut b.memory, &b.observation, observed[t])?;
    }
    let z = stream
        .z_ctx(&b.memory)
        .ok_or(sutureformer_core::Error::TooFew {
            what: "observed frames",
            needed: 1,
            found: 0,
        })?;
    let mut policy = Runtime::new(&model, &mut b.step);
    let mut goals = [Point::default(); N_PRED];
    let mut positions = [Point::default(); N_PRED];
    rollout(
        &mut policy,
        z,
        &observed,
        &keyframes,
        size,
        &guide,
        &mut goals,
        &mut positions,
    )?;
    let (sx, sy) = size.scale();
    for (k, (p, g)) in positions.iter().zip(&goals).enumerate() {
        hprintln!(
            "frame {}: predicted tip ({:.1}, {:.1}) px, guidance ({:.1}, {:.1}) px",
            MAX_T + k,
            f64::from(p.x) * sx,
            f64::from(p.y) * sy,
            f64::from(g.x) * sx,
            f64::from(g.y) * sy
        );
    }
    // The native test (core's Session on the same clip) commits this hash in
    // tests/golden/firmware-hash.txt; tests/cortex-m/run compares.
    hprintln!("firmware {:016x}", clip::path_hash(&positions, &goals));
    Ok(())
}

#[entry]
fn main() -> ! {
    stack::paint();
    let result = run();
    hprintln!("stack peak: {} B", stack::high_water());
    match result {
        Ok(()) => debug::exit(debug::EXIT_SUCCESS),
        Err(e) => {
            hprintln!("error: {}", e);
            debug::exit(debug::EXIT_FAILURE);
        }
    }
    halt()
}

fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    halt()
}
