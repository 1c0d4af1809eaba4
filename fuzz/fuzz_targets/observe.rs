//! `core::observe` with arbitrary frame sizes, crop sizes, centres, track points,
//! confidences and buffer lengths: `crop_rgb`, `window_to_chw`, `guidance`, `guidance_u8`,
//! `observation` and `observation_u8`. The library must reject impossible sizes with an
//! error; the target passes a real frame only when `W·H·3 <= 4 MiB` (else a short buffer,
//! which must be refused) and output buffers of a valid crop's size only when the crop
//! size is valid (else small ones: the size check must come first). Inputs are prefixes of
//! one fixed pattern, so an execution costs what the library does. Results that are
//! accepted are checked against a direct computation at sampled pixels.
#![no_main]

use std::sync::{Mutex, OnceLock};

use libfuzzer_sys::fuzz_target;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::observe::{
    GuidanceMode, MAX_CROP, Track, crop_rgb, guidance, guidance_u8, observation, observation_u8,
    window_to_chw,
};
use sutureformer_fuzz::{Input, ObserveCase};

const MAX_FRAME_BYTES: u64 = 4 << 20;

/// Output buffers for the largest crop, reused across executions (each call writes every
/// value it returns; the checks below read only those).
struct Buffers {
    u8s: [Vec<u8>; 4],
    f32s: [Vec<f32>; 2],
}

static BUFFERS: Mutex<Option<Buffers>> = Mutex::new(None);

/// Byte `i` is `i mod 251`: frames, windows and RGB crops are prefixes of this.
fn pattern() -> &'static [u8] {
    static P: OnceLock<Vec<u8>> = OnceLock::new();
    P.get_or_init(|| {
        (0..MAX_FRAME_BYTES as usize)
            .map(|i| (i % 251) as u8)
            .collect()
    })
}

fuzz_target!(|data: &[u8]| {
    let mut r = Input::new(data);
    let case = ObserveCase::read(&mut r);
    let ((w, h), crop, (cx, cy), t, short) =
        (case.size, case.crop, case.centre, case.t, case.short);
    let mode = if case.causal {
        GuidanceMode::Causal
    } else {
        GuidanceMode::Window
    };
    let (points, conf) = (case.points, case.confidence);
    let track = Track {
        points: &points,
        confidence: &conf,
    };
    // Output buffers: the size a valid crop needs (4x4 for an invalid one), `short`
    // values shorter.
    let c = if crop <= MAX_CROP { crop } else { 4 };
    let plane = c * c;
    let len = |k: usize| (k * plane).saturating_sub(short);
    let mut lock = BUFFERS.lock().unwrap_or_else(|e| e.into_inner());
    let Buffers { u8s, f32s } = lock.get_or_insert_with(|| {
        let n = 4 * MAX_CROP * MAX_CROP;
        Buffers {
            u8s: [vec![0; n], vec![0; n], vec![0; n], vec![0; n]],
            f32s: [vec![0.0; n], vec![0.0; n]],
        }
    });
    let [out, chw, g8, obs8] = u8s;
    let [g, obs] = f32s;
    let (out, chw) = (&mut out[..len(3)], &mut chw[..len(3)]);
    let (g8, obs8) = (&mut g8[..len(1)], &mut obs8[..len(4)]);
    let (g, obs) = (&mut g[..len(1)], &mut obs[..len(4)]);

    if let Ok(size) = FrameSize::new(w, h) {
        let bytes = (u64::from(w) * u64::from(h)).saturating_mul(3);
        let frame = if bytes <= MAX_FRAME_BYTES {
            &pattern()[..bytes as usize]
        } else {
            &pattern()[..usize::from(r.u16())]
        };
        if crop_rgb(frame, size, cx, cy, crop, out).is_ok() {
            assert!(bytes <= MAX_FRAME_BYTES && crop <= MAX_CROP && short == 0);
            // The crop's pixel (row i, column j) is frame pixel (cx - S/2 + j, cy - S/2 + i).
            let half = (crop / 2) as i128;
            for k in 0..16usize {
                let (i, j) = ((k * 7919) % crop, (k * 104_729) % crop);
                let x = i128::from(cx) - half + j as i128;
                let y = i128::from(cy) - half + i as i128;
                for ch in 0..3 {
                    let want = if (0..i128::from(w)).contains(&x) && (0..i128::from(h)).contains(&y)
                    {
                        frame[((y as usize) * (w as usize) + x as usize) * 3 + ch]
                    } else {
                        0
                    };
                    assert_eq!(out[ch * plane + i * crop + j], want, "crop pixel {i},{j}");
                }
            }
        }
    }

    let window = &pattern()[..3 * plane];
    if window_to_chw(window, crop, chw).is_ok() {
        assert!(crop <= MAX_CROP && short == 0);
        for k in 0..16usize {
            let p = (k * 7919) % plane;
            for ch in 0..3 {
                assert_eq!(chw[ch * plane + p], window[3 * p + ch]);
            }
        }
    }

    let ok = guidance(track, t, mode, crop, g).is_ok();
    assert_eq!(ok, guidance_u8(track, t, mode, crop, g8).is_ok());
    if ok {
        for (&v, &b) in g.iter().zip(g8.iter()) {
            assert!((0.0..=1.0).contains(&v), "guidance value {v}");
            assert_eq!(b, (255.0 * v).round() as u8);
        }
    }

    let rgb = &pattern()[7..7 + 3 * plane];
    let ok = observation(rgb, track, t, mode, crop, obs).is_ok();
    assert_eq!(ok, observation_u8(rgb, track, t, mode, crop, obs8).is_ok());
    if ok {
        assert_eq!(obs[0], 7.0 / 255.0);
        assert_eq!(obs8[..3 * plane], *rgb);
        assert_eq!(obs8[3 * plane..], g8[..plane]);
    }
});
