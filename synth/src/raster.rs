//! Per-pixel rendering of a window: bilinear texture sample, instruments as shaded
//! capsules (evaluated only in tiles they touch), light fall-off and sensor noise.
//!
//! Every pixel's value is a function of its absolute coordinates and the frame only:
//! the tile partition decides which capsules are *tested*, never the result, because a
//! capsule outside a tile's list provably covers none of its pixels and a capsule with
//! zero coverage is skipped exactly. So any window gives the same bytes as the full frame.

use crate::rng::pixel_hash;
use crate::texture::Texture;
use alloc::vec::Vec;
use libm::sqrtf;

/// Light direction (screen x, screen y, toward the camera), normalised.
const LIGHT: [f32; 3] = [-0.408_248_3, -0.544_331, 0.733_799_4];
/// Blinn half vector between LIGHT and the view direction (0, 0, 1), normalised.
const HALF: [f32; 3] = [-0.219_784_1, -0.293_045_5, 0.930_492_9];

/// How an object is shaded.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Material {
    pub albedo: [f32; 3],
    pub ambient: f32,
    pub diffuse: f32,
    pub spec: f32,
    /// Specular threshold on `N·H` (closer to 1 = sharper highlight).
    pub spec_thr: f32,
    /// Shadow: multiply the colour underneath by `1 - albedo[0] * coverage`.
    pub shadow: bool,
}

/// A capsule (segment with linearly varying radius), in screen pixels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Capsule {
    a: [f32; 2],
    ba: [f32; 2],
    inv_len2: f32,
    inv_len: f32,
    r0: f32,
    dr: f32,
    inv_soft: f32,
    /// `r_max + soft / 2`: beyond this distance the coverage is exactly 0.
    reach: f32,
    /// Normal · light and normal · half vector of the capsule's in-plane normal.
    ln: f32,
    hn: f32,
    obj: u16,
    bbox: [f32; 4],
}

/// The instruments of one frame.
#[derive(Clone, Debug, Default)]
pub(crate) struct Layers {
    caps: Vec<Capsule>,
    mats: Vec<Material>,
}

impl Layers {
    /// Starts a new object (drawn over the previous ones).
    pub(crate) fn object(&mut self, m: Material) -> u16 {
        self.mats.push(m);
        (self.mats.len() - 1) as u16
    }

    /// Adds a capsule to object `obj` (the last object started). Non-finite input is
    /// dropped.
    pub(crate) fn capsule(
        &mut self,
        obj: u16,
        a: [f32; 2],
        b: [f32; 2],
        r0: f32,
        r1: f32,
        soft: f32,
    ) {
        let vals = [a[0], a[1], b[0], b[1], r0, r1, soft];
        if vals.iter().any(|v| !v.is_finite()) || soft <= 0.0 || r0 < 0.0 || r1 < 0.0 {
            return;
        }
        let ba = [b[0] - a[0], b[1] - a[1]];
        let len2 = ba[0] * ba[0] + ba[1] * ba[1];
        let (inv_len2, inv_len) = if len2 > 1e-12 {
            (1.0 / len2, 1.0 / sqrtf(len2))
        } else {
            (0.0, 0.0)
        };
        let nv = [ba[1] * inv_len, -ba[0] * inv_len];
        let reach = r0.max(r1) + 0.5 * soft;
        let m = reach + 1.0;
        self.caps.push(Capsule {
            a,
            ba,
            inv_len2,
            inv_len,
            r0,
            dr: r1 - r0,
            inv_soft: 1.0 / soft,
            reach,
            ln: nv[0] * LIGHT[0] + nv[1] * LIGHT[1],
            hn: nv[0] * HALF[0] + nv[1] * HALF[1],
            obj,
            bbox: [
                a[0].min(b[0]) - m,
                a[1].min(b[1]) - m,
                a[0].max(b[0]) + m,
                a[1].max(b[1]) + m,
            ],
        });
    }
}

