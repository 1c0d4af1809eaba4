//! Writes a few frames, a tip-centred crop and a contact sheet of synthetic suturing
//! clips as PNG files.
//!
//! `cargo run --release -p sutureformer-synth --example preview -- <out_dir> [seed] [clips]`
//!
//! The contact sheet has one row per clip and one column per keyframe event (start,
//! entry, mid-bite, exit, pull, end) at 1/4 scale, with the true tip marked in green
//! (yellow while it is hidden under the tissue). `crops.png` has one row per clip and the
//! 128×128 windows a model sees around the annotated tip at three observed keyframes:
//! mid-approach, the entry (the last observed frame of kf3) and three quarters through
//! the bite (the last observed frame of kf6): the grasper that shows where the pull will
//! go is in view.

use std::error::Error;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use sutureformer_synth::{Generator, SceneConfig};

fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> Result<(), Box<dyn Error>> {
    let mut enc = png::Encoder::new(BufWriter::new(File::create(path)?), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(rgb)?;
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args
        .next()
        .ok_or("usage: preview <out_dir> [seed] [clips]")?;
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    let clips: u32 = args.next().map_or(Ok(4), |s| s.parse())?;
    let dir = Path::new(&dir);
    std::fs::create_dir_all(dir)?;

    let generator = Generator::new(SceneConfig::default(), seed)?;
    let [w, h] = [generator.config().width, generator.config().height];
    let (tw, th) = (w / 4, h / 4);
    let events = [0usize, 2, 4, 6, 7, 8];
    let (sw, sh) = (tw * events.len() as u32, th * clips);
    let mut sheet = vec![0u8; (sw * sh * 3) as usize];
    let mut frame = vec![0u8; (w * h * 3) as usize];
    let crop_events = [1usize, 2, 5];
    let (cw, gap) = (128u32, 4u32);
    let crops_w = crop_events.len() as u32 * (cw + gap) - gap;
    let mut crops = vec![255u8; (crops_w * (clips * (cw + gap)) * 3) as usize];
    for c in 0..clips {
        let clip = generator.clip(c, c * 7 + 1);
        let keyframes = clip.keyframes();
        for (col, &e) in events.iter().enumerate() {
            let f = keyframes[e].frame;
            clip.render(f, &mut frame)?;
            if c == 0 {
                write_png(&dir.join(format!("clip{c}_frame{f:03}.png")), w, h, &frame)?;
            }
            // downscale 4x4 boxes into the sheet
            for y in 0..th {
                for x in 0..tw {
                    for ch in 0..3 {
                        let mut s = 0u32;
                        for dy in 0..4 {
                            for dx in 0..4 {
                                let i = (((y * 4 + dy) * w + x * 4 + dx) * 3 + ch) as usize;
                                s += u32::from(frame[i]);
                            }
                        }
                        let o = (((c * th + y) * sw + col as u32 * tw + x) * 3 + ch) as usize;
                        sheet[o] = (s / 16) as u8;
                    }
                }
            }
            if let (Some([tx, ty]), Some(vis)) = (clip.tip(f), clip.tip_visible(f)) {
                let colour = if vis { [0, 255, 0] } else { [255, 230, 0] };
                let (cx, cy) = ((tx / 4.0) as i64, (ty / 4.0) as i64);
                for d in -3i64..=3 {
                    for (x, y) in [(cx + d, cy), (cx, cy + d)] {
                        if (0..i64::from(tw)).contains(&x) && (0..i64::from(th)).contains(&y) {
                            let o = (((i64::from(c * th) + y) * i64::from(sw)
                                + i64::from(col as u32 * tw)
                                + x)
                                * 3) as usize;
                            sheet[o..o + 3].copy_from_slice(&colour);
                        }
                    }
                }
            }
        }
        for (col, &e) in crop_events.iter().enumerate() {
            let k = keyframes[e];
            let mut crop = vec![0u8; (cw * cw * 3) as usize];
            clip.render_window(k.frame, k.x as i64 - 64, k.y as i64 - 64, cw, cw, &mut crop)?;
            for y in 0..cw {
                let src = (y * cw * 3) as usize;
                let dst = (((c * (cw + gap) + y) * crops_w + col as u32 * (cw + gap)) * 3) as usize;
                crops[dst..dst + (cw * 3) as usize]
                    .copy_from_slice(&crop[src..src + (cw * 3) as usize]);
            }
        }
        if c == 0 {
            let f = keyframes[4].frame;
            let [tx, ty] = clip.tip(f).unwrap_or([0.0, 0.0]);
            let mut crop = vec![0u8; 128 * 128 * 3];
            let (x0, y0) = (tx.round() as i64 - 64, ty.round() as i64 - 64);
            clip.render_window(f, x0, y0, 128, 128, &mut crop)?;
            write_png(&dir.join(format!("clip0_crop{f:03}.png")), 128, 128, &crop)?;
        }
    }
    write_png(&dir.join("contact_sheet.png"), sw, sh, &sheet)?;
    write_png(
        &dir.join("crops.png"),
        crops_w,
        clips * (cw + gap) - gap,
        &crops[..(crops_w * (clips * (cw + gap) - gap) * 3) as usize],
    )?;
    println!("wrote {} clips to {}", clips, dir.display());
    Ok(())
}
