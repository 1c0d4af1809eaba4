//! Golden hashes of rendered synthetic bytes: any change to the renderer's output shows up
//! here, and must come with a new [`sutureformer_synth::VERSION`] (datasets record it to
//! promise bit-identical re-renders).

use crate::{Result, fnv1a};
use sutureformer_synth::{Generator, SceneConfig};

/// The generator version that [`GOLDEN`] belongs to.
pub const GOLDEN_VERSION: &str = "0.2.0";

/// [`render_hashes`] for generator version [`GOLDEN_VERSION`].
pub const GOLDEN: [u64; 5] = [
    0x3827_db4a_321e_dfba,
    0x23aa_2345_0ced_ccd1,
    0x6a94_d385_ac76_b66d,
    0x5898_bd6a_4140_f3d6,
    0xdea6_3470_c2ec_8877,
];

/// FNV-1a hashes of, in order: frame 10 of clip (1, 2) of seed 42 at 320×240 (RGB bytes);
/// the 64×64 window around its tip; the clip's keyframes (`frame`, `x`, `y`
/// little-endian); the true tip of every frame (`f64` little-endian); and the clip's
/// scene parameters (`f64` little-endian, in order).
pub fn render_hashes() -> Result<[u64; 5]> {
    let cfg = SceneConfig {
        width: 320,
        height: 240,
        ..SceneConfig::default()
    };
    let generator = Generator::new(cfg, 42)?;
    let clip = generator.clip(1, 2);
    let mut frame = vec![0u8; 320 * 240 * 3];
    clip.render(10, &mut frame)?;
    let [x, y] = clip.tip(10).ok_or("no tip at frame 10")?;
    let mut crop = vec![0u8; 64 * 64 * 3];
    clip.render_window(10, x as i64 - 32, y as i64 - 32, 64, 64, &mut crop)?;
    let mut keys = Vec::new();
    for k in clip.keyframes() {
        keys.extend(k.frame.to_le_bytes());
        keys.extend(k.x.to_le_bytes());
        keys.extend(k.y.to_le_bytes());
    }
    let mut tips = Vec::new();
    for f in 0..clip.n_frames() {
        let tip = clip.tip(f).ok_or_else(|| format!("no tip at frame {f}"))?;
        tips.extend(tip.into_iter().flat_map(f64::to_le_bytes));
    }
    let scene: Vec<u8> = clip
        .scene_parameters()
        .iter()
        .flat_map(|(_, v)| v.to_le_bytes())
        .collect();
    Ok([
        fnv1a(frame),
        fnv1a(crop),
        fnv1a(keys),
        fnv1a(tips),
        fnv1a(scene),
    ])
}

/// Checks [`render_hashes`] against [`GOLDEN`] (and that the generator is still at
/// [`GOLDEN_VERSION`]); returns the hashes.
pub fn check_render_hashes() -> Result<[u64; 5]> {
    let got = render_hashes()?;
    let version = sutureformer_synth::VERSION;
    if version != GOLDEN_VERSION {
        return Err(format!(
            "generator version {version}: a new version needs new golden hashes \
             (got {got:#018x?})"
        )
        .into());
    }
    if got != GOLDEN {
        return Err(format!(
            "rendered bytes of generator {version} differ:\n got {got:#018x?}\nwant {GOLDEN:#018x?}"
        )
        .into());
    }
    Ok(got)
}
