//! Tests of clips: determinism, crop/full-frame identity, annotations, visibility.

use crate::{CountInterval, Error, Event, Generator, Interval, Phase, SceneConfig};
use alloc::vec;
use alloc::vec::Vec;

fn small() -> SceneConfig {
    SceneConfig {
        width: 320,
        height: 240,
        ..SceneConfig::default()
    }
}

fn frame(clip: &crate::Clip, f: u32) -> Vec<u8> {
    let [w, h] = clip.frame_size();
    let mut out = vec![0u8; (w * h * 3) as usize];
    clip.render(f, &mut out).unwrap();
    out
}

#[test]
fn rendering_is_deterministic() {
    let g = Generator::new(small(), 11).unwrap();
    let clip = g.clip(2, 5);
    let f = clip.keyframes()[4].frame;
    assert_eq!(frame(&clip, f), frame(&clip, f));
    let again = Generator::new(small(), 11).unwrap().clip(2, 5);
    assert_eq!(frame(&clip, f), frame(&again, f));
    assert_eq!(clip.keyframes(), again.keyframes());
    let other = Generator::new(small(), 12).unwrap().clip(2, 5);
    assert_ne!(frame(&clip, 0), frame(&other, 0));
    let other_traj = g.clip(2, 6);
    assert_ne!(frame(&clip, 0), frame(&other_traj, 0));
    // consecutive frames differ (motion, sensor noise)
    assert_ne!(frame(&clip, 0), frame(&clip, 1));
}

fn check_windows(clip: &crate::Clip, f: u32, windows: &[(i64, i64, u32, u32)]) {
    let [w, h] = clip.frame_size();
    let full = frame(clip, f);
    for &(x0, y0, ww, wh) in windows {
        let mut out = vec![7u8; (ww * wh * 3) as usize];
        clip.render_window(f, x0, y0, ww, wh, &mut out).unwrap();
        for r in 0..i64::from(wh) {
            for c in 0..i64::from(ww) {
                let (x, y) = (x0 + c, y0 + r);
                let o = ((r * i64::from(ww) + c) * 3) as usize;
                let got = &out[o..o + 3];
                if x < 0 || y < 0 || x >= i64::from(w) || y >= i64::from(h) {
                    assert_eq!(
                        got,
                        &[0, 0, 0],
                        "outside pixel ({x},{y}) of window {x0},{y0}"
                    );
                } else {
                    let i = ((y * i64::from(w) + x) * 3) as usize;
                    assert_eq!(
                        got,
                        &full[i..i + 3],
                        "pixel ({x},{y}) frame {f} window {x0},{y0}"
                    );
                }
            }
        }
    }
}

#[test]
fn windows_match_the_full_frame() {
    let g = Generator::new(small(), 3).unwrap();
    for (p, t) in [(0u32, 0u32), (1, 4), (5, 2)] {
        let clip = g.clip(p, t);
        let [w, h] = clip.frame_size();
        let (w, h) = (i64::from(w), i64::from(h));
        for k in clip.keyframes() {
            let [tx, ty] = clip.tip(k.frame).unwrap();
            let (tx, ty) = (libm::round(tx) as i64, libm::round(ty) as i64);
            check_windows(
                &clip,
                k.frame,
                &[
                    (tx - 64, ty - 64, 128, 128),
                    (-50, -40, 100, 90),
                    (w - 60, h - 30, 128, 128),
                    (w - 10, -5, 40, 20),
                    (-3, h - 3, 7, 7),
                    (17, 13, 1, 1),
                    (w + 5, 0, 16, 16),
                    (0, 0, 320, 240),
                ],
            );
        }
    }
}

#[test]
fn windows_match_at_the_default_size() {
    let g = Generator::new(SceneConfig::default(), 5).unwrap();
    let clip = g.clip(3, 1);
    let f = clip.keyframes()[3].frame;
    let [tx, ty] = clip.tip(f).unwrap();
    let (tx, ty) = (libm::round(tx) as i64, libm::round(ty) as i64);
    check_windows(
        &clip,
        f,
        &[
            (tx - 64, ty - 64, 128, 128),
            (1200, 850, 128, 128),
            (-64, -64, 128, 128),
        ],
    );
}

