//! `Model::from_safetensors` / `Model::with_architecture` (core's weights reader, with the
//! `architecture` JSON in `__metadata__`) on arbitrary bytes; a model that loads is then
//! run (encode + a rollout) on tiny crops, so any architecture the reader accepts must
//! also be safe to execute.
//!
//! Input: one mode byte, then either the whole file (bit 0 clear) or, with bit 0 set, a
//! `u32` data-section length (at most 1 MiB) and the header JSON: the target adds the
//! 8-byte length prefix and a data section of small finite floats, so mutations of the
//! header are not wasted on an inconsistent length field. Bit 1: pass the teacher
//! architecture explicitly. Bits 2..5: the crop size of the run.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::guide::Guide;
use sutureformer_core::model::{Architecture, Model, Runtime};
use sutureformer_core::rollout::predict;
use sutureformer_fuzz::Input;

/// The most `f32` scratch values a loaded model may ask for before the run is skipped
/// (the library reports its needs; the target only declines to allocate past 64 MiB).
const MAX_SCRATCH: usize = 16 << 20;

fuzz_target!(|data: &[u8]| {
    let mut r = Input::new(data);
    let mode = r.u8();
    let file: Vec<u8> = if mode & 1 == 0 {
        r.rest().to_vec()
    } else {
        let data_len = (r.u32() as usize).min(1 << 20);
        let header = r.rest();
        let mut f = Vec::with_capacity(8 + header.len() + data_len);
        f.extend_from_slice(&(header.len() as u64).to_le_bytes());
        f.extend_from_slice(header);
        f.extend((0..data_len).map(|i| [0x0a, 0xd7, 0x23, 0x3c][i % 4])); // 0.01f32
        f
    };
    let loaded = if mode & 2 == 0 {
        Model::from_safetensors(&file, 0.07)
    } else {
        Model::with_architecture(&file, &Architecture::teacher(), 0.07)
    };
    let model = match loaded {
        Ok(m) => m,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let crop = 2 * (usize::from(mode >> 2 & 15) + 1);
    let model = match model.with_crop(crop) {
        Ok(m) => m,
        Err(e) => panic!("crop {crop} is valid but was refused: {e}"),
    };
    let t = 3;
    let need = model.scratch_len(t);
    if need > MAX_SCRATCH {
        return;
    }
    let _ = model.conv_macs();
    let mut scratch = vec![0f32; need];
    let images: Vec<f32> = (0..t * model.frame_len())
        .map(|i| (i % 7) as f32 / 7.0)
        .collect();
    let observed = [
        Point::new(0.4, 0.5),
        Point::new(0.45, 0.52),
        Point::new(0.5, 0.55),
    ];
    let frame = FrameSize::new(64, 48).expect("valid frame size");
    let mut z = vec![0f32; model.d_model()];
    let mut goals = [Point::default(); 4];
    let mut positions = [Point::default(); 4];
    let mut rt = Runtime::new(&model, &mut scratch);
    if let Err(e) = predict(
        &mut rt,
        &images,
        &observed,
        &[false; 3],
        frame,
        &Guide::Extrapolator(Extrapolator::Quadratic),
        &mut z,
        &mut goals,
        &mut positions,
    ) {
        let _ = e.to_string();
    }
});
