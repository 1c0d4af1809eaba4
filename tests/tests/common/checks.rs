// The golden test functions, included by golden.rs (native and Node) and
// golden_browser.rs (Chromium): one set of checks on every target.

use sutureformer_golden::native::{self, BUNDLES};
use sutureformer_golden::scene;

/// Prints a line: on stdout natively, on the console under wasm-bindgen-test.
macro_rules! report {
    ($($arg:tt)*) => {{
        #[cfg(target_arch = "wasm32")]
        wasm_bindgen_test::console_log!($($arg)*);
        #[cfg(not(target_arch = "wasm32"))]
        println!($($arg)*);
    }};
}

/// The value of a check, or a panic with its error.
fn ok<T>(r: sutureformer_golden::Result<T>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn native_matches_pytorch_on_every_golden_bundle() {
    for b in &BUNDLES {
        let got = ok(native::run_bundle(b));
        report!("{}", ok(native::check_parity(b, &got)).trim_end());
    }
}

/// The golden weights are compiled in word-aligned, so the checks run the kernels a
/// loaded bundle runs (the `f32` paths with their SIMD variants), not the byte path.
#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn golden_weights_are_word_aligned() {
    for b in &BUNDLES {
        assert_eq!(b.weights().as_ptr() as usize % 8, 0, "{}", b.name);
    }
}

/// The convolution this target dispatches to (AVX-512F or AVX2 natively, the SIMD128
/// row tiles or position tiles on wasm32) equals the definition bit for bit: bias, then
/// input channels in order, then the 9 taps row-major, zeros outside the input, each
/// product rounded before its add; on shapes that reach the SIMD128 row tiles at
/// strides 1 and 2 with one and two vectors a tile, with and without ReLU, and shapes
/// that fall back to the position tiles. (core's unit tests check every path natively;
/// this runs on every target the goldens run on.)
#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn convolution_matches_the_definition_bit_for_bit() {
    use sutureformer_core::nn::{Conv3x3, Tensor};
    let values = |n: usize, seed: u32| -> Vec<f32> {
        let mut s = seed.wrapping_mul(2654435761).wrapping_add(1);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s % 2001) as f32 / 1000.0 - 1.0
            })
            .collect()
    };
    let bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    // (c_in, c_out, height, width, stride): row tiles of 8 + 4 columns, of 4, at both
    // strides, odd input sizes at stride 2, and fallbacks (c_out or columns off 4).
    let shapes = [
        (3, 8, 12, 24, 1),
        (4, 4, 16, 16, 2),
        (2, 12, 9, 25, 2),
        (5, 4, 7, 4, 1),
        (3, 5, 6, 8, 1),
        (2, 4, 5, 6, 1),
        (4, 8, 8, 8, 2),
        // Stride-2 direct tiles (wasm32: 8 + 4 columns; AVX2: its padded rows), an odd
        // number of input rows.
        (3, 4, 9, 24, 2),
    ];
    for (k, &(ci, co, h, w, s)) in shapes.iter().enumerate() {
        let seed = 10 * k as u32;
        let (wt, b, x) = (values(co * ci * 9, seed), values(co, seed + 1), values(ci * h * w, seed + 2));
        let (wb, bb) = (bytes(&wt), bytes(&b));
        let conv = Conv3x3::new(
            Tensor::from_le_bytes(&wb).unwrap(),
            Tensor::from_le_bytes(&bb).unwrap(),
            ci,
            co,
            s,
        )
        .unwrap();
        let (ho, wo) = (conv.out_size(h), conv.out_size(w));
        for relu in [false, true] {
            let mut work = vec![0.0; conv.work_len(h, w)];
            let mut y = vec![0.0; co * ho * wo];
            conv.forward(&x, h, w, relu, &mut work, &mut y).unwrap();
            for o in 0..co {
                for r in 0..ho {
                    for c in 0..wo {
                        let mut acc = b[o];
                        for i in 0..ci {
                            for kr in 0..3 {
                                for kc in 0..3 {
                                    let (yy, xx) = ((s * r + kr) as isize - 1, (s * c + kc) as isize - 1);
                                    let v = if yy < 0 || xx < 0 || yy as usize >= h || xx as usize >= w {
                                        0.0
                                    } else {
                                        x[(i * h + yy as usize) * w + xx as usize]
                                    };
                                    acc += wt[((o * ci + i) * 3 + kr) * 3 + kc] * v;
                                }
                            }
                        }
                        if relu && acc < 0.0 {
                            acc = 0.0;
                        }
                        let got = y[(o * ho + r) * wo + c];
                        assert_eq!(
                            got.to_bits(),
                            acc.to_bits(),
                            "{ci}->{co} {h}x{w} stride {s} relu {relu}: channel {o} at ({r}, {c})"
                        );
                    }
                }
            }
        }
    }
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn guidance_channel_is_rebuilt_exactly() {
    for b in &BUNDLES {
        ok(native::check_guidance(b));
    }
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn native_outputs_hash_to_the_committed_values() {
    let mut report = String::new();
    let mut equal = true;
    for b in &BUNDLES {
        let h = ok(native::native_hash(b));
        let want = native::committed_hash(b.name);
        equal &= want == Some(h);
        report.push_str(&format!("{} {h:016x}\n", b.name));
    }
    report!("native output hashes:\n{}", report.trim_end());
    assert!(
        equal,
        "native output hashes differ from tests/golden/native-hash.txt:\n{report}"
    );
}

#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn rendered_bytes_match_the_golden_hashes() {
    let got = ok(scene::check_render_hashes());
    report!("synth {}: {got:#018x?}", sutureformer_synth::VERSION);
}