/// Per-frame constants of the pixel function.
pub(crate) struct View<'a> {
    pub tex: &'a Texture,
    /// Texture coordinates in 16.16 fixed point: `u = x * scale + bx`, `v = y * scale + by`.
    pub scale: i64,
    pub bx: i64,
    pub by: i64,
    /// Light fall-off centre, `1 / half-size` per axis, strength, gain.
    pub light_c: [f32; 2],
    pub inv_hw: [f32; 2],
    pub vignette: f32,
    pub gain: f32,
    pub noise_key: u32,
    /// Sensor noise amplitude in 8-bit levels.
    pub noise_amp: f32,
}

const TILE: u32 = 32;

/// Distance from point `p` to the capsule's axis segment.
fn seg_dist(c: &Capsule, p: [f32; 2]) -> f32 {
    let px = p[0] - c.a[0];
    let py = p[1] - c.a[1];
    let h = ((px * c.ba[0] + py * c.ba[1]) * c.inv_len2).clamp(0.0, 1.0);
    let dx = px - c.ba[0] * h;
    let dy = py - c.ba[1] * h;
    sqrtf(dx * dx + dy * dy)
}

#[derive(Clone, Copy)]
struct Best {
    obj: u16,
    depth: f32,
    cov: f32,
    n: f32,
    ln: f32,
    hn: f32,
}

#[inline(always)]
fn composite(c: &mut [f32; 3], best: &Best, mats: &[Material]) {
    let Some(m) = mats.get(usize::from(best.obj)) else {
        return;
    };
    if m.shadow {
        let k = 1.0 - m.albedo[0] * best.cov;
        c[0] *= k;
        c[1] *= k;
        c[2] *= k;
        return;
    }
    let n = best.n;
    let nz = sqrtf((1.0 - n * n).max(0.0));
    let diff = (n * best.ln + nz * LIGHT[2]).max(0.0);
    let nh = n * best.hn + nz * HALF[2];
    let s = ((nh - m.spec_thr) / (1.0 - m.spec_thr)).max(0.0);
    let s2 = s * s;
    let spec = m.spec * s2 * s2;
    let k = m.ambient + m.diffuse * diff;
    let a = best.cov;
    for (ch, albedo) in c.iter_mut().zip(m.albedo) {
        let col = albedo * k + spec;
        *ch = *ch * (1.0 - a) + col * a;
    }
}

/// Mask of the three 11-bit texel lanes (at bits 0, 21, 42).
const LANES: u64 = 0x7ff | (0x7ff << 21) | (0x7ff << 42);

/// Lerp of three packed lanes with an 8-bit weight `f` (0..=256), truncating.
#[inline(always)]
fn lerp_lanes(a: u64, b: u64, f: u64) -> u64 {
    ((a * (256 - f) + b * f) >> 8) & LANES
}

