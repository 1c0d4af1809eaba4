//! Seeded randomness and noise: integer hashes only, so every target draws the same bits.

use crate::config::{CountInterval, Interval};

/// SplitMix64's finaliser: a bijective 64-bit mixer.
pub(crate) const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hashes a sequence of words into one key (order matters).
pub(crate) fn key(parts: &[u64]) -> u64 {
    let mut h = 0x5375_7475_7265_u64; // "Suture"
    for &p in parts {
        h = mix64(h ^ p.wrapping_add(0x9e37_79b9_7f4a_7c15));
    }
    h
}

/// SplitMix64 generator.
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.0)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi]`.
    pub(crate) fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform in the interval.
    pub(crate) fn draw(&mut self, r: Interval) -> f64 {
        self.uniform(r.min, r.max)
    }

    /// Uniform integer in the interval (inclusive).
    pub(crate) fn count(&mut self, r: CountInterval) -> u32 {
        let span = u64::from(r.max - r.min) + 1;
        r.min + (self.next_u64() % span) as u32
    }

    /// A fair coin.
    pub(crate) fn coin(&mut self, p_true: f64) -> bool {
        self.unit() < p_true
    }

    /// `+1.0` or `-1.0` with equal probability.
    pub(crate) fn sign(&mut self) -> f64 {
        if self.next_u64() & 1 == 0 { 1.0 } else { -1.0 }
    }
}

/// `floor(x)` as an integer, exact for `|x| < 2^31` (plain IEEE comparisons; saturates
/// beyond).
#[inline(always)]
fn floor_i(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i.wrapping_sub(1) } else { i }
}

/// A 32-bit hash of a lattice point.
#[inline(always)]
pub(crate) fn hash2(x: i32, y: i32, seed: u32) -> u32 {
    let mut h = seed
        ^ (x as u32).wrapping_mul(0x27d4_eb2d)
        ^ (y as u32).wrapping_mul(0x1656_67b1).rotate_left(13);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    h
}

#[inline(always)]
fn lattice(x: i32, y: i32, seed: u32) -> f32 {
    (hash2(x, y, seed) >> 8) as f32 * (1.0 / 16_777_216.0)
}

#[inline(always)]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Value noise in `[0, 1)` with quintic interpolation.
pub(crate) fn value_noise(x: f32, y: f32, seed: u32) -> f32 {
    let ix = floor_i(x);
    let iy = floor_i(y);
    let fx = ix as f32;
    let fy = iy as f32;
    let sx = fade(x - fx);
    let sy = fade(y - fy);
    let a = lattice(ix, iy, seed);
    let b = lattice(ix.wrapping_add(1), iy, seed);
    let c = lattice(ix, iy.wrapping_add(1), seed);
    let d = lattice(ix.wrapping_add(1), iy.wrapping_add(1), seed);
    let ab = a + (b - a) * sx;
    let cd = c + (d - c) * sx;
    ab + (cd - ab) * sy
}

/// Gradient (Perlin-style) noise in `[-1, 1]` with quintic interpolation.
pub(crate) fn grad_noise(x: f32, y: f32, seed: u32) -> f32 {
    const D: f32 = core::f32::consts::FRAC_1_SQRT_2;
    const G: [[f32; 2]; 8] = [
        [1.0, 0.0],
        [-1.0, 0.0],
        [0.0, 1.0],
        [0.0, -1.0],
        [D, D],
        [-D, D],
        [D, -D],
        [-D, -D],
    ];
    let ix = floor_i(x);
    let iy = floor_i(y);
    let fx = ix as f32;
    let fy = iy as f32;
    let tx = x - fx;
    let ty = y - fy;
    let dot = |cx: i32, cy: i32, dx: f32, dy: f32| {
        let g = G[(hash2(cx, cy, seed) >> 29) as usize];
        g[0] * dx + g[1] * dy
    };
    let a = dot(ix, iy, tx, ty);
    let b = dot(ix.wrapping_add(1), iy, tx - 1.0, ty);
    let c = dot(ix, iy.wrapping_add(1), tx, ty - 1.0);
    let d = dot(ix.wrapping_add(1), iy.wrapping_add(1), tx - 1.0, ty - 1.0);
    let sx = fade(tx);
    let sy = fade(ty);
    let ab = a + (b - a) * sx;
    let cd = c + (d - c) * sx;
    ((ab + (cd - ab) * sy) * core::f32::consts::SQRT_2).clamp(-1.0, 1.0)
}

/// Fractal sum of `octaves` gradient-noise layers (each rotated, double frequency, half
/// amplitude), mapped to `[0, 1]`.
pub(crate) fn fbm(x: f32, y: f32, octaves: u32, seed: u32) -> f32 {
    let (mut px, mut py) = (x, y);
    let mut amp = 1.0f32;
    let mut sum = 0.0f32;
    let mut norm = 0.0f32;
    let mut s = seed;
    for _ in 0..octaves {
        sum += amp * grad_noise(px, py, s);
        norm += amp;
        amp *= 0.5;
        let nx = 1.6 * px - 1.2 * py + 17.3;
        let ny = 1.2 * px + 1.6 * py - 7.9;
        px = nx;
        py = ny;
        s = s.wrapping_add(0x9e37_79b9);
    }
    (0.5 + 0.75 * sum / norm).clamp(0.0, 1.0)
}

/// A cheap 32-bit hash of a pixel and a per-frame key, for sensor noise.
#[inline(always)]
pub(crate) fn pixel_hash(x: u32, y: u32, frame_key: u32) -> u32 {
    let mut h = x.wrapping_mul(0x9e37_79b1) ^ y.wrapping_mul(0x85eb_ca77) ^ frame_key;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^ (h >> 13)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_reproducible_and_in_range() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..1000 {
            let u = a.unit();
            assert_eq!(u.to_bits(), b.unit().to_bits());
            assert!((0.0..1.0).contains(&u));
        }
        let mut r = Rng::new(1);
        for _ in 0..1000 {
            let c = r.count(CountInterval::new(3, 5));
            assert!((3..=5).contains(&c));
        }
    }

    #[test]
    fn noise_is_bounded() {
        for i in 0..2000 {
            let x = i as f32 * 0.37 - 300.0;
            let y = i as f32 * 0.11 + 5.0;
            let v = value_noise(x, y, 3);
            assert!((0.0..1.0).contains(&v));
            let f = fbm(x, y, 5, 9);
            assert!((0.0..=1.0).contains(&f));
            let g = grad_noise(x, y, 9);
            assert!((-1.0..=1.0).contains(&g));
        }
    }
}
