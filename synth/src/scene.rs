//! The instruments of one frame as shaded capsules: instrument shadows, stitch holes, old
//! and current thread, needle (only its part above the tissue), the grasper and the
//! needle driver (jaws and shaft each).

use crate::clip::Clip;
use crate::math::{V3, lerp3};
use crate::raster::{Layers, Material};

const NEEDLE_SEGMENTS: u32 = 40;
const THREAD_SEGMENTS: u32 = 24;

const SHADOW: Material = Material {
    albedo: [0.38, 0.0, 0.0],
    ambient: 0.0,
    diffuse: 0.0,
    spec: 0.0,
    spec_thr: 0.5,
    shadow: true,
};
const HOLE: Material = Material {
    albedo: [0.22, 0.03, 0.04],
    ambient: 1.0,
    diffuse: 0.0,
    spec: 0.0,
    spec_thr: 0.5,
    shadow: false,
};
const SLIT: Material = Material {
    albedo: [0.05, 0.05, 0.06],
    ambient: 1.0,
    diffuse: 0.0,
    spec: 0.0,
    spec_thr: 0.5,
    shadow: false,
};
const NEEDLE: Material = Material {
    albedo: [0.74, 0.75, 0.79],
    ambient: 0.28,
    diffuse: 0.75,
    spec: 1.1,
    spec_thr: 0.86,
    shadow: false,
};
const JAW: Material = Material {
    albedo: [0.46, 0.47, 0.5],
    ambient: 0.3,
    diffuse: 0.7,
    spec: 0.8,
    spec_thr: 0.85,
    shadow: false,
};
const GRASPER_JAW: Material = Material {
    albedo: [0.6, 0.58, 0.52],
    ambient: 0.3,
    diffuse: 0.7,
    spec: 0.9,
    spec_thr: 0.85,
    shadow: false,
};
const SHAFT: Material = Material {
    albedo: [0.11, 0.115, 0.125],
    ambient: 0.55,
    diffuse: 0.8,
    spec: 0.55,
    spec_thr: 0.9,
    shadow: false,
};

fn thread_material(c: [f32; 3]) -> Material {
    Material {
        albedo: c,
        ambient: 0.35,
        diffuse: 0.75,
        spec: 0.25,
        spec_thr: 0.8,
        shadow: false,
    }
}

fn f32x2(p: [f64; 2]) -> [f32; 2] {
    [p[0] as f32, p[1] as f32]
}

