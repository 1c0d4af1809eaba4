//! One trajectory (one stitch): its precomputation, annotations and rendering.

use crate::Error;
use crate::camera::Camera;
use crate::config::SceneConfig;
use crate::grasper::Grasper;
use crate::math::{DEG, V3, add, clamp01, rot2, scale, sub};
use crate::motion::{Motion, Needle, Tremor};
use crate::params::{N_SCENE, SCENE_PARAMETERS, SceneInputs, scene_values};
use crate::patient::{Handedness, PatientStyle};
use crate::raster::{self, View};
use crate::rng::{Rng, key};
use crate::texture::{Texture, Tissue, Wound};
use alloc::vec::Vec;
use core::f64::consts::{FRAC_PI_2, TAU};

/// Degrees the needle turns past the exit point (less where the grip leaves no room).
const OVERSHOOT_DEG: f64 = 24.0;
/// Stream tag of the grasper's draws.
const TAG_GRASPER: u64 = 3;

/// The phase of the stitch a frame belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// The needle moves to the entry point.
    Approach,
    /// The tip rests on the entry point.
    EntryPause,
    /// The needle rotates about its centre through the tissue.
    Bite,
    /// The tip has come out; the needle rests while the grasper reaches for the tip.
    ExitPause,
    /// The grasper holds the tip and pulls the needle out along the grasper's axis.
    Pull,
}

/// The phase event an expert keyframe marks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// First frame of the trajectory.
    Start,
    /// Midway through the approach.
    Approach,
    /// The tip touches the entry point.
    Entry,
    /// A quarter of the way under the tissue.
    Rotation1,
    /// Half-way under the tissue.
    Rotation2,
    /// Three quarters of the way under the tissue.
    Rotation3,
    /// The tip emerges on the far side (first frame it is out).
    Exit,
    /// Midway (in time) through the pull-through.
    Pull,
    /// Last frame of the trajectory.
    End,
}

impl Event {
    /// The nine events in order.
    pub const ALL: [Event; 9] = [
        Event::Start,
        Event::Approach,
        Event::Entry,
        Event::Rotation1,
        Event::Rotation2,
        Event::Rotation3,
        Event::Exit,
        Event::Pull,
        Event::End,
    ];
}

/// An expert-style annotation: the tip clicked on a phase-event frame, with a little
/// annotation noise, on an integer pixel (as an annotator clicks).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keyframe {
    /// Frame index within the trajectory.
    pub frame: u32,
    /// The phase event it marks.
    pub event: Event,
    /// Annotated x in pixels: an integer inside the frame.
    pub x: f64,
    /// Annotated y in pixels: an integer inside the frame.
    pub y: f64,
}

/// The needle driver's geometry (world pixels).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Driver {
    pub dir: V3,
    pub jaw_len: f64,
    pub tip_ext: f64,
    pub jaw_r0: f64,
    pub jaw_r1: f64,
    pub shaft_r: f64,
    /// Ground displacement of a shadow per unit of height.
    pub shadow: [f64; 2],
}

/// An earlier stitch: entry and exit holes on the ground.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Stitch {
    pub entry: [f64; 2],
    pub exit: [f64; 2],
}

/// One trajectory: a single stitch of a running suture, rendered on demand.
///
/// Building a clip ([`crate::Generator::clip`]) bakes its tissue texture and motion;
/// every frame and every crop window is then a pure function of the clip and the frame,
/// with identical bytes on every target.
#[derive(Clone, Debug)]
pub struct Clip {
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) n_frames: u32,
    pub(crate) style: PatientStyle,
    pub(crate) cam: Camera,
    pub(crate) needle: Needle,
    pub(crate) motion: Motion,
    pub(crate) driver: Driver,
    pub(crate) t_exit: f64,
    pub(crate) entry: [f64; 2],
    pub(crate) exit: [f64; 2],
    pub(crate) stitches: Vec<Stitch>,
    pub(crate) anchor: [f64; 2],
    pub(crate) unit: f64,
    pub(crate) grasper: Grasper,
    pub(crate) scene: [f64; N_SCENE],
    texture: Texture,
    tips: Vec<[f64; 2]>,
    visible: Vec<bool>,
    keyframes: [Keyframe; 9],
    light_c: [f32; 2],
    vignette: f32,
    gain: f32,
    noise_key: u32,
}

