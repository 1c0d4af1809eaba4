//! `core::observe` with arbitrary frame sizes, crop sizes, centres, track points,
//! confidences and buffer lengths: `crop_rgb`, `window_to_chw`, `guidance`, `guidance_u8`,
//! `observation` and `observation_u8`. The library must reject impossible sizes with an
//! error; the target allocates a frame only when `W·H·3 <= 4 MiB` (else it passes a short
//! buffer, which must be refused) and output buffers only up to the largest crop. Results
//! that are accepted are checked against a direct computation at sampled pixels.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::observe::{
    GuidanceMode, MAX_CROP, Track, crop_rgb, guidance, guidance_u8, observation, observation_u8,
    window_to_chw,
};
use sutureformer_fuzz::Input;

const MAX_FRAME_BYTES: u64 = 4 << 20;

fuzz_target!(|data: &[u8]| {
    let mut r = Input::new(data);
    let (w, h) = (r.u32(), r.u32());
    let crop = r.u32() as usize;
    let (cx, cy) = (r.i64(), r.i64());
    let t = usize::from(r.u16());
    let mode = if r.u8() & 1 == 0 {
        GuidanceMode::Window
    } else {
        GuidanceMode::Causal
    };
    let short = usize::from(r.u8());
    let n = usize::from(r.u8() % 64);
    let mut points = Vec::with_capacity(n);
    let mut conf = Vec::with_capacity(n);
    for _ in 0..n {
        points.push((r.i64(), r.i64()));
        conf.push(r.f32());
    }
    if r.u8() & 1 == 1 {
        conf.pop(); // a length mismatch
    }
    let track = Track {
        points: &points,
        confidence: &conf,
    };
    // Output buffers: the size a valid crop needs (capped at the largest valid crop),
    // `short` values shorter.
    let c = crop.min(MAX_CROP + 2);
    let plane = c * c;
    let len = |k: usize| (k * plane).saturating_sub(short);

    if let Ok(size) = FrameSize::new(w, h) {
        let bytes = (u64::from(w) * u64::from(h)).saturating_mul(3);
        let frame: Vec<u8> = if bytes <= MAX_FRAME_BYTES {
            (0..bytes as usize).map(|i| (i % 251) as u8).collect()
        } else {
            vec![0; usize::from(r.u16())]
        };
        let mut out = vec![0u8; len(3)];
        if crop_rgb(&frame, size, cx, cy, crop, &mut out).is_ok() {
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

    let window: Vec<u8> = (0..3 * plane).map(|i| (i % 253) as u8).collect();
    let mut chw = vec![0u8; len(3)];
    if window_to_chw(&window, crop, &mut chw).is_ok() {
        assert!(crop <= MAX_CROP && short == 0);
        for k in 0..16usize {
            let p = (k * 7919) % plane;
            for ch in 0..3 {
                assert_eq!(chw[ch * plane + p], window[3 * p + ch]);
            }
        }
    }

    let mut g = vec![0f32; len(1)];
    let mut g8 = vec![0u8; len(1)];
    let ok = guidance(track, t, mode, crop, &mut g).is_ok();
    assert_eq!(ok, guidance_u8(track, t, mode, crop, &mut g8).is_ok());
    if ok {
        for (&v, &b) in g.iter().zip(&g8) {
            assert!((0.0..=1.0).contains(&v), "guidance value {v}");
            assert_eq!(b, (255.0 * v).round() as u8);
        }
    }

    let rgb = vec![200u8; 3 * plane];
    let mut obs = vec![0f32; len(4)];
    let mut obs8 = vec![0u8; len(4)];
    let ok = observation(&rgb, track, t, mode, crop, &mut obs).is_ok();
    assert_eq!(
        ok,
        observation_u8(&rgb, track, t, mode, crop, &mut obs8).is_ok()
    );
    if ok {
        assert_eq!(obs[0], 200.0 / 255.0);
        assert_eq!(obs8[0], 200);
    }
});