impl Clip {
    /// Builds the capsules of frame `frame` (screen pixels).
    pub(crate) fn layers(&self, frame: u32) -> Layers {
        let t = f64::from(frame);
        let z = self.cam.zoom;
        let zf = z as f32;
        let proj = |p: V3| f32x2(self.cam.project(p, t));
        let ground = |g: [f64; 2]| [g[0], g[1], 0.0];
        let (delta, theta) = self.motion.pose(t, &self.needle);
        let nd = &self.needle;
        let dr = &self.driver;
        let mut l = Layers::default();

        // driver geometry: it holds the needle until the pull, then lets go and backs off
        // along its shaft while the grasper pulls
        let (grip, back_off) = if t > self.motion.t_pull0 {
            let (d, th) = self.motion.pose(self.motion.t_pull0, nd);
            let p = nd.point(d, th - nd.grip * nd.arc);
            (p, 0.06 * self.unit * self.pull_progress(t))
        } else {
            (nd.point(delta, theta - nd.grip * nd.arc), 0.0)
        };
        let grip = self.along(grip, back_off);
        let jaw_tip = self.back(grip, dr.tip_ext);
        let joint = self.along(grip, dr.jaw_len);
        let ring = self.along(grip, dr.jaw_len + 0.02 * self.unit);
        let reach = 2.5 * f64::from(self.width + self.height) / z;
        let far = self.along(grip, reach);
        let soft_big = (0.03 * self.unit * z) as f32;

        // shadow of the driver on the tissue
        let o = l.object(SHADOW);
        l.capsule(
            o,
            proj(self.shadow_of(jaw_tip)),
            proj(self.shadow_of(joint)),
            (dr.jaw_r0 * z) as f32,
            (dr.jaw_r1 * z) as f32,
            soft_big * 0.6,
        );
        let shadow_end = self.along(grip, 0.45 * self.unit);
        l.capsule(
            o,
            proj(self.shadow_of(joint)),
            proj(self.shadow_of(shadow_end)),
            (dr.shaft_r * z) as f32,
            (dr.shaft_r * z * 1.4) as f32,
            soft_big,
        );
        // and of the grasper
        let gr = &self.grasper;
        let (g_tip, g_open) = gr.at(t, nd.point(delta, theta));
        let g_joint = gr.along(g_tip, gr.jaw_len);
        let g_ring = gr.along(g_tip, gr.jaw_len + 0.015 * self.unit);
        let g_far = gr.along(g_tip, reach);
        l.capsule(
            o,
            proj(self.shadow_of(g_tip)),
            proj(self.shadow_of(g_joint)),
            (gr.jaw_r0 * z) as f32,
            (gr.jaw_r1 * 1.6 * z) as f32,
            soft_big * 0.6,
        );
        l.capsule(
            o,
            proj(self.shadow_of(g_joint)),
            proj(self.shadow_of(gr.along(g_tip, 0.4 * self.unit))),
            (gr.shaft_r * z) as f32,
            (gr.shaft_r * z * 1.4) as f32,
            soft_big,
        );

        // holes: earlier stitches, and the current bite once pierced
        let hole_r = 1.6 * zf;
        let o = l.object(HOLE);
        for s in &self.stitches {
            for p in [s.entry, s.exit] {
                let q = proj(ground(p));
                l.capsule(o, q, q, hole_r, hole_r, 1.5);
            }
        }
        if t >= self.motion.t_entry {
            let q = proj(ground(self.entry));
            l.capsule(o, q, q, hole_r * 1.3, hole_r * 1.3, 1.5);
        }
        if t >= self.t_exit {
            let q = proj(ground(self.exit));
            l.capsule(o, q, q, hole_r * 1.3, hole_r * 1.3, 1.5);
        }

        // threads of the earlier stitches: over the wound from each exit to the next entry,
        // and the knot of the first stitch
        let thread = thread_material(self.style.thread_color);
        let thread_r = (1.5 * z).max(0.8) as f32;
        let o = l.object(thread);
        for pair in self.stitches.windows(2) {
            let (near, older) = (&pair[0], &pair[1]);
            let a = ground(older.exit);
            let b = ground(near.entry);
            let mid = lerp3(a, b, 0.5);
            let bend = [
                mid[0] + 0.04 * (b[1] - a[1]),
                mid[1] - 0.04 * (b[0] - a[0]),
                0.0,
            ];
            self.bezier(&mut l, o, a, bend, b, 4, thread_r, t);
        }
        if let Some(first) = self.stitches.last() {
            let k = first.exit;
            let r = 2.6 * zf;
            let q = proj(ground(k));
            let e = 3.0 * z;
            l.capsule(
                o,
                q,
                [q[0] + e as f32, q[1] - e as f32 * 0.5],
                r,
                r * 0.8,
                1.0,
            );
            let t1 = [k[0] + 14.0, k[1] + 10.0, 0.0];
            let t2 = [k[0] + 16.0, k[1] - 4.0, 0.0];
            l.capsule(o, q, proj(t1), thread_r, thread_r, 1.0);
            l.capsule(o, q, proj(t2), thread_r, thread_r, 1.0);
        }

        // the current thread: from the previous stitch to the needle's tail (or into the
        // entry hole once the tail has gone under)
        let tail = nd.point(delta, theta - nd.arc);
        let start = if tail[2] >= 0.0 {
            tail
        } else {
            ground(self.entry)
        };
        let end = ground(self.anchor);
        let slack = 1.0 - 0.8 * self.pull_progress(t);
        let mid = lerp3(start, end, 0.5);
        let dx = end[0] - start[0];
        let dy = end[1] - start[1];
        let ctrl = [
            mid[0] - 0.25 * slack * dy,
            mid[1] + 0.25 * slack * dx,
            0.35 * start[2],
        ];
        self.bezier(&mut l, o, start, ctrl, end, THREAD_SEGMENTS, thread_r, t);

        // the needle: its arc above the tissue, tapering to the tip
        let o = l.object(NEEDLE);
        let wire = (nd.wire * z) as f32;
        let mut prev = nd.point(delta, theta - nd.arc);
        let mut prev_r = wire;
        for i in 1..=NEEDLE_SEGMENTS {
            let u = f64::from(i) / f64::from(NEEDLE_SEGMENTS);
            let p = nd.point(delta, theta - nd.arc + nd.arc * u);
            let taper = ((1.0 - u) / 0.2).clamp(0.2, 1.0) as f32;
            let r = wire * taper;
            let (h0, h1) = (prev[2], p[2]);
            if h0 >= 0.0 && h1 >= 0.0 {
                l.capsule(o, proj(prev), proj(p), prev_r, r, 1.0);
            } else if h0 >= 0.0 || h1 >= 0.0 {
                let s = h0 / (h0 - h1);
                let cut = lerp3(prev, p, s);
                let rc = prev_r + (r - prev_r) * s as f32;
                if h0 >= 0.0 {
                    l.capsule(o, proj(prev), proj(cut), prev_r, rc, 1.0);
                } else {
                    l.capsule(o, proj(cut), proj(p), rc, r, 1.0);
                }
            }
            prev = p;
            prev_r = r;
        }

        // the grasper: two jaws (open while it waits), a joint ring, the dark shaft
        let o = l.object(GRASPER_JAW);
        for (tip, joint) in gr.jaws(g_tip, g_open) {
            l.capsule(
                o,
                proj(tip),
                proj(joint),
                (gr.jaw_r0 * z) as f32,
                (gr.jaw_r1 * z) as f32,
                1.2,
            );
        }
        l.capsule(
            o,
            proj(g_joint),
            proj(g_ring),
            (gr.shaft_r * z * 1.05) as f32,
            (gr.shaft_r * z * 1.05) as f32,
            1.2,
        );
        let o = l.object(SHAFT);
        l.capsule(
            o,
            proj(g_ring),
            proj(g_far),
            (gr.shaft_r * z) as f32,
            (gr.shaft_r * z * 1.6) as f32,
            1.5,
        );

        // the driver: jaws with their slit, a bright joint ring, the dark shaft
        let o = l.object(JAW);
        l.capsule(
            o,
            proj(jaw_tip),
            proj(joint),
            (dr.jaw_r0 * z) as f32,
            (dr.jaw_r1 * z) as f32,
            1.2,
        );
        let o = l.object(SLIT);
        l.capsule(
            o,
            proj(jaw_tip),
            proj(joint),
            0.55 * zf.max(1.0),
            0.7 * zf.max(1.0),
            1.0,
        );
        let o = l.object(JAW);
        l.capsule(
            o,
            proj(joint),
            proj(ring),
            (dr.shaft_r * z * 1.05) as f32,
            (dr.shaft_r * z * 1.08) as f32,
            1.2,
        );
        let o = l.object(SHAFT);
        l.capsule(
            o,
            proj(ring),
            proj(far),
            (dr.shaft_r * z) as f32,
            (dr.shaft_r * z * 1.6) as f32,
            1.5,
        );
        l
    }

    /// Progress of the pull-through, 0 before it starts, 1 at the end.
    fn pull_progress(&self, t: f64) -> f64 {
        let m = &self.motion;
        let d = m.t_end - m.t_pull0;
        if d <= 0.0 {
            return if t >= m.t_pull0 { 1.0 } else { 0.0 };
        }
        ((t - m.t_pull0) / d).clamp(0.0, 1.0)
    }

    /// A quadratic Bézier thread from `a` over `c` to `b` (world points).
    #[allow(clippy::too_many_arguments)]
    fn bezier(&self, l: &mut Layers, o: u16, a: V3, c: V3, b: V3, n: u32, r: f32, t: f64) {
        let mut prev = f32x2(self.cam.project(a, t));
        for i in 1..=n {
            let s = f64::from(i) / f64::from(n);
            let p = lerp3(lerp3(a, c, s), lerp3(c, b, s), s);
            let q = f32x2(self.cam.project(p, t));
            l.capsule(o, prev, q, r, r, 1.0);
            prev = q;
        }
    }
}