impl Clip {
    pub(crate) fn build(cfg: &SceneConfig, style: PatientStyle, clip_key: u64) -> Clip {
        let mut rng = Rng::new(clip_key);
        let (w, h) = (cfg.width, cfg.height);
        let unit = f64::from(w.min(h));
        let span = f64::from(cfg.frames.max - cfg.frames.min);
        let mix = clamp01(0.5 * style.slowness + 0.5 * rng.unit());
        let n_frames = cfg.frames.min + libm::round(mix * span) as u32;
        let t_total = f64::from(n_frames - 1);

        // --- the wound, in a frame centred on the current stitch -----------------------
        let psi = rng.uniform(-25.0, 25.0) * DEG;
        let tau = [libm::cos(psi), libm::sin(psi)];
        let mirror = if style.bite_mirrored { -1.0 } else { 1.0 };
        let nu = [-tau[1] * mirror, tau[0] * mirror];
        let prev_dir = rng.sign();
        let spacing = rng.draw(cfg.stitch_spacing) * unit;
        let wound = Wound {
            tau,
            nu,
            kappa: rng.uniform(-0.5, 0.5) / unit,
            amp: rng.uniform(0.0, 0.015) * unit,
            omega: TAU / (rng.uniform(0.25, 0.5) * unit),
            phase: rng.uniform(0.0, TAU),
            a_center: prev_dir * rng.uniform(0.1, 0.3) * unit,
            half_len: rng.uniform(0.65, 0.95) * unit,
            half_width: style.wound_width_px * rng.uniform(0.85, 1.15),
            closed_dir: prev_dir,
            closed_from: 0.5 * spacing,
        };

        // --- the needle at its entry pose ------------------------------------------------
        let radius = style.needle_radius_px * rng.uniform(0.95, 1.05);
        let arc = style.needle_arc.radians();
        let phi = style.bite_depth * arc;
        let tilt = (style.needle_tilt_deg + rng.uniform(-5.0, 5.0)).clamp(5.0, 80.0) * DEG;
        let tilt_side = rng.sign();
        let e1 = [nu[0], nu[1], 0.0];
        let st = libm::sin(tilt) * tilt_side;
        let e2 = [st * tau[0], st * tau[1], libm::cos(tilt)];
        let centre_dist = radius * libm::cos(0.5 * phi);
        let grip = style.grip_position.max((phi + 14.0 * DEG) / arc).min(0.92);
        let needle = Needle {
            c: scale(e2, centre_dist),
            e1,
            e2,
            radius,
            arc,
            theta_entry: -FRAC_PI_2 - 0.5 * phi,
            theta_exit: -FRAC_PI_2 + 0.5 * phi,
            grip,
            wire: (0.035 * radius).max(1.3),
        };
        // the needle turns on past the exit into the grasper's open jaws
        let overshoot = OVERSHOOT_DEG.min((grip * arc - phi) / DEG - 6.0).max(2.0) * DEG;
        let theta_end = needle.theta_exit + overshoot;

        // --- the driver --------------------------------------------------------------------
        let side = match style.handedness {
            Handedness::Right => 1.0,
            Handedness::Left => -1.0,
        };
        let d2 = rot2(
            [tau[0] * side, tau[1] * side],
            style.driver_yaw_deg * DEG * side,
        );
        let elev = style.driver_elevation_deg * DEG;
        let driver = Driver {
            dir: [
                d2[0] * libm::cos(elev),
                d2[1] * libm::cos(elev),
                libm::sin(elev),
            ],
            jaw_len: 0.075 * unit,
            tip_ext: 0.012 * unit + needle.wire,
            jaw_r0: 0.008 * unit,
            jaw_r1: 0.013 * unit,
            shaft_r: 0.021 * unit,
            shadow: rot2([0.1, 0.14], rng.uniform(-0.6, 0.6)),
        };

        // --- the motion ---------------------------------------------------------------------
        let zoom0 = rng.draw(cfg.zoom);
        let share_a = rng.uniform(0.22, 0.32);
        let share_r = rng.uniform(0.3, 0.4);
        let p1 = (style.pause_fraction * rng.uniform(0.5, 1.5)).min(0.1);
        let p2 = (style.pause_fraction * rng.uniform(0.5, 1.5)).min(0.1);
        let approach_dir = rot2([-nu[0], -nu[1]], rng.uniform(-70.0, 70.0) * DEG);
        let dist = rng.draw(cfg.approach_distance) * unit;
        let lift = radius * rng.uniform(0.4, 0.8);
        let delta0 = [approach_dir[0] * dist, approach_dir[1] * dist, lift];
        let bow = rng.uniform(-0.3, 0.3) * dist;
        let ctrl = [
            0.5 * delta0[0] - approach_dir[1] * bow,
            0.5 * delta0[1] + approach_dir[0] * bow,
            0.8 * lift,
        ];
        // the grasper: its own random stream, so it is independent of everything above
        let mut grng = Rng::new(key(&[clip_key, TAG_GRASPER]));
        let axis = rot2(nu, grng.uniform(-80.0, 80.0) * DEG);
        let g_elev = grng.uniform(25.0, 45.0) * DEG;
        let pull_dist = rng.draw(cfg.pull_distance) * unit;
        let pull = [
            axis[0] * pull_dist,
            axis[1] * pull_dist,
            radius * rng.uniform(0.3, 0.6),
        ];
        let sv = style.speed_variation.min(0.95);
        let warp = [
            rng.uniform(-sv, sv),
            rng.uniform(-sv, sv),
            rng.uniform(-sv, sv),
        ];
        let f1 = style.tremor_hz * rng.uniform(0.85, 1.15) / cfg.fps;
        let f2 = f1 * rng.uniform(1.3, 1.7);
        let amp_px = style.tremor_px / zoom0;
        let mut phase = [[0.0; 2]; 3];
        for p in phase.iter_mut() {
            *p = [rng.uniform(0.0, TAU), rng.uniform(0.0, TAU)];
        }
        let t_entry = share_a * t_total;
        let t_rot0 = t_entry + p1 * t_total;
        let t_rot1 = t_rot0 + share_r * t_total;
        let t_pull0 = t_rot1 + p2 * t_total;
        let motion = Motion {
            t_entry,
            t_rot0,
            t_rot1,
            t_pull0,
            t_end: t_total,
            delta0,
            ctrl,
            gamma0: rng.draw(cfg.approach_rotation_deg) * DEG,
            theta_end,
            beta: rng.draw(cfg.pull_rotation_deg) * DEG,
            pull,
            tip0: needle.point([0.0; 3], theta_end),
            warp,
            tremor: Tremor {
                amp: [amp_px, amp_px, 0.5 * amp_px / radius],
                freq: [f1, f2],
                phase,
            },
        };
        let t_exit = motion.rotation_time(&needle, needle.theta_exit);

        // --- earlier stitches of the running suture ----------------------------------------
        let b_e = radius * libm::sin(0.5 * phi);
        let entry = wound.point(0.0, -b_e);
        let exit = wound.point(0.0, b_e);
        let n_prev = rng.count(cfg.previous_stitches);
        let mut stitches = Vec::with_capacity(n_prev as usize);
        for k in 1..=n_prev {
            let a = prev_dir * spacing * (f64::from(k) + rng.uniform(-0.08, 0.08));
            let b = b_e * rng.uniform(0.85, 1.1);
            stitches.push(Stitch {
                entry: wound.point(a, -b),
                exit: wound.point(a, b),
            });
        }
        let anchor = match stitches.first() {
            Some(s) => s.exit,
            None => wound.point(prev_dir * 0.7 * unit, b_e),
        };

        // --- the grasper: beside the entry, then waiting at the exit, then pulling ----------
        let lateral = grng.sign() * grng.uniform(0.02, 0.035) * unit;
        let inward = grng.uniform(0.05, 0.2) * b_e;
        let wait_off = grng.uniform(0.01, 0.02) * unit;
        let bite = motion.t_rot1 - motion.t_rot0;
        let t_move1 = motion.t_rot0 + 0.45 * bite;
        let grasper = Grasper {
            axis,
            dir: [
                axis[0] * libm::cos(g_elev),
                axis[1] * libm::cos(g_elev),
                libm::sin(g_elev),
            ],
            steady: [
                entry[0] + tau[0] * lateral + nu[0] * inward,
                entry[1] + tau[1] * lateral + nu[1] * inward,
                0.0,
            ],
            wait: [
                exit[0] + axis[0] * wait_off,
                exit[1] + axis[1] * wait_off,
                0.012 * unit,
            ],
            t_move0: motion.t_rot0,
            t_move1,
            t_reach: t_exit.max(t_move1),
            t_pull: motion.t_pull0,
            grasp: motion.tip0,
            hop: 0.03 * unit,
            jaw_len: 0.05 * unit,
            jaw_r0: 0.004 * unit,
            jaw_r1: 0.007 * unit,
            shaft_r: 0.016 * unit,
        };

        // --- camera: keep the whole tip path in view ---------------------------------------
        let mut cam = Camera {
            zoom: zoom0,
            base: [0.0; 2],
            drift: [0.0; 2],
            wobble: [0.0; 2],
            wobble_cycles: rng.uniform(0.3, 1.0),
            wobble_phase: rng.uniform(0.0, TAU),
            kh: 0.7,
            cx: 0.5 * f64::from(w - 1),
            cy: 0.5 * f64::from(h - 1),
            t_total,
        };
        let drift_px = rng.draw(cfg.drift_px);
        let drift_dir = rng.uniform(0.0, TAU);
        let wobble_dir = rng.uniform(0.0, TAU);
        let set_drift = |cam: &mut Camera| {
            let d = drift_px / cam.zoom;
            cam.drift = [d * libm::cos(drift_dir), d * libm::sin(drift_dir)];
            cam.wobble = [
                0.3 * d * libm::cos(wobble_dir),
                0.3 * d * libm::sin(wobble_dir),
            ];
        };
        set_drift(&mut cam);
        let mut ground_tips = Vec::with_capacity(n_frames as usize);
        let mut tip_height = Vec::with_capacity(n_frames as usize);
        for f in 0..n_frames {
            let t = f64::from(f);
            let (delta, theta) = motion.pose(t, &needle);
            let p = needle.point(delta, theta);
            ground_tips.push(cam.ground(p));
            tip_height.push(p[2]);
        }
        let margin = 0.07 * unit;
        let fit = |cam: &Camera| {
            let mut lo = [f64::INFINITY; 2];
            let mut hi = [f64::NEG_INFINITY; 2];
            for (f, g) in ground_tips.iter().enumerate() {
                let d = cam.drift_at(f as f64);
                for k in 0..2 {
                    lo[k] = lo[k].min(g[k] - d[k]);
                    hi[k] = hi[k].max(g[k] - d[k]);
                }
            }
            (lo, hi)
        };
        let (lo, hi) = fit(&cam);
        let avail = [
            f64::from(w - 1) - 2.0 * margin,
            f64::from(h - 1) - 2.0 * margin,
        ];
        for k in 0..2 {
            let ext = hi[k] - lo[k];
            if ext * cam.zoom > avail[k] && ext > 0.0 {
                cam.zoom = avail[k] / ext;
            }
        }
        set_drift(&mut cam);
        let (lo, hi) = fit(&cam);
        let centre = [cam.cx, cam.cy];
        let full = [f64::from(w - 1), f64::from(h - 1)];
        for k in 0..2 {
            let b_min = hi[k] - (full[k] - margin - centre[k]) / cam.zoom;
            let b_max = lo[k] - (margin - centre[k]) / cam.zoom;
            let want = 0.5 * (0.5 * (lo[k] + hi[k]) + entry[k])
                + rng.uniform(-0.08, 0.08) * unit / cam.zoom;
            cam.base[k] = if b_min <= b_max {
                want.clamp(b_min, b_max)
            } else {
                0.5 * (b_min + b_max)
            };
        }

        // --- true tips and visibility ----------------------------------------------------
        let mut tips = Vec::with_capacity(n_frames as usize);
        let mut visible = Vec::with_capacity(n_frames as usize);
        for (f, g) in ground_tips.iter().enumerate() {
            let o = cam.offset(f as f64);
            let s = [
                (g[0] - o[0]) * cam.zoom + cam.cx,
                (g[1] - o[1]) * cam.zoom + cam.cy,
            ];
            let inside = s[0] >= 0.0 && s[1] >= 0.0 && s[0] <= full[0] && s[1] <= full[1];
            tips.push(s);
            visible.push(inside && tip_height[f] >= 0.0);
        }

        // --- tissue texture over everything the camera sees ------------------------------
        let ts = cfg.texel_px / cam.zoom;
        let mut olo = [f64::INFINITY; 2];
        let mut ohi = [f64::NEG_INFINITY; 2];
        for f in 0..n_frames {
            let o = cam.offset(f64::from(f));
            for k in 0..2 {
                olo[k] = olo[k].min(o[k]);
                ohi[k] = ohi[k].max(o[k]);
            }
        }
        let x0 = olo[0] - cam.cx / cam.zoom - 2.0 * ts;
        let y0 = olo[1] - cam.cy / cam.zoom - 2.0 * ts;
        let x1 = ohi[0] + (full[0] - cam.cx) / cam.zoom + 2.0 * ts;
        let y1 = ohi[1] + (full[1] - cam.cy) / cam.zoom + 2.0 * ts;
        let tw = (libm::ceil((x1 - x0) / ts) as usize + 2).max(4);
        let th = (libm::ceil((y1 - y0) / ts) as usize + 2).max(4);
        let tissue = Tissue {
            light: style.tissue_light,
            dark: style.tissue_dark,
            vessel: style.vessel_color,
            vessel_strength: style.vessel_strength,
            specular: style.specular,
            seed: style.tissue_seed,
            offset: [
                rng.uniform(-40.0, 40.0) as f32,
                rng.uniform(-40.0, 40.0) as f32,
            ],
            inv_unit: (1.0 / unit) as f32,
        };
        let texture = Texture::bake(x0, y0, ts, tw, th, &tissue, &wound);

        // --- expert keyframes ---------------------------------------------------------------
        let phi_span = needle.theta_exit - needle.theta_entry;
        let times = [
            0.0,
            0.5 * t_entry,
            t_entry,
            motion.rotation_time(&needle, needle.theta_entry + 0.25 * phi_span),
            motion.rotation_time(&needle, needle.theta_entry + 0.5 * phi_span),
            motion.rotation_time(&needle, needle.theta_entry + 0.75 * phi_span),
            libm::ceil(t_exit),
            t_pull0 + 0.5 * (t_total - t_pull0),
            t_total,
        ];
        let mut frames = [0u32; 9];
        for (f, t) in frames.iter_mut().zip(times) {
            *f = (libm::round(t).max(0.0) as u32).min(n_frames - 1);
        }
        frames[0] = 0;
        frames[8] = n_frames - 1;
        for i in 1..9 {
            frames[i] = frames[i].max(frames[i - 1] + 1);
        }
        for i in (1..8).rev() {
            frames[i] = frames[i].min(frames[i + 1] - 1);
        }
        let noise = cfg.annotation_noise_px;
        let mut keyframes = [Keyframe {
            frame: 0,
            event: Event::Start,
            x: 0.0,
            y: 0.0,
        }; 9];
        for (i, k) in keyframes.iter_mut().enumerate() {
            let f = frames[i];
            let tip = tips.get(f as usize).copied().unwrap_or([0.0; 2]);
            let r = rng.draw(noise);
            let a = rng.uniform(0.0, TAU);
            // an annotator clicks a pixel: integer coordinates (half away from zero)
            *k = Keyframe {
                frame: f,
                event: Event::ALL[i],
                x: libm::round(tip[0] + r * libm::cos(a)).clamp(0.0, full[0]),
                y: libm::round(tip[1] + r * libm::sin(a)).clamp(0.0, full[1]),
            };
        }

        let scene = scene_values(&SceneInputs {
            cam: &cam,
            needle: &needle,
            motion: &motion,
            grasper: &grasper,
            entry,
            exit,
            t_exit,
            tilt: tilt * tilt_side,
            phi,
        });

        let lc = [
            cam.cx + rng.uniform(-0.06, 0.06) * f64::from(w),
            cam.cy + rng.uniform(-0.06, 0.06) * f64::from(h),
        ];
        Clip {
            width: w,
            height: h,
            n_frames,
            style,
            cam,
            needle,
            motion,
            driver,
            t_exit,
            entry,
            exit,
            stitches,
            anchor,
            unit,
            grasper,
            scene,
            texture,
            tips,
            visible,
            keyframes,
            light_c: [lc[0] as f32, lc[1] as f32],
            vignette: style.vignette,
            gain: rng.uniform(0.98, 1.1) as f32,
            noise_key: (clip_key >> 32) as u32,
        }
    }