#[test]
fn keyframes_follow_the_phase_events() {
    let cfg = small();
    for seed in 0..4u64 {
        let g = Generator::new(cfg, seed).unwrap();
        for p in 0..3 {
            for t in 0..3 {
                let clip = g.clip(p, t);
                let n = clip.n_frames();
                let k = clip.keyframes();
                assert_eq!(k[0].frame, 0);
                assert_eq!(k[8].frame, n - 1);
                for i in 0..9 {
                    assert_eq!(k[i].event, Event::ALL[i]);
                    assert!(k[i].x >= 0.0 && k[i].x <= f64::from(cfg.width - 1));
                    assert!(k[i].y >= 0.0 && k[i].y <= f64::from(cfg.height - 1));
                    // clicked pixels: integers, the noise plus at most half a pixel
                    // of rounding per axis away from the rendered tip
                    assert_eq!(k[i].x, libm::round(k[i].x));
                    assert_eq!(k[i].y, libm::round(k[i].y));
                    let [tx, ty] = clip.tip(k[i].frame).unwrap();
                    let d = libm::hypot(k[i].x - tx, k[i].y - ty);
                    let half = core::f64::consts::FRAC_1_SQRT_2;
                    assert!(d <= cfg.annotation_noise_px.max + half + 1e-9, "noise {d}");
                    assert!(d >= cfg.annotation_noise_px.min - half - 1e-9, "noise {d}");
                    if i > 0 {
                        assert!(k[i].frame > k[i - 1].frame);
                    }
                }
                // the phase events: approach midway, entry at the end of the approach,
                // the three rotation keyframes under the tissue, the exit just out
                assert_eq!(clip.phase(k[1].frame), Some(Phase::Approach));
                for kf in &k[3..6] {
                    assert_eq!(clip.phase(kf.frame), Some(Phase::Bite));
                    assert_eq!(clip.tip_visible(kf.frame), Some(false));
                }
                assert_eq!(clip.phase(k[7].frame), Some(Phase::Pull));
                let entry = clip.tip(k[2].frame).unwrap();
                let e = clip
                    .cam
                    .project([clip.entry[0], clip.entry[1], 0.0], f64::from(k[2].frame));
                assert!(libm::hypot(entry[0] - e[0], entry[1] - e[1]) < 0.05 * 240.0);
                let exit = clip.tip(k[6].frame).unwrap();
                let x = clip
                    .cam
                    .project([clip.exit[0], clip.exit[1], 0.0], f64::from(k[6].frame));
                assert!(libm::hypot(exit[0] - x[0], exit[1] - x[1]) < 0.08 * 240.0);
            }
        }
    }
}

#[test]
fn tip_hides_during_the_bite_only() {
    let g = Generator::new(small(), 21).unwrap();
    for p in 0..6 {
        let clip = g.clip(p, p + 1);
        let n = clip.n_frames();
        assert_eq!(clip.tip_visible(0), Some(true));
        assert_eq!(clip.tip_visible(n - 1), Some(true));
        assert_eq!(clip.tip_visible(n), None);
        assert_eq!(clip.tip(n), None);
        let hidden: Vec<u32> = (0..n)
            .filter(|&f| clip.tip_visible(f) == Some(false))
            .collect();
        assert!(hidden.len() >= 3, "hidden {hidden:?}");
        for f in hidden {
            assert!(
                matches!(
                    clip.phase(f),
                    Some(Phase::Bite | Phase::EntryPause | Phase::ExitPause)
                ),
                "frame {f} hidden in {:?}",
                clip.phase(f)
            );
        }
        // the true tip stays inside the frame
        for f in 0..n {
            let [x, y] = clip.tip(f).unwrap();
            assert!((0.0..=319.0).contains(&x) && (0.0..=239.0).contains(&y));
        }
    }
}

#[test]
fn frame_counts_stay_in_range() {
    let cfg = SceneConfig {
        frames: CountInterval::new(25, 31),
        ..small()
    };
    let g = Generator::new(cfg, 8).unwrap();
    let mut seen = Vec::new();
    for p in 0..12 {
        let clip = g.clip(p, 0);
        let n = clip.n_frames();
        assert!((25..=31).contains(&n));
        seen.push(n);
        let k = clip.keyframes();
        assert_eq!(k[8].frame, n - 1);
        assert!(k.windows(2).all(|w| w[0].frame < w[1].frame));
    }
    assert!(seen.iter().any(|&n| n != seen[0]));
    let fixed = SceneConfig {
        frames: CountInterval::new(20, 20),
        ..small()
    };
    let clip = Generator::new(fixed, 1).unwrap().clip(0, 0);
    assert_eq!(clip.n_frames(), 20);
}

#[test]
fn bad_requests_are_errors() {
    let clip = Generator::new(small(), 1).unwrap().clip(0, 0);
    let n = clip.n_frames();
    let mut buf = vec![0u8; 320 * 240 * 3];
    assert_eq!(
        clip.render(n, &mut buf),
        Err(Error::FrameIndex {
            frame: n,
            n_frames: n
        })
    );
    let mut short = vec![0u8; 10];
    assert_eq!(
        clip.render(0, &mut short),
        Err(Error::BufferTooSmall {
            needed: 320 * 240 * 3,
            got: 10
        })
    );
    let r = clip.render_window(0, 0, 0, u32::MAX, u32::MAX, &mut short);
    assert!(matches!(
        r,
        Err(Error::WindowTooLarge { .. } | Error::BufferTooSmall { .. })
    ));
    // extreme origins and empty windows are fine
    let mut px = vec![1u8; 3];
    clip.render_window(0, i64::MIN, i64::MAX, 1, 1, &mut px)
        .unwrap();
    assert_eq!(px, [0, 0, 0]);
    clip.render_window(0, 5, 5, 0, 0, &mut []).unwrap();
    // a longer buffer is fine: only the image's bytes are written
    let mut long = vec![9u8; 2 * 2 * 3 + 4];
    clip.render_window(0, 100, 100, 2, 2, &mut long).unwrap();
    assert_eq!(&long[12..], &[9, 9, 9, 9]);
}

