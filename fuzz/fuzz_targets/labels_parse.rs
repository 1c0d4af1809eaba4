//! The labels format alone (`sutureformer_data::labels`, data-format.md §1), in memory and
//! without a dataset: `Document::parse`, its own `frame_size`, and `labels` for that size
//! (or, when the file states none, a size from the first input byte). What it accepts must
//! write back (`to_bytes`) and parse to the same labels. The `labels` target runs the
//! dataset reader on files, and what follows a load.
//!
//! Input: a byte choosing the fallback frame size (`64·(b % 32 + 1)` wide, 3/4 as high),
//! then the labels file.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sutureformer_core::geometry::FrameSize;
use sutureformer_data::labels::{Document, to_bytes};

fuzz_target!(|data: &[u8]| {
    let Some((&b, file)) = data.split_first() else {
        return;
    };
    let doc = match Document::parse(file) {
        Ok(d) => d,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let _ = (doc.len(), doc.is_empty(), doc.first_frame_file());
    let frame = match doc.frame_size() {
        Ok(Some(f)) => f,
        Ok(None) => {
            let w = 64 * (u32::from(b % 32) + 1);
            FrameSize::new(w, w * 3 / 4).expect("a valid frame size")
        }
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let labels = match doc.labels(frame) {
        Ok(l) => l,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    assert_eq!(labels.len(), doc.len());
    assert!(labels.iter().filter(|l| l.is_keyframe).count() >= 2);
    for l in &labels {
        assert!((0..i64::from(frame.width())).contains(&l.x), "{l:?}");
        assert!((0..i64::from(frame.height())).contains(&l.y), "{l:?}");
    }
    let again = Document::parse(&to_bytes(frame, &labels)).expect("written labels parse");
    assert_eq!(again.frame_size().expect("written size"), Some(frame));
    assert_eq!(
        again.labels(frame).expect("written labels are valid"),
        labels
    );
});