    /// Frame size `[width, height]` in pixels.
    pub fn frame_size(&self) -> [u32; 2] {
        [self.width, self.height]
    }

    /// Number of frames.
    pub fn n_frames(&self) -> u32 {
        self.n_frames
    }

    /// The patient style this clip was drawn with.
    pub fn style(&self) -> &PatientStyle {
        &self.style
    }

    /// The rendered needle tip at `frame` (pixels, x right, y down); `None` past the end.
    /// While the tip is under tissue this is where it is, though it is not drawn.
    pub fn tip(&self, frame: u32) -> Option<[f64; 2]> {
        self.tips.get(frame as usize).copied()
    }

    /// Whether the tip is drawn at `frame` (above the tissue and inside the frame);
    /// `None` past the end.
    pub fn tip_visible(&self, frame: u32) -> Option<bool> {
        self.visible.get(frame as usize).copied()
    }

    /// The nine expert keyframes, at the phase events in [`Event::ALL`] order, with
    /// strictly increasing frames from 0 to `n_frames - 1`, inside the frame.
    pub fn keyframes(&self) -> [Keyframe; 9] {
        self.keyframes
    }

    /// The phase `frame` belongs to; `None` past the end.
    pub fn phase(&self, frame: u32) -> Option<Phase> {
        if frame >= self.n_frames {
            return None;
        }
        let t = f64::from(frame);
        let m = &self.motion;
        Some(if t < m.t_entry {
            Phase::Approach
        } else if t < m.t_rot0 {
            Phase::EntryPause
        } else if t < m.t_rot1 {
            Phase::Bite
        } else if t < m.t_pull0 {
            Phase::ExitPause
        } else {
            Phase::Pull
        })
    }