#[test]
fn config_validation_names_the_field() {
    assert_eq!(SceneConfig::default().validate(), Ok(()));
    let cases: [(SceneConfig, Error); 7] = [
        (
            SceneConfig {
                width: 10,
                ..small()
            },
            Error::OutOfDomain { field: "width" },
        ),
        (
            SceneConfig {
                frames: CountInterval::new(50, 40),
                ..small()
            },
            Error::InvalidRange { field: "frames" },
        ),
        (
            SceneConfig {
                frames: CountInterval::new(5, 40),
                ..small()
            },
            Error::OutOfDomain { field: "frames" },
        ),
        (
            SceneConfig {
                needle_radius: Interval::new(f64::NAN, 0.1),
                ..small()
            },
            Error::InvalidRange {
                field: "needle_radius",
            },
        ),
        (
            SceneConfig {
                needle_tilt_deg: Interval::new(0.0, 90.0),
                ..small()
            },
            Error::OutOfDomain {
                field: "needle_tilt_deg",
            },
        ),
        (
            SceneConfig {
                texel_px: 0.5,
                ..small()
            },
            Error::OutOfDomain { field: "texel_px" },
        ),
        (
            SceneConfig {
                tissue_dark: [
                    Interval::new(0.5, 0.4),
                    Interval::new(0.1, 0.2),
                    Interval::new(0.1, 0.2),
                ],
                ..small()
            },
            Error::InvalidRange {
                field: "tissue_dark",
            },
        ),
    ];
    for (cfg, err) in cases {
        assert_eq!(cfg.validate(), Err(err));
        assert_eq!(Generator::new(cfg, 0), Err(err));
    }
}

#[test]
fn patient_style_is_shared_by_its_trajectories() {
    let g = Generator::new(small(), 4).unwrap();
    let s = g.patient_style(9);
    assert_eq!(s, g.patient_style(9));
    assert_eq!(*g.clip(9, 0).style(), s);
    assert_eq!(*g.clip(9, 3).style(), s);
    assert_ne!(g.patient_style(9), g.patient_style(10));
}

#[test]
fn scene_parameters_are_named_finite_and_deterministic() {
    let g = Generator::new(small(), 6).unwrap();
    let a = g.clip(4, 2).scene_parameters();
    assert_eq!(
        a,
        Generator::new(small(), 6)
            .unwrap()
            .clip(4, 2)
            .scene_parameters()
    );
    assert_ne!(a, g.clip(4, 3).scene_parameters());
    for ((name, v), want) in a.iter().zip(crate::SCENE_PARAMETERS) {
        assert_eq!(*name, want);
        assert!(v.is_finite(), "{name} = {v}");
    }
    let names: Vec<&str> = a.iter().map(|(n, _)| *n).collect();
    let mut sorted = names.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), names.len(), "duplicate names");
}

fn param(clip: &crate::Clip, name: &str) -> f64 {
    clip.scene_parameters()
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, v)| *v)
        .unwrap()
}

#[test]
fn the_grasper_shows_where_the_pull_goes() {
    // At the default size: the exported exit is where the tip comes out, the grasper's
    // jaws sit inside the 128x128 crop around the entry keyframe, and the tip's path
    // over the pull runs along the grasper's exported axis (in the tissue plane).
    let g = Generator::new(SceneConfig::default(), 2).unwrap();
    for (p, t) in [(0u32, 0u32), (1, 3), (2, 7), (5, 1), (8, 4), (11, 9)] {
        let clip = g.clip(p, t);
        let k = clip.keyframes();
        let exit = [param(&clip, "exit_x"), param(&clip, "exit_y")];
        let d = libm::hypot(exit[0] - k[6].x, exit[1] - k[6].y);
        assert!(d < 0.03 * 902.0, "exit {d} px from keyframe 7");
        let steady = [
            param(&clip, "grasper_steady_x"),
            param(&clip, "grasper_steady_y"),
        ];
        assert!((steady[0] - k[2].x).abs() < 64.0 && (steady[1] - k[2].y).abs() < 64.0);
        let axis = [
            param(&clip, "grasper_axis_x"),
            param(&clip, "grasper_axis_y"),
        ];
        assert!((libm::hypot(axis[0], axis[1]) - 1.0).abs() < 1e-12);
        let m = &clip.motion;
        let tip_at = |f: f64| {
            let (delta, theta) = m.pose(f, &clip.needle);
            clip.needle.point(delta, theta)
        };
        let (a, b) = (tip_at(m.t_pull0), tip_at(m.t_end));
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let cos = (dx * axis[0] + dy * axis[1]) / libm::hypot(dx, dy);
        assert!(
            cos > 0.99,
            "pull direction off the grasper's axis: cos {cos}"
        );
        // the grasper holds the tip during the pull
        let f = 0.5 * (m.t_pull0 + m.t_end);
        assert_eq!(clip.grasper.at(f, tip_at(f)).0, tip_at(f));
    }
}
