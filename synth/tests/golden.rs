//! Golden hashes of rendered bytes: any change to the renderer's output shows up here, and
//! must come with a new `VERSION` (datasets record it to promise bit-identical re-renders).
//! The same test is meant to run on every target (it needs neither files nor threads).

use sutureformer_synth::{Generator, SceneConfig, VERSION};

/// FNV-1a, 64 bit.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn hashes() -> [u64; 4] {
    let cfg = SceneConfig {
        width: 320,
        height: 240,
        ..SceneConfig::default()
    };
    let generator = Generator::new(cfg, 42).unwrap();
    let clip = generator.clip(1, 2);
    let mut frame = vec![0u8; 320 * 240 * 3];
    clip.render(10, &mut frame).unwrap();
    let [x, y] = clip.tip(10).unwrap();
    let mut crop = vec![0u8; 64 * 64 * 3];
    clip.render_window(10, x as i64 - 32, y as i64 - 32, 64, 64, &mut crop)
        .unwrap();
    let keys: Vec<u8> = clip
        .keyframes()
        .iter()
        .flat_map(|k| {
            [
                k.frame.to_le_bytes().to_vec(),
                k.x.to_le_bytes().to_vec(),
                k.y.to_le_bytes().to_vec(),
            ]
            .concat()
        })
        .collect();
    let tips: Vec<u8> = (0..clip.n_frames())
        .flat_map(|f| clip.tip(f).unwrap().map(f64::to_le_bytes).concat())
        .collect();
    [fnv1a(&frame), fnv1a(&crop), fnv1a(&keys), fnv1a(&tips)]
}

#[test]
fn rendered_bytes_match_the_golden_hashes() {
    let got = hashes();
    println!("{VERSION}: {got:#018x?}");
    assert_eq!(VERSION, "0.1.0", "a new version needs new golden hashes");
    assert_eq!(got, GOLDEN);
}

/// Hashes of [`hashes`] for generator version 0.1.0.
const GOLDEN: [u64; 4] = [
    0xcaac_af28_db08_c932,
    0x0ff4_ef2a_b5ff_b39e,
    0x193b_0c38_8496_fe13,
    0x4e59_dedb_cd47_83e7,
];