    /// Renders frame `frame` as RGB8, row-major, `width * height * 3` bytes into the start
    /// of `out`.
    pub fn render(&self, frame: u32, out: &mut [u8]) -> Result<(), Error> {
        self.render_window(frame, 0, 0, self.width, self.height, out)
    }

    /// Renders the window of `w × h` pixels whose top-left pixel is `(x0, y0)` in frame
    /// coordinates, as RGB8, row-major, `w * h * 3` bytes into the start of `out`. The
    /// window may extend past the frame: those pixels are 0. The bytes of every pixel
    /// equal those of [`Clip::render`], and only the window's pixels are computed.
    ///
    /// ```
    /// use sutureformer_synth::{Generator, SceneConfig};
    /// let cfg = SceneConfig { width: 200, height: 150, ..SceneConfig::default() };
    /// let clip = Generator::new(cfg, 1).unwrap().clip(0, 0);
    /// let [x, y] = clip.tip(10).unwrap();
    /// let (x, y) = (x.round() as i64, y.round() as i64);
    /// let mut crop = vec![0u8; 128 * 128 * 3];
    /// clip.render_window(10, x - 64, y - 64, 128, 128, &mut crop).unwrap();
    /// ```
    pub fn render_window(
        &self,
        frame: u32,
        x0: i64,
        y0: i64,
        w: u32,
        h: u32,
        out: &mut [u8],
    ) -> Result<(), Error> {
        if frame >= self.n_frames {
            return Err(Error::FrameIndex {
                frame,
                n_frames: self.n_frames,
            });
        }
        let needed = (w as usize)
            .checked_mul(h as usize)
            .and_then(|n| n.checked_mul(3))
            .ok_or(Error::WindowTooLarge {
                width: w,
                height: h,
            })?;
        if out.len() < needed {
            return Err(Error::BufferTooSmall {
                needed,
                got: out.len(),
            });
        }
        // windows far outside any frame: clamp the origin so the arithmetic stays exact
        let lim = 1i64 << 40;
        let (x0, y0) = (x0.clamp(-lim, lim), y0.clamp(-lim, lim));
        let layers = self.layers(frame);
        let t = f64::from(frame);
        let o = self.cam.offset(t);
        let tex = &self.texture;
        let scale = 1.0 / (self.cam.zoom * tex.ts);
        let fixed = |v: f64| libm::round(v * 65536.0) as i64;
        let (fw, fh) = (f64::from(self.width), f64::from(self.height));
        let view = View {
            tex,
            scale: fixed(scale),
            bx: fixed((o[0] - tex.x0) / tex.ts - self.cam.cx * scale),
            by: fixed((o[1] - tex.y0) / tex.ts - self.cam.cy * scale),
            light_c: self.light_c,
            inv_hw: [(2.0 / fw) as f32, (2.0 / fh) as f32],
            vignette: 0.6 * self.vignette,
            gain: self.gain,
            noise_key: self.noise_key ^ frame.wrapping_mul(0x9e37_79b9),
            noise_amp: self.style.sensor_noise,
        };
        raster::render(&view, &layers, self.width, self.height, x0, y0, w, h, out);
        Ok(())
    }

    pub(crate) fn shadow_of(&self, p: V3) -> V3 {
        [
            p[0] + self.driver.shadow[0] * p[2],
            p[1] + self.driver.shadow[1] * p[2],
            0.0,
        ]
    }

    pub(crate) fn along(&self, p: V3, d: f64) -> V3 {
        add(p, scale(self.driver.dir, d))
    }

    pub(crate) fn back(&self, p: V3, d: f64) -> V3 {
        sub(p, scale(self.driver.dir, d))
    }
}

impl Clip {
    /// The scene parameters that shape this clip's future, named by
    /// [`SCENE_PARAMETERS`](crate::SCENE_PARAMETERS) (same order); all finite, and a pure function of the
    /// generator, patient and trajectory like everything else.
    pub fn scene_parameters(&self) -> [(&'static str, f64); N_SCENE] {
        let mut out = [("", 0.0); N_SCENE];
        for (o, (name, v)) in out
            .iter_mut()
            .zip(SCENE_PARAMETERS.iter().zip(self.scene.iter()))
        {
            *o = (name, *v);
        }
        out
    }
}

#[cfg(test)]
#[path = "clip_tests.rs"]
mod tests;
