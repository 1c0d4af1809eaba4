//! The image-header reader alone (`dataset::image_size`, the in-memory twin of
//! `png_size`, which finds a dataset's frame size from its first frame): on any bytes it
//! returns a size or an error that names the file, decoding no pixels. The `png_frames`
//! target decodes and crops.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use sutureformer_data::dataset::image_size;
use sutureformer_fuzz::fix_png_crcs;

fuzz_target!(|data: &[u8]| {
    // As png_frames: chunk CRCs are repaired unless the first byte's bit 0 is set, so
    // mutations reach the header's fields instead of stopping at the checksum.
    let Some((&mode, png)) = data.split_first() else {
        return;
    };
    let mut png = png.to_vec();
    if mode & 1 == 0 {
        fix_png_crcs(&mut png);
    }
    let path = Path::new("frame.png");
    match image_size(&png, path) {
        Ok((w, h)) => assert!(w > 0 && h > 0, "{w}x{h}"),
        Err(e) => {
            let text = e.to_string();
            assert!(
                text.contains("frame.png"),
                "the error names the file: {text}"
            );
        }
    }
});