/// Renders the window `[wx0, wx0 + ww) × [wy0, wy0 + wh)` of a `fw × fh` frame into
/// `out` (RGB8, row-major, `ww * wh * 3` bytes, length checked by the caller). Pixels
/// outside the frame are 0.
///
/// The tissue path is integer arithmetic (packed fixed-point bilinear sampling, fixed-
/// point light fall-off and noise); pixels that an instrument actually covers take a
/// float path. Which path a pixel takes depends only on the pixel.
#[allow(clippy::too_many_arguments)]
pub(crate) fn render(
    view: &View<'_>,
    layers: &Layers,
    fw: u32,
    fh: u32,
    wx0: i64,
    wy0: i64,
    ww: u32,
    wh: u32,
    out: &mut [u8],
) {
    let n = ww as usize * wh as usize * 3;
    let Some(out) = out.get_mut(..n) else {
        return;
    };
    out.fill(0);
    // intersection of the window with the frame, in frame coordinates
    let x_lo = wx0.max(0);
    let y_lo = wy0.max(0);
    let x_hi = (wx0 + i64::from(ww)).min(i64::from(fw));
    let y_hi = (wy0 + i64::from(wh)).min(i64::from(fh));
    if x_lo >= x_hi || y_lo >= y_hi {
        return;
    }
    let (x_lo, y_lo, x_hi, y_hi) = (x_lo as u32, y_lo as u32, x_hi as u32, y_hi as u32);
    let tex = view.tex;
    let tw = tex.w;
    let umax = ((tex.w as i64 - 2) << 16) + 0xffff;
    let vmax = ((tex.h as i64 - 2) << 16) + 0xffff;
    // separable light fall-off in 16.16 fixed point, tabulated for the window's columns
    // (a function of x only)
    let vx: Vec<i32> = (x_lo..x_hi)
        .map(|x| {
            let f = falloff(x as f32, view.light_c[0], view.inv_hw[0], view.vignette);
            (f * 65536.0 + 0.5) as i32
        })
        .collect();
    // noise amplitude in 16.16 per unit of the triangular term (-255..=255)
    let amp_l = (view.noise_amp * (65536.0 / 255.0) + 0.5) as i32;
    let mut list: Vec<u16> = Vec::with_capacity(layers.caps.len());
    let mut ty = y_lo;
    while ty < y_hi {
        let ty1 = (ty + TILE).min(y_hi);
        let mut tx = x_lo;
        while tx < x_hi {
            let tx1 = (tx + TILE).min(x_hi);
            // capsules that may touch this tile, in drawing order
            list.clear();
            let (bx0, by0, bx1, by1) = (tx as f32, ty as f32, (tx1 - 1) as f32, (ty1 - 1) as f32);
            let centre = [0.5 * (bx0 + bx1), 0.5 * (by0 + by1)];
            let hd = 0.5 * sqrtf((bx1 - bx0) * (bx1 - bx0) + (by1 - by0) * (by1 - by0));
            for (i, c) in layers.caps.iter().enumerate() {
                if c.bbox[0] > bx1 || c.bbox[2] < bx0 || c.bbox[1] > by1 || c.bbox[3] < by0 {
                    continue;
                }
                if seg_dist(c, centre) > hd + c.reach + 1.0 {
                    continue;
                }
                list.push(i as u16);
            }
            for y in ty..ty1 {
                let yf = y as f32;
                let v = (i64::from(y) * view.scale + view.by).clamp(0, vmax);
                let iv = (v >> 16) as usize;
                let fv = ((v >> 8) & 0xff) as u64;
                let row0 = iv * tw;
                let row1 = row0 + tw;
                // gain in 1/1024 per texture unit (1/512): 255/512 maps texture units to
                // 8-bit levels
                let fy = view.gain
                    * falloff(yf, view.light_c[1], view.inv_hw[1], view.vignette)
                    * (255.0 / 512.0);
                let vy = (fy * 1024.0 + 0.5) as i32;
                let o0 = ((i64::from(y) - wy0) as usize * ww as usize
                    + (i64::from(tx) - wx0) as usize)
                    * 3;
                let o1 = o0 + (tx1 - tx) as usize * 3;
                let (Some(orow), Some(vxs)) = (
                    out.get_mut(o0..o1),
                    vx.get((tx - x_lo) as usize..(tx1 - x_lo) as usize),
                ) else {
                    continue;
                };
                for ((x, px), &vxx) in (tx..tx1).zip(orow.chunks_exact_mut(3)).zip(vxs) {
                    let u = (i64::from(x) * view.scale + view.bx).clamp(0, umax);
                    let iu = (u >> 16) as usize;
                    let fu = ((u >> 8) & 0xff) as u64;
                    let (Some(&[t00, t10]), Some(&[t01, t11])) = (
                        tex.data.get(row0 + iu..row0 + iu + 2),
                        tex.data.get(row1 + iu..row1 + iu + 2),
                    ) else {
                        continue;
                    };
                    let c = lerp_lanes(lerp_lanes(t00, t10, fu), lerp_lanes(t01, t11, fu), fv);
                    // light fall-off in SWAR: 10-bit gain per lane (lanes stay below 2^21)
                    let vig = ((vxx * vy) >> 16) as u64;
                    let lit = (c * vig + ((1 << 9) | (1 << 30) | (1 << 51))) >> 10;
                    let h = pixel_hash(x, y, view.noise_key);
                    let lum = ((h & 0xff) + ((h >> 8) & 0xff)) as i32 - 255;
                    let noise = lum * amp_l;
                    if !list.is_empty() {
                        let mut cf = [
                            (c & 0x7ff) as f32 * (1.0 / 512.0),
                            ((c >> 21) & 0x7ff) as f32 * (1.0 / 512.0),
                            ((c >> 42) & 0x7ff) as f32 * (1.0 / 512.0),
                        ];
                        if shade_objects(&mut cf, x as f32, yf, &list, layers) {
                            let g = vig as f32 * (512.0 / 1024.0);
                            let nf = noise as f32 * (1.0 / 65536.0);
                            for ch in 0..3 {
                                let val = cf[ch] * g + nf;
                                // round to nearest by IEEE addition of 2^23 (exact)
                                px[ch] =
                                    ((val.clamp(0.0, 255.0) + 8_388_608.0).to_bits() & 0xff) as u8;
                            }
                            continue;
                        }
                    }
                    let nz = (noise + 0x8000) >> 16;
                    px[0] = ((lit & 0x7ff) as i32 + nz).clamp(0, 255) as u8;
                    px[1] = (((lit >> 21) & 0x7ff) as i32 + nz).clamp(0, 255) as u8;
                    px[2] = (((lit >> 42) & 0x7ff) as i32 + nz).clamp(0, 255) as u8;
                }
            }
            tx = tx1;
        }
        ty = ty1;
    }
}

