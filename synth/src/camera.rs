//! The camera: orthographic, with zoom and slow drift (a leaf module: a clip owns one,
//! the scene parameters read it).

use core::f64::consts::TAU;

use crate::math::V3;

/// Camera: orthographic, zoom and slow drift; heights shift points up the screen by
/// `kh` per pixel (an oblique view).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Camera {
    pub zoom: f64,
    pub base: [f64; 2],
    pub drift: [f64; 2],
    pub wobble: [f64; 2],
    pub wobble_cycles: f64,
    pub wobble_phase: f64,
    pub kh: f64,
    pub cx: f64,
    pub cy: f64,
    pub t_total: f64,
}

impl Camera {
    /// The camera's ground offset at frame time `t` relative to `base`.
    pub(crate) fn drift_at(&self, t: f64) -> [f64; 2] {
        let u = t / self.t_total;
        let w = libm::sin(TAU * self.wobble_cycles * u + self.wobble_phase);
        [
            self.drift[0] * (u - 0.5) + self.wobble[0] * w,
            self.drift[1] * (u - 0.5) + self.wobble[1] * w,
        ]
    }

    pub(crate) fn offset(&self, t: f64) -> [f64; 2] {
        let d = self.drift_at(t);
        [self.base[0] + d[0], self.base[1] + d[1]]
    }

    pub(crate) fn ground(&self, p: V3) -> [f64; 2] {
        [p[0], p[1] - self.kh * p[2]]
    }

    /// Screen position (pixels) of world point `p` at frame time `t`.
    pub(crate) fn project(&self, p: V3, t: f64) -> [f64; 2] {
        let g = self.ground(p);
        let o = self.offset(t);
        [
            (g[0] - o[0]) * self.zoom + self.cx,
            (g[1] - o[1]) * self.zoom + self.cy,
        ]
    }
}
