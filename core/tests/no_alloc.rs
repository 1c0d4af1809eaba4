//! The inference path never allocates: a counting global allocator (global only in this
//! test binary) watches loading, `encode`, streaming, `step` and whole rollouts, guided by
//! an extrapolator and by a kinematic predictor (its weights read zero-copy), and a
//! session's pushes and predictions once it is made.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::model::{Model, Runtime, Stream};
use sutureformer_core::observe::{GuidanceMode, Pixels};
use sutureformer_core::rollout::predict;
use sutureformer_core::session::{Session, Tip};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Counting is on only in the measuring thread, between `arm` and `disarm`.
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if ARMED.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const WEIGHTS: &[u8] = include_bytes!("../../tests/golden/teacher-causal/weights.safetensors");
const KINEMATIC: &[u8] =
    include_bytes!("../../tests/golden/student-causal-kinematic/kinematic.safetensors");

#[test]
fn inference_never_allocates() {
    let t = 3;
    // Buffers come from the caller (allocated before counting starts).
    let probe = Model::from_safetensors(WEIGHTS, 0.05).unwrap();
    let mut scratch = vec![0.0f32; probe.scratch_len(t)];
    let mut memory = vec![0.0f32; probe.stream_len(t)];
    let fl = probe.frame_len();
    let images: Vec<f32> = (0..t * fl).map(|i| (i % 251) as f32 / 251.0).collect();
    let coords = [
        Point::new(0.4, 0.5),
        Point::new(0.42, 0.52),
        Point::new(0.45, 0.53),
    ];
    let mut z = vec![0.0f32; probe.d_model()];
    let mut goals = [Point::default(); 7];
    let mut path = [Point::default(); 7];
    let frame = FrameSize::new(320, 240).unwrap();
    let rgb: Vec<u8> = (0..320 * 240 * 3).map(|i| (i % 241) as u8).collect();
    let mut session = Session::new(
        &probe.clone().with_guidance(GuidanceMode::Causal).unwrap(),
        t,
    )
    .unwrap();
    let tips = [(128, 120), (134, 122), (144, 127)];
    let (mut session_goals, mut session_path) = ([Point::default(); 7], [Point::default(); 7]);

    // The counter works: one allocation while armed is seen.
    ARMED.with(|a| a.set(true));
    drop(std::hint::black_box(vec![1u8; 3]));
    ARMED.with(|a| a.set(false));
    assert_eq!(ALLOCATIONS.swap(0, Ordering::SeqCst), 1);

    ARMED.with(|a| a.set(true));
    let model = Model::from_safetensors(WEIGHTS, 0.05)
        .unwrap()
        .with_guidance(GuidanceMode::Causal)
        .unwrap();
    model
        .encode(&images, &coords, &mut scratch, &mut z)
        .unwrap();
    let out = model
        .step(&z, coords[2], Point::new(0.5, 0.5), &[0.5], &mut scratch)
        .unwrap();
    let mut stream = Stream::new(&model, t, &mut memory).unwrap();
    for (k, &c) in coords.iter().enumerate() {
        stream.push(&images[k * fl..][..fl], c).unwrap();
    }
    let streamed_equal = stream.z_ctx().unwrap() == &z[..];
    let mut rt = Runtime::new(&model, &mut scratch);
    predict(
        &mut rt,
        &images,
        &coords,
        &[true, false, true],
        frame,
        &Guide::Extrapolator(Extrapolator::Quadratic),
        &mut z,
        &mut goals,
        &mut path,
    )
    .unwrap();
    let quadratic_path = path;
    let kinematic = Guide::Kinematic(Kinematic::from_safetensors(KINEMATIC).unwrap());
    predict(
        &mut rt,
        &images,
        &coords,
        &[true, false, true],
        frame,
        &kinematic,
        &mut z,
        &mut goals,
        &mut path,
    )
    .unwrap();
    for (k, &(x, y)) in tips.iter().enumerate() {
        let tip = Tip {
            x,
            y,
            confidence: if k == 1 { 0.6 } else { 1.0 },
            is_keyframe: k != 1,
        };
        session.push(&model, frame, tip, Pixels::Rgb(&rgb)).unwrap();
    }
    session
        .predict(&model, &kinematic, &mut session_goals, &mut session_path)
        .unwrap();
    ARMED.with(|a| a.set(false));

    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "the inference path allocated"
    );
    assert!(streamed_equal);
    assert!(out.magnitude.is_finite());
    assert!(path.iter().all(|p| p.is_finite()));
    assert!(quadratic_path.iter().all(|p| p.is_finite()));
    assert!(session_path.iter().all(|p| p.is_finite()));
    assert_ne!(
        quadratic_path, path,
        "the kinematic guidance steered the rollout elsewhere"
    );
}
