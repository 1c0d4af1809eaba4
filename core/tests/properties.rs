//! Property tests of the core: metric laws, spline interpolation, and no panics on any
//! input.

use proptest::prelude::*;
use sutureformer_core::annotate::{Keyframe, densify_vec};
use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, PixelPoint, Point, discretize, softmax, step};
use sutureformer_core::metrics::{Protocol, frechet, score};
use sutureformer_core::observe::{GuidanceMode, Track, crop_rgb, observation_u8};
use sutureformer_core::reward::expert_transitions;
use sutureformer_core::split::{Setting, split};

fn pixel() -> impl Strategy<Value = PixelPoint> {
    (-2000.0..2000.0f64, -2000.0..2000.0f64).prop_map(|(x, y)| PixelPoint::new(x, y))
}

fn polyline(max: usize) -> impl Strategy<Value = Vec<PixelPoint>> {
    prop::collection::vec(pixel(), 1..max)
}

fn fd(p: &[PixelPoint], q: &[PixelPoint]) -> f64 {
    let mut row = vec![0.0; p.len().min(q.len())];
    frechet(p, q, &mut row).unwrap()
}

proptest! {
    #[test]
    fn frechet_is_symmetric(p in polyline(40), q in polyline(40)) {
        prop_assert_eq!(fd(&p, &q), fd(&q, &p));
    }

    #[test]
    fn frechet_bounds_endpoints(p in polyline(40), q in polyline(40)) {
        let d = fd(&p, &q);
        prop_assert!(d >= p[0].distance(q[0]));
        prop_assert!(d >= p[p.len() - 1].distance(q[q.len() - 1]));
    }

    #[test]
    fn frechet_at_most_the_max_pointwise_distance(pairs in prop::collection::vec((pixel(), pixel()), 1..40)) {
        let (p, q): (Vec<_>, Vec<_>) = pairs.into_iter().unzip();
        let max = p.iter().zip(&q).map(|(a, b)| a.distance(*b)).fold(0.0, f64::max);
        prop_assert!(fd(&p, &q) <= max);
    }

    #[test]
    fn frechet_matches_the_full_coupling_table(p in polyline(30), q in polyline(30)) {
        // Independent implementation: the whole (n x m) Eiter-Mannila table.
        let (n, m) = (p.len(), q.len());
        let mut ca = vec![vec![0.0f64; m]; n];
        for i in 0..n {
            for j in 0..m {
                let d = p[i].distance(q[j]);
                ca[i][j] = match (i, j) {
                    (0, 0) => d,
                    (0, _) => ca[0][j - 1].max(d),
                    (_, 0) => ca[i - 1][0].max(d),
                    _ => ca[i - 1][j].min(ca[i - 1][j - 1]).min(ca[i][j - 1]).max(d),
                };
            }
        }
        prop_assert_eq!(fd(&p, &q), ca[n - 1][m - 1]);
    }

    #[test]
    fn frechet_zero_on_identical(p in polyline(40)) {
        prop_assert_eq!(fd(&p, &p), 0.0);
    }

    #[test]
    fn spline_passes_through_every_keyframe(
        steps in prop::collection::vec((1u32..40, 0.0..1263.0f64, 0.0..901.0f64), 2..12),
        start in 0u32..1000,
    ) {
        let frame = FrameSize::new(1264, 902).unwrap();
        let mut t = start;
        let keys: Vec<Keyframe> = steps
            .iter()
            .map(|&(dt, x, y)| {
                t += dt;
                Keyframe { frame_index: t, x, y }
            })
            .collect();
        let labels = densify_vec(&keys, frame).unwrap();
        prop_assert_eq!(labels.len() as u32, keys[keys.len() - 1].frame_index - keys[0].frame_index + 1);
        for k in &keys {
            let l = labels[(k.frame_index - keys[0].frame_index) as usize];
            prop_assert!(l.is_keyframe);
            prop_assert_eq!(l.confidence, 1.0);
            prop_assert_eq!(l.x, k.x.round() as i64);
            prop_assert_eq!(l.y, k.y.round() as i64);
        }
        for l in &labels {
            prop_assert!((0..1264).contains(&l.x) && (0..902).contains(&l.y));
            prop_assert!(l.is_keyframe || (0.45..=0.9).contains(&l.confidence));
        }
    }

    #[test]
    fn no_panic_on_arbitrary_f32(
        xs in prop::collection::vec(any::<f32>(), 0..40),
        logits in prop::array::uniform9(any::<f32>()),
        m in any::<f32>(),
        p in 0usize..30,
    ) {
        let pts: Vec<Point> = xs.chunks(2).map(|c| Point::new(c[0], *c.get(1).unwrap_or(&0.5))).collect();
        let frame = FrameSize::new(1264, 902).unwrap();
        let mut out = vec![Point::default(); p];
        for e in Extrapolator::ALL {
            if e.extrapolate(&pts, frame, &mut out).is_ok() {
                prop_assert!(out.iter().all(|g| (0.0..=1.0).contains(&g.x) && (0.0..=1.0).contains(&g.y)));
            }
        }
        for q in &pts {
            let _ = discretize(*q);
        }
        if let Ok(probs) = softmax(&logits) {
            let _ = step(pts.first().copied().unwrap_or_default(), &probs, m);
        }
        let _ = step(Point::new(m, m), &[m; 9], m);
        let n = pts.len().saturating_sub(1);
        let conf: Vec<f32> = xs.iter().take(n).copied().collect();
        let kf = vec![true; conf.len()];
        let mut tr = vec![Default::default(); conf.len()];
        if !pts.is_empty() {
            let _ = expert_transitions(pts[0], &pts[1..1 + conf.len()], &conf, &kf, Setting::Kf6, &mut tr);
        }
        let px: Vec<PixelPoint> = pts.iter().map(|q| PixelPoint::new(f64::from(q.x), f64::from(q.y))).collect();
        let mut row = vec![0.0; px.len()];
        let _ = frechet(&px, &px[px.len() / 2..], &mut row);
        let flags: Vec<bool> = xs.iter().take(px.len()).map(|x| *x > 0.0).collect();
        for protocol in Protocol::ALL {
            let _ = score(&px, &px, &flags, protocol, &mut row);
        }
        let _ = split(flags.iter().copied(), Setting::Kf3);
    }

    #[test]
    fn no_panic_on_arbitrary_keyframes(
        keys in prop::collection::vec((any::<u32>(), any::<f64>(), any::<f64>()), 0..10),
        w in any::<u32>(),
        h in any::<u32>(),
    ) {
        let keys: Vec<Keyframe> = keys.into_iter().map(|(frame_index, x, y)| Keyframe { frame_index, x, y }).collect();
        if let Ok(frame) = FrameSize::new(w, h)
            && let Ok(labels) = densify_vec(&keys, frame)
        {
            for l in labels {
                prop_assert!(l.x >= 0 && l.x < i64::from(w) && l.y >= 0 && l.y < i64::from(h));
            }
        }
    }

    #[test]
    fn no_panic_in_observe(
        pts in prop::collection::vec((any::<i64>(), any::<i64>(), any::<f32>()), 1..12),
        t in 0usize..14,
        cx in any::<i64>(),
        cy in any::<i64>(),
        crop in 0usize..20,
        w in 0u32..12,
        h in 0u32..12,
    ) {
        let points: Vec<(i64, i64)> = pts.iter().map(|p| (p.0 % 50, p.1 % 50)).collect();
        let conf: Vec<f32> = pts.iter().map(|p| p.2).collect();
        let track = Track { points: &points, confidence: &conf };
        let mut out = vec![0u8; 4 * crop * crop];
        let rgb = vec![7u8; 3 * crop * crop];
        for mode in [GuidanceMode::Window, GuidanceMode::Causal] {
            let _ = observation_u8(&rgb, track, t, mode, crop, &mut out);
        }
        if let Ok(size) = FrameSize::new(w, h) {
            let frame = vec![1u8; (w * h * 3) as usize];
            let mut c = vec![0u8; 3 * crop * crop];
            if crop_rgb(&frame, size, cx % 100, cy % 100, crop, &mut c).is_ok() {
                prop_assert!(c.iter().all(|&b| b <= 1));
            }
            let _ = crop_rgb(&frame, size, cx, cy, crop, &mut c);
        }
    }
}