/// One axis of the endoscope's light fall-off: `1 - k d² (0.6 + 0.4 d²)`, `d` the
/// distance from the light centre in half-frame units.
fn falloff(p: f32, centre: f32, inv_half: f32, k: f32) -> f32 {
    let d = (p - centre) * inv_half;
    let d2 = d * d;
    (1.0 - k * d2 * (0.6 + 0.4 * d2)).max(0.05)
}

#[inline(always)]
/// Composites the instruments over `c`; returns whether any covered the pixel.
fn shade_objects(c: &mut [f32; 3], xf: f32, yf: f32, list: &[u16], layers: &Layers) -> bool {
    let mut touched = false;
    let mut best = Best {
        obj: u16::MAX,
        depth: f32::NEG_INFINITY,
        cov: 0.0,
        n: 0.0,
        ln: 0.0,
        hn: 0.0,
    };
    for &i in list {
        let Some(cap) = layers.caps.get(usize::from(i)) else {
            continue;
        };
        if cap.obj != best.obj {
            if best.cov > 0.0 {
                composite(c, &best, &layers.mats);
                touched = true;
            }
            best = Best {
                obj: cap.obj,
                depth: f32::NEG_INFINITY,
                cov: 0.0,
                n: 0.0,
                ln: 0.0,
                hn: 0.0,
            };
        }
        let px = xf - cap.a[0];
        let py = yf - cap.a[1];
        let h = ((px * cap.ba[0] + py * cap.ba[1]) * cap.inv_len2).clamp(0.0, 1.0);
        let dx = px - cap.ba[0] * h;
        let dy = py - cap.ba[1] * h;
        let d2 = dx * dx + dy * dy;
        if d2 >= cap.reach * cap.reach {
            continue;
        }
        let d = sqrtf(d2);
        let r = cap.r0 + cap.dr * h;
        let depth = r - d;
        let cov = (depth * cap.inv_soft + 0.5).clamp(0.0, 1.0);
        if cov <= 0.0 || depth <= best.depth {
            continue;
        }
        let s = (px * cap.ba[1] - py * cap.ba[0]) * cap.inv_len;
        best.depth = depth;
        best.cov = cov;
        best.n = if r > 0.0 {
            (s / r).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        best.ln = cap.ln;
        best.hn = cap.hn;
    }
    if best.cov > 0.0 {
        composite(c, &best, &layers.mats);
        touched = true;
    }
    touched
}
