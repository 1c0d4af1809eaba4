//! Per-pixel rendering of a window: bilinear texture sample, instruments as shaded
//! capsules (evaluated only in tiles they touch), light fall-off and sensor noise.
//!
//! Every pixel's value is a function of its absolute coordinates and the frame only:
//! the tile partition decides which capsules are *tested*, never the result, because a
//! capsule outside a tile's list provably covers none of its pixels and a capsule with
//! zero coverage is skipped exactly. So any window gives the same bytes as the full frame.

use crate::rng::pixel_noise;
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
    pub(crate) fn capsule(&mut self, obj: u16, a: [f32; 2], b: [f32; 2], r0: f32, r1: f32, soft: f32) {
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
            bbox: [a[0].min(b[0]) - m, a[1].min(b[1]) - m, a[0].max(b[0]) + m, a[1].max(b[1]) + m],
        });
    }
}

/// Per-frame constants of the pixel function.
pub(crate) struct View<'a> {
    pub tex: &'a Texture,
    /// Texture coordinate `u = x * scale + bx`, `v = y * scale + by`.
    pub scale: f32,
    pub bx: f32,
    pub by: f32,
    /// Light fall-off centre, `1 / half-diagonal²`, strength, gain.
    pub light_c: [f32; 2],
    pub inv_r2: f32,
    pub vignette: f32,
    pub gain: f32,
    pub noise_key: u32,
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
    for ch in 0..3 {
        let col = m.albedo[ch] * k + spec;
        c[ch] = c[ch] * (1.0 - a) + col * a;
    }
}

/// Renders the window `[wx0, wx0 + ww) × [wy0, wy0 + wh)` of a `fw × fh` frame into
/// `out` (RGB8, row-major, `ww * wh * 3` bytes, already checked). Pixels outside the
/// frame are 0.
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
    out[..n].fill(0);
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
    let umax = (tex.w - 2) as f32 + 0.999;
    let vmax = (tex.h - 2) as f32 + 0.999;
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
                let v = (yf * view.scale + view.by).clamp(0.0, vmax);
                let iv = v as usize;
                let fv = v - iv as f32;
                let row0 = iv * tw;
                let row1 = row0 + tw;
                let dy = yf - view.light_c[1];
                let dy2 = dy * dy;
                let orow = (i64::from(y) - wy0) as usize * ww as usize;
                for x in tx..tx1 {
                    let xf = x as f32;
                    let u = (xf * view.scale + view.bx).clamp(0.0, umax);
                    let iu = u as usize;
                    let fu = u - iu as f32;
                    let (Some(t00), Some(t10), Some(t01), Some(t11)) = (
                        tex.data.get(row0 + iu),
                        tex.data.get(row0 + iu + 1),
                        tex.data.get(row1 + iu),
                        tex.data.get(row1 + iu + 1),
                    ) else {
                        continue;
                    };
                    let mut c = [0.0f32; 3];
                    for ch in 0..3 {
                        let top = t00[ch] + (t10[ch] - t00[ch]) * fu;
                        let bot = t01[ch] + (t11[ch] - t01[ch]) * fu;
                        c[ch] = top + (bot - top) * fv;
                    }
                    if !list.is_empty() {
                        shade_objects(&mut c, xf, yf, &list, layers);
                    }
                    let dx = xf - view.light_c[0];
                    let r2 = (dx * dx + dy2) * view.inv_r2;
                    let vig = view.gain * (1.0 - view.vignette * r2 * (0.6 + 0.4 * r2)).max(0.05);
                    let nz = pixel_noise(x, y, view.noise_key);
                    let o = (orow + (i64::from(x) - wx0) as usize) * 3;
                    for ch in 0..3 {
                        let noise = view.noise_amp * (nz[0] + 0.35 * nz[ch]);
                        let val = (c[ch] * vig * 255.0 + noise).clamp(0.0, 255.0);
                        if let Some(px) = out.get_mut(o + ch) {
                            *px = (val + 0.5) as u8;
                        }
                    }
                }
            }
            tx = tx1;
        }
        ty = ty1;
    }
}

#[inline(always)]
fn shade_objects(c: &mut [f32; 3], xf: f32, yf: f32, list: &[u16], layers: &Layers) {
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
        best.n = if r > 0.0 { (s / r).clamp(-1.0, 1.0) } else { 0.0 };
        best.ln = cap.ln;
        best.hn = cap.hn;
    }
    if best.cov > 0.0 {
        composite(c, &best, &layers.mats);
    }
}
