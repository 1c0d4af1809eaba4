//! The PNG frame source of `prepare` (`PngFrames`: decode the frame file a label names,
//! check its size, cut the crop) on arbitrary PNG bytes, declared frame sizes, crop sizes
//! and centres; a crop it accepts is checked against the decoded image at sampled pixels.
//!
//! Input: a mode byte (bit 0: declare the size in the next two `u32`s instead of the one
//! in the PNG's IHDR; bit 1: leave the chunk CRCs as they are instead of repairing them),
//! the declared width and height, the crop size (`u16`), the centre (two `i64`), then the
//! PNG file.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sutureformer_core::geometry::FrameSize;
use sutureformer_core::observe::MAX_CROP;
use sutureformer_data::dataset::{Label, Trajectory, TrajectoryId};
use sutureformer_data::frames::{FrameSource, PngFrames};
use sutureformer_fuzz::{Input, fix_png_crcs, scratch_dir, write_scratch};

fuzz_target!(|data: &[u8]| {
    let mut r = Input::new(data);
    let mode = r.u8();
    let (dw, dh) = (r.u32(), r.u32());
    let crop = usize::from(r.u16());
    let (cx, cy) = (r.i64(), r.i64());
    let mut png = r.rest().to_vec();
    if mode & 2 == 0 {
        fix_png_crcs(&mut png);
    }
    let ihdr = |at: usize| {
        png.get(at..at + 4)
            .map_or(0, |b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    };
    let (w, h) = if mode & 1 == 0 {
        (ihdr(16), ihdr(20))
    } else {
        (dw, dh)
    };
    let Ok(frame) = FrameSize::new(w, h) else {
        return;
    };
    write_scratch("t/frame.png", &png);
    let t = Trajectory {
        id: TrajectoryId {
            patient: "p".into(),
            trajectory: "t".into(),
        },
        dir: scratch_dir().join("t"),
        frame,
        labels: vec![Label {
            frame_file: "frame.png".into(),
            x: 0,
            y: 0,
            is_keyframe: true,
            confidence: 1.0,
            frame_index: None,
            truth: None,
            tip_visible: None,
        }],
    };
    let c = crop.min(MAX_CROP + 2);
    let mut out = vec![0u8; 3 * c * c];
    let mut frames = PngFrames
        .open(&t)
        .expect("PngFrames opens every trajectory");
    match frames.rgb_crop(0, cx, cy, crop, &mut out) {
        Ok(()) => {
            let img = image::load_from_memory(&png)
                .expect("the frame source decoded it")
                .into_rgb8();
            assert_eq!(img.dimensions(), (w, h));
            let (plane, half) = (crop * crop, (crop / 2) as i128);
            for k in 0..16usize {
                let (i, j) = ((k * 7919) % crop, (k * 104_729) % crop);
                let x = i128::from(cx) - half + j as i128;
                let y = i128::from(cy) - half + i as i128;
                let inside = (0..i128::from(w)).contains(&x) && (0..i128::from(h)).contains(&y);
                for ch in 0..3 {
                    let want = if inside {
                        img.get_pixel(x as u32, y as u32)[ch]
                    } else {
                        0
                    };
                    assert_eq!(out[ch * plane + i * crop + j], want, "crop pixel {i},{j}");
                }
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
