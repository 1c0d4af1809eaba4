//! The per-clip tissue texture: noise tissue, vessels, moist highlights and the wound,
//! baked once at a modest resolution and sampled bilinearly per pixel (which is also the
//! scene's mild blur).

use crate::math::{mix32, smoothstep32};
use crate::rng::{fbm, grad_noise, value_noise};
use alloc::vec::Vec;
use libm::{fabsf, sqrtf};

/// The wound: a curved incision in a local frame `(a, b)` (along, across) centred on the
/// current stitch. Centre line `b = f(a)` with `f(0) = f'(0) = 0`. All lengths in world
/// pixels (screen pixels at zoom 1).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Wound {
    pub tau: [f64; 2],
    pub nu: [f64; 2],
    pub kappa: f64,
    pub amp: f64,
    pub omega: f64,
    pub phase: f64,
    pub a_center: f64,
    pub half_len: f64,
    pub half_width: f64,
    /// `+1` or `-1`: the side (in `a`) where earlier stitches closed the wound.
    pub closed_dir: f64,
    pub closed_from: f64,
}

impl Wound {
    pub(crate) fn f(&self, a: f64) -> f64 {
        let sp = libm::sin(self.phase);
        let cp = libm::cos(self.phase);
        self.kappa * a * a
            + self.amp * (libm::sin(self.omega * a + self.phase) - sp - self.omega * a * cp)
    }

    /// World point at `a` along the wound, offset `b` across it.
    pub(crate) fn point(&self, a: f64, b: f64) -> [f64; 2] {
        let bb = self.f(a) + b;
        [
            self.tau[0] * a + self.nu[0] * bb,
            self.tau[1] * a + self.nu[1] * bb,
        ]
    }
}

/// Tissue appearance parameters (from the patient style, plus a per-clip offset).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tissue {
    pub light: [f32; 3],
    pub dark: [f32; 3],
    pub vessel: [f32; 3],
    pub vessel_strength: f32,
    pub specular: f32,
    pub seed: u32,
    pub offset: [f32; 2],
    pub inv_unit: f32,
}

impl Tissue {
    fn color(&self, gx: f32, gy: f32) -> [f32; 3] {
        let px = gx * self.inv_unit + self.offset[0];
        let py = gy * self.inv_unit + self.offset[1];
        let s = self.seed;
        let base = fbm(px * 1.8, py * 1.8, 5, s);
        let t = smoothstep32(0.2, 0.8, base);
        let mut c = mix32(self.dark, self.light, t);
        // folds: shade a low-frequency height field by its slope toward the light
        let e = 0.004;
        let hh = fbm(px * 5.0, py * 5.0, 3, s ^ 0x50);
        let hx = fbm((px + e) * 5.0, py * 5.0, 3, s ^ 0x50) - hh;
        let hy = fbm(px * 5.0, (py + e) * 5.0, 3, s ^ 0x50) - hh;
        let slope = (-0.45 * hx - 0.89 * hy) * (1.0 / e);
        let fold = 1.0 + (0.05 * slope).clamp(-0.25, 0.25);
        // fine mucosal mottling
        let m = value_noise(px * 45.0, py * 45.0, s ^ 0x11);
        let m2 = value_noise(px * 14.0, py * 14.0, s ^ 0x12);
        let k = fold * (0.91 + 0.09 * m + 0.07 * m2);
        c = [c[0] * k, c[1] * k, c[2] * k];
        // vessel-like ridges: zero lines of domain-warped gradient noise, in patches
        let wx = fbm(px * 1.5, py * 1.5, 2, s ^ 0x21) - 0.5;
        let wy = fbm(px * 1.5 + 5.2, py * 1.5 - 1.3, 2, s ^ 0x22) - 0.5;
        let qx = px * 2.2 + wx * 2.4;
        let qy = py * 2.2 + wy * 2.4;
        let r1 = 1.0 - fabsf(grad_noise(qx, qy, s ^ 0x31));
        let r2 = 1.0 - fabsf(grad_noise(qx * 3.1 + 3.1, qy * 3.1 - 1.7, s ^ 0x32));
        let thick = 0.5 + 0.5 * fbm(px * 4.0, py * 4.0, 1, s ^ 0x33);
        let p1 = pow8(r1);
        let v1 = smoothstep32(0.75 - 0.35 * thick, 0.95, p1 * p1);
        let v2 = pow8(r2) * pow8(r2);
        let patch = smoothstep32(0.35, 0.65, fbm(px * 1.2, py * 1.2, 2, s ^ 0x60));
        let v = (v1 * (0.3 + 0.7 * patch)).max(0.45 * v2 * patch) * self.vessel_strength;
        c = mix32(c, self.vessel, v.min(1.0));
        // moist specular glints: small, clustered on wet patches and fold crests
        let g = fbm(px * 26.0, py * 26.0, 2, s ^ 0x41);
        let wet = smoothstep32(0.4, 0.7, fbm(px * 3.0, py * 3.0, 2, s ^ 0x42));
        let gl = g + 0.15 * (fold - 1.0) + 0.08 * wet;
        let halo = smoothstep32(0.8, 0.93, gl);
        let sp = (0.35 * halo + 0.65 * halo * halo * halo) * self.specular * wet;
        let sp = sp * (0.8 + 0.4 * t);
        [c[0] + sp, c[1] + 0.95 * sp, c[2] + 0.95 * sp]
    }
}

fn pow8(x: f32) -> f32 {
    let x2 = x * x;
    let x4 = x2 * x2;
    x4 * x4
}