/// The committed hash of the firmware example's predicted path
/// (`tests/golden/firmware-hash.txt`).
fn committed_firmware_hash() -> Option<u64> {
    include_str!("../../golden/firmware-hash.txt")
        .lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix("firmware "))
        .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
}

/// The firmware example's clip (`sutureformer_golden::firmware`) predicted through core's
/// streaming `Session` (whole RGB frames in; the firmware does the same steps by hand on
/// the emulated Cortex-M7, and `tests/cortex-m/run` compares its printed hash with the
/// same committed value).
#[cfg_attr(target_arch = "wasm32", wasm_bindgen_test::wasm_bindgen_test)]
#[cfg_attr(not(target_arch = "wasm32"), test)]
fn firmware_path_hashes_to_the_committed_value() {
    use sutureformer_core::geometry::{FrameSize, Point};
    use sutureformer_core::guide::Guide;
    use sutureformer_core::kinematic::Kinematic;
    use sutureformer_core::model::Model;
    use sutureformer_core::observe::{GuidanceMode, Pixels};
    use sutureformer_core::session::{Session, Tip};
    use sutureformer_golden::firmware::{self, HEIGHT, MAX_T, N_PRED, WIDTH};

    let weights = include_bytes!("../../golden/student-causal-kinematic/weights.safetensors");
    let kinematic = include_bytes!("../../golden/student-causal-kinematic/kinematic.safetensors");
    // The bundle's model.json: delta_max 0.05 (kf6), crop 128, causal guidance.
    let model = Model::from_safetensors(weights, 0.05)
        .and_then(|m| m.with_crop(128))
        .and_then(|m| m.with_guidance(GuidanceMode::Causal))
        .unwrap();
    let guide = Guide::Kinematic(Kinematic::from_safetensors(kinematic).unwrap());
    let size = FrameSize::new(WIDTH as u32, HEIGHT as u32).unwrap();
    let mut session = Session::new(&model, MAX_T).unwrap();
    let mut frame = vec![0u8; WIDTH * HEIGHT * 3];
    for t in 0..MAX_T {
        firmware::capture(t, &mut frame);
        let (x, y) = firmware::tip(t);
        let tip = Tip {
            x,
            y,
            confidence: firmware::confidence(t),
            is_keyframe: firmware::is_keyframe(t),
        };
        session.push(&model, size, tip, Pixels::Rgb(&frame)).unwrap();
    }
    let mut goals = [Point::default(); N_PRED];
    let mut positions = [Point::default(); N_PRED];
    session.predict(&model, &guide, &mut goals, &mut positions).unwrap();
    let h = firmware::path_hash(&positions, &goals);
    report!("firmware {h:016x}");
    assert_eq!(
        committed_firmware_hash(),
        Some(h),
        "the firmware clip's path hashes to {h:016x}, not tests/golden/firmware-hash.txt's"
    );
}
