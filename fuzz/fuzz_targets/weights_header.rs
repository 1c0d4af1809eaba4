//! Core's weights reader alone (`Model::from_safetensors` / `with_architecture`: the
//! safetensors header, the `architecture` in `__metadata__`, every tensor's name, dtype,
//! shape and offsets), without running the model; what loads must answer its size queries.
//! The `weights` target also runs what loads.
//!
//! Input: as the `weights` target's: a mode byte, then the whole file (bit 0 clear) or a
//! `u32` data-section length (at most 256 KiB here) and the header JSON, to which the
//! target adds the 8-byte length prefix and a data section of `0.01f32`s. Bit 1: pass the
//! teacher architecture explicitly.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use sutureformer_core::model::{Architecture, Model};
use sutureformer_fuzz::Input;

const MAX_DATA: usize = 256 << 10;

/// `MAX_DATA` bytes of little-endian `0.01f32`.
fn data_section() -> &'static [u8] {
    static D: OnceLock<Vec<u8>> = OnceLock::new();
    D.get_or_init(|| {
        (0..MAX_DATA)
            .map(|i| [0x0a, 0xd7, 0x23, 0x3c][i % 4])
            .collect()
    })
}

fuzz_target!(|data: &[u8]| {
    let mut r = Input::new(data);
    let mode = r.u8();
    let built: Vec<u8>;
    let file: &[u8] = if mode & 1 == 0 {
        r.rest()
    } else {
        let data_len = (r.u32() as usize).min(MAX_DATA);
        let header = r.rest();
        let mut f = Vec::with_capacity(8 + header.len() + data_len);
        f.extend_from_slice(&(header.len() as u64).to_le_bytes());
        f.extend_from_slice(header);
        f.extend_from_slice(&data_section()[..data_len]);
        built = f;
        &built
    };
    let loaded = if mode & 2 == 0 {
        Model::from_safetensors(file, 0.07)
    } else {
        Model::with_architecture(file, &Architecture::teacher(), 0.07)
    };
    match loaded {
        Ok(model) => {
            assert!(model.architecture().validate().is_ok());
            let _ = (
                model.crop(),
                model.d_model(),
                model.frame_len(),
                model.conv_macs(),
                model.scratch_len(3),
                model.stream_len(3),
            );
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