/// Precomputed wound constants in f32 for the texel loop.
struct WoundF {
    tau: [f32; 2],
    nu: [f32; 2],
    kappa: f32,
    amp: f32,
    omega: f32,
    phase: f32,
    sp: f32,
    cp: f32,
    a_center: f32,
    inv_half_len: f32,
    half_width: f32,
    closed_dir: f32,
    closed_from: f32,
}

impl WoundF {
    fn new(w: &Wound) -> Self {
        Self {
            tau: [w.tau[0] as f32, w.tau[1] as f32],
            nu: [w.nu[0] as f32, w.nu[1] as f32],
            kappa: w.kappa as f32,
            amp: w.amp as f32,
            omega: w.omega as f32,
            phase: w.phase as f32,
            sp: libm::sin(w.phase) as f32,
            cp: libm::cos(w.phase) as f32,
            a_center: w.a_center as f32,
            inv_half_len: (1.0 / w.half_len) as f32,
            half_width: w.half_width as f32,
            closed_dir: w.closed_dir as f32,
            closed_from: w.closed_from as f32,
        }
    }

    /// Overlays the wound on tissue colour `c` at ground point `(gx, gy)`.
    fn apply(&self, gx: f32, gy: f32, c: [f32; 3], tissue: &Tissue) -> [f32; 3] {
        let a = gx * self.tau[0] + gy * self.tau[1];
        let b = gx * self.nu[0] + gy * self.nu[1];
        let q = (a - self.a_center) * self.inv_half_len;
        let taper = 1.0 - q * q;
        if taper <= 0.0 {
            return c;
        }
        let wa = self.omega * a + self.phase;
        let f =
            self.kappa * a * a + self.amp * (libm::sinf(wa) - self.sp - self.omega * a * self.cp);
        let fp = 2.0 * self.kappa * a + self.amp * self.omega * (libm::cosf(wa) - self.cp);
        let dist = (b - f) / sqrtf(1.0 + fp * fp);
        // stitched part of the wound is pulled closed
        let closed = smoothstep32(0.0, 30.0, a * self.closed_dir - self.closed_from);
        let hw = self.half_width * sqrtf(taper) * (1.0 - 0.7 * closed);
        let ad = fabsf(dist);
        let reach = 4.0 * self.half_width + 6.0;
        if ad > reach {
            return c;
        }
        let mut c = c;
        // inflamed, swollen rim
        let halo = 1.0 - smoothstep32(hw, reach, ad);
        let rim = [c[0] * 0.92, c[1] * 0.72, c[2] * 0.74];
        c = mix32(c, rim, 0.6 * halo);
        // lip lighting: the rim slopes into the cut; light from the top left of the screen
        let side = if dist < 0.0 { -1.0 } else { 1.0 };
        let slope_n = [-side * self.nu[0], -side * self.nu[1]];
        let lit = -(slope_n[0] * -0.45 + slope_n[1] * -0.89) * 0.5 + 0.0;
        let lip = smoothstep32(hw, hw + 3.0 + 0.8 * self.half_width, ad)
            * (1.0 - smoothstep32(hw + 0.8 * self.half_width, reach, ad));
        let l = 1.0 + lit * lip * 0.8;
        c = [c[0] * l, c[1] * l, c[2] * l];
        // the cut: dark, bloody interior with a lit inner wall
        let depth = 1.0 - ad / hw.max(0.5);
        let deep = [
            tissue.vessel[0] * 0.7 + 0.05,
            tissue.vessel[1] * 0.4 + 0.01,
            tissue.vessel[2] * 0.4 + 0.02,
        ];
        let wall_l = 0.75 + 0.45 * lit;
        let wall = [
            tissue.dark[0] * wall_l,
            tissue.dark[1] * 0.7 * wall_l,
            tissue.dark[2] * 0.7 * wall_l,
        ];
        let inner = mix32(wall, deep, smoothstep32(0.0, 0.7, depth));
        let cov = 1.0 - smoothstep32(hw - 1.0, hw + 1.0, ad);
        mix32(c, inner, cov)
    }
}

/// A baked texture over a rectangle of the ground plane.
#[derive(Clone, Debug)]
pub(crate) struct Texture {
    /// Ground position of texel (0, 0).
    pub x0: f64,
    /// Ground position of texel (0, 0).
    pub y0: f64,
    /// Texel size in world pixels.
    pub ts: f64,
    pub w: usize,
    pub h: usize,
    /// RGB texels in units of 1/512, 11 bits per channel, packed at bits 0, 21 and 42.
    pub data: Vec<u64>,
}

impl Texture {
    /// Bakes tissue and wound over `[x0, x0 + w ts) × [y0, y0 + h ts)`.
    pub(crate) fn bake(
        x0: f64,
        y0: f64,
        ts: f64,
        w: usize,
        h: usize,
        tissue: &Tissue,
        wound: &Wound,
    ) -> Self {
        let wf = WoundF::new(wound);
        let mut data = Vec::with_capacity(w * h);
        for j in 0..h {
            let gy = (y0 + j as f64 * ts) as f32;
            for i in 0..w {
                let gx = (x0 + i as f64 * ts) as f32;
                let c = wf.apply(gx, gy, tissue.color(gx, gy), tissue);
                let q = |v: f32| (v.clamp(0.0, 2047.0 / 512.0) * 512.0 + 0.5) as u64;
                data.push(q(c[0]) | (q(c[1]) << 21) | (q(c[2]) << 42));
            }
        }
        Self {
            x0,
            y0,
            ts,
            w,
            h,
            data,
        }
    }
}
