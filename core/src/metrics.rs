//! Trajectory metrics in pixels (method.md §10): average and final displacement error
//! (ADE, FDE) and the discrete Fréchet distance (FD, the Eiter–Mannila coupling), under
//! the `keyframe` protocol (only predicted frames that are keyframes; the reference's, and
//! the default) or the `dense` protocol (every predicted frame), and their aggregation over
//! trajectories (the unweighted mean of per-trajectory values).
//!
//! FD is defined for a trajectory only where at least two frames are scored (a single
//! point is not a polyline): [`Scores::fd`] is then `None`, and FD's mean is over the
//! trajectories that have it ([`Mean::fd_n`] of them), as the release's evaluator does.
//!
//! Nothing allocates: the Fréchet distance keeps one row of the coupling table, of length
//! `min(n, m)`, in a caller buffer.
//!
//! ```
//! use sutureformer_core::geometry::PixelPoint;
//! use sutureformer_core::metrics::frechet;
//! let p = [PixelPoint::new(0.0, 0.0), PixelPoint::new(1.0, 0.0), PixelPoint::new(2.0, 0.0)];
//! let q = [PixelPoint::new(0.0, 1.0), PixelPoint::new(2.0, 1.0)];
//! let mut row = [0.0; 2];
//! assert_eq!(frechet(&p, &q, &mut row)?, 2f64.sqrt());
//! # Ok::<(), sutureformer_core::Error>(())
//! ```

use core::fmt;
use core::str::FromStr;

use crate::geometry::PixelPoint;
use crate::{Error, Result};

/// Which predicted frames are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Protocol {
    /// Only predicted frames that are keyframes (the reference's protocol; the default).
    #[default]
    Keyframe,
    /// Every predicted frame (the paper's wording).
    Dense,
}

impl Protocol {
    /// Both protocols, keyframe first.
    pub const ALL: [Protocol; 2] = [Protocol::Keyframe, Protocol::Dense];

    /// The protocol's name, `keyframe` or `dense`.
    pub const fn name(self) -> &'static str {
        match self {
            Protocol::Keyframe => "keyframe",
            Protocol::Dense => "dense",
        }
    }

    /// Whether a predicted frame with this keyframe flag is scored.
    pub const fn scores(self, is_keyframe: bool) -> bool {
        match self {
            Protocol::Keyframe => is_keyframe,
            Protocol::Dense => true,
        }
    }
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Protocol {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Protocol::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or(Error::UnknownName {
                what: "protocol (expected keyframe or dense)",
            })
    }
}

/// The fewest scored frames for which a trajectory has a Fréchet distance.
pub const FD_MIN_POINTS: usize = 2;

/// The metrics of one trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Scores {
    /// Average displacement error, pixels.
    pub ade: f64,
    /// Final displacement error, pixels.
    pub fde: f64,
    /// Discrete Fréchet distance, pixels; `None` when fewer than [`FD_MIN_POINTS`] frames
    /// are scored.
    pub fd: Option<f64>,
}

/// The means of per-trajectory scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mean {
    /// Mean ADE over all `n` trajectories, pixels.
    pub ade: f64,
    /// Mean FDE over all `n` trajectories, pixels.
    pub fde: f64,
    /// Mean FD over the `fd_n` trajectories that have one; `None` when none has.
    pub fd: Option<f64>,
    /// Number of trajectories averaged for ADE and FDE.
    pub n: usize,
    /// Number of trajectories averaged for FD (those with at least [`FD_MIN_POINTS`]
    /// scored frames).
    pub fd_n: usize,
}

fn check_points(what: &'static str, pts: &[PixelPoint]) -> Result<()> {
    if pts.is_empty() {
        return Err(Error::TooFew {
            what,
            needed: 1,
            found: 0,
        });
    }
    match pts.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(Error::NonFinite { what, index }),
        None => Ok(()),
    }
}

fn check_pair(pred: &[PixelPoint], truth: &[PixelPoint]) -> Result<()> {
    check_points("predicted points", pred)?;
    check_points("true points", truth)?;
    if pred.len() != truth.len() {
        return Err(Error::LengthMismatch {
            what: "predicted vs true points",
            expected: truth.len(),
            found: pred.len(),
        });
    }
    Ok(())
}

/// Mean pointwise distance between equally long, non-empty sequences.
pub fn ade(pred: &[PixelPoint], truth: &[PixelPoint]) -> Result<f64> {
    check_pair(pred, truth)?;
    let sum: f64 = pred.iter().zip(truth).map(|(p, t)| p.distance(*t)).sum();
    Ok(sum / pred.len() as f64)
}

/// Distance between the last points of equally long, non-empty sequences.
pub fn fde(pred: &[PixelPoint], truth: &[PixelPoint]) -> Result<f64> {
    check_pair(pred, truth)?;
    Ok(pred[pred.len() - 1].distance(truth[truth.len() - 1]))
}

/// Discrete Fréchet distance between two non-empty polylines (any lengths).
///
/// `row` must hold at least `min(p.len(), q.len())` values; it is the only memory used.
/// With one point on each side the distance is simply the distance of the two points.
pub fn frechet(p: &[PixelPoint], q: &[PixelPoint], row: &mut [f64]) -> Result<f64> {
    check_points("first polyline", p)?;
    check_points("second polyline", q)?;
    // The coupling distance is symmetric and the table only selects distances (max/min),
    // so putting the shorter sequence in the row changes no bit of the result.
    let (outer, inner) = if q.len() <= p.len() { (p, q) } else { (q, p) };
    if row.len() < inner.len() {
        return Err(Error::BufferTooSmall {
            what: "frechet row",
            needed: inner.len(),
            available: row.len(),
        });
    }
    Ok(frechet_iter(
        outer.iter().copied(),
        inner.iter().copied(),
        &mut row[..inner.len()],
    ))
}

/// The Eiter–Mannila recursion `c(i,j) = max(d(i,j), min(c(i-1,j), c(i-1,j-1), c(i,j-1)))`
/// one row at a time, on squared distances: the square root is monotone and correctly
/// rounded, so taking it once at the end gives the same bits as taking it per cell. `inner` is iterated once per outer point and must yield exactly
/// `row.len()` (at least one) points; `outer` must yield at least one.
fn frechet_iter<A, B>(outer: A, inner: B, row: &mut [f64]) -> f64
where
    A: Iterator<Item = PixelPoint>,
    B: Iterator<Item = PixelPoint> + Clone,
{
    for (i, a) in outer.enumerate() {
        // `diag` is c(i-1, j-1), `left` is c(i, j-1); the cell still holds c(i-1, j).
        let (mut diag, mut left) = (0.0, 0.0);
        for (j, (b, cell)) in inner.clone().zip(row.iter_mut()).enumerate() {
            let (dx, dy) = (a.x - b.x, a.y - b.y);
            let d = dx * dx + dy * dy;
            let up = *cell;
            let c = match (i, j) {
                (0, 0) => d,
                (0, _) => d.max(left),
                (_, 0) => d.max(up),
                _ => d.max(up.min(diag).min(left)),
            };
            *cell = c;
            diag = up;
            left = c;
        }
    }
    libm::sqrt(row[row.len() - 1])
}

/// Scores one trajectory's predicted frames under a protocol.
///
/// `pred`, `truth` and `is_keyframe` are aligned per predicted frame. `row` must hold at
/// least as many values as there are scored frames. Under the keyframe protocol at least
/// one predicted frame must be a keyframe. With a single scored frame, `fd` is `None`
/// (method.md §10).
pub fn score(
    pred: &[PixelPoint],
    truth: &[PixelPoint],
    is_keyframe: &[bool],
    protocol: Protocol,
    row: &mut [f64],
) -> Result<Scores> {
    check_pair(pred, truth)?;
    if is_keyframe.len() != truth.len() {
        return Err(Error::LengthMismatch {
            what: "keyframe flags vs true points",
            expected: truth.len(),
            found: is_keyframe.len(),
        });
    }
    let selected = move || {
        pred.iter()
            .zip(truth)
            .zip(is_keyframe)
            .filter(move |(_, k)| protocol.scores(**k))
            .map(|(pt, _)| pt)
    };
    let n = selected().count();
    if n == 0 {
        return Err(Error::TooFew {
            what: "scored frames (predicted keyframes)",
            needed: 1,
            found: 0,
        });
    }
    if row.len() < n {
        return Err(Error::BufferTooSmall {
            what: "frechet row",
            needed: n,
            available: row.len(),
        });
    }
    let mut sum = 0.0;
    let mut fde = 0.0;
    for (p, t) in selected() {
        fde = p.distance(*t);
        sum += fde;
    }
    let fd = (n >= FD_MIN_POINTS).then(|| {
        frechet_iter(
            selected().map(|(p, _)| *p),
            selected().map(|(_, t)| *t),
            &mut row[..n],
        )
    });
    Ok(Scores {
        ade: sum / n as f64,
        fde,
        fd,
    })
}

/// Running unweighted mean of per-trajectory scores: ADE and FDE over every trajectory
/// added, FD over those that have it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Aggregate {
    ade: f64,
    fde: f64,
    fd: f64,
    n: usize,
    fd_n: usize,
}

impl Aggregate {
    /// An empty aggregate.
    pub const fn new() -> Self {
        Self {
            ade: 0.0,
            fde: 0.0,
            fd: 0.0,
            n: 0,
            fd_n: 0,
        }
    }

    /// Adds one trajectory's scores.
    pub fn push(&mut self, s: Scores) {
        self.ade += s.ade;
        self.fde += s.fde;
        self.n += 1;
        if let Some(fd) = s.fd {
            self.fd += fd;
            self.fd_n += 1;
        }
    }

    /// Number of trajectories added.
    pub const fn count(&self) -> usize {
        self.n
    }

    /// Number of trajectories added that have a Fréchet distance.
    pub const fn fd_count(&self) -> usize {
        self.fd_n
    }

    /// The means over the trajectories added, or `None` when there are none.
    pub fn mean(&self) -> Option<Mean> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        Some(Mean {
            ade: self.ade / n,
            fde: self.fde / n,
            fd: (self.fd_n > 0).then(|| self.fd / self.fd_n as f64),
            n: self.n,
            fd_n: self.fd_n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(f64, f64)]) -> [PixelPoint; 8] {
        let mut out = [PixelPoint::default(); 8];
        for (o, &(x, y)) in out.iter_mut().zip(v) {
            *o = PixelPoint::new(x, y);
        }
        out
    }

    fn fd(a: &[(f64, f64)], b: &[(f64, f64)]) -> f64 {
        let (pa, pb) = (pts(a), pts(b));
        let mut row = [0.0; 8];
        frechet(&pa[..a.len()], &pb[..b.len()], &mut row).unwrap()
    }

    #[test]
    fn frechet_textbook_cases() {
        // Parallel segments one unit apart.
        assert_eq!(
            fd(&[(0.0, 0.0), (1.0, 0.0)], &[(0.0, 1.0), (1.0, 1.0)]),
            1.0
        );
        // Single points: their distance (3-4-5).
        assert_eq!(fd(&[(0.0, 0.0)], &[(3.0, 4.0)]), 5.0);
        // A polyline against one point: the farthest vertex.
        assert_eq!(fd(&[(0.0, 0.0), (6.0, 8.0)], &[(0.0, 0.0)]), 10.0);
        // Reversed direction: the coupling must pair start with start, so 2 (not 0).
        assert_eq!(
            fd(&[(0.0, 0.0), (2.0, 0.0)], &[(2.0, 0.0), (0.0, 0.0)]),
            2.0
        );
        // A detour: q visits (1, 3) which is 3 away from p's vertices on y = 0
        // (nearest vertex (1, 0)).
        assert_eq!(
            fd(
                &[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)],
                &[(0.0, 0.0), (1.0, 3.0), (2.0, 0.0)]
            ),
            3.0
        );
        // Unequal lengths: p = (0,0),(1,0),(2,0),(3,0); q = (0,1),(3,1). The best monotone
        // coupling pairs (1,0) with (0,1) and (2,0) with (3,1), both √2 apart.
        assert_eq!(
            fd(
                &[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)],
                &[(0.0, 1.0), (3.0, 1.0)]
            ),
            libm::sqrt(2.0)
        );
    }

    #[test]
    fn frechet_needs_its_row_and_points() {
        let p = pts(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        let mut row = [0.0; 1];
        assert!(matches!(
            frechet(&p[..3], &p[..2], &mut row),
            Err(Error::BufferTooSmall { needed: 2, .. })
        ));
        let mut row = [0.0; 2];
        // min(n, m) is enough.
        assert!(frechet(&p[..3], &p[..2], &mut row).is_ok());
        assert!(frechet(&p[..2], &p[..3], &mut row).is_ok());
        assert!(frechet(&p[..0], &p[..2], &mut row).is_err());
        let bad = [PixelPoint::new(f64::NAN, 0.0)];
        assert_eq!(
            frechet(&p[..1], &bad, &mut row),
            Err(Error::NonFinite {
                what: "second polyline",
                index: 0
            })
        );
    }

    #[test]
    fn ade_fde_hand_values() {
        let p = pts(&[(0.0, 0.0), (3.0, 4.0), (6.0, 8.0)]);
        let t = pts(&[(0.0, 0.0), (0.0, 0.0), (0.0, 0.0)]);
        assert_eq!(ade(&p[..3], &t[..3]).unwrap(), 5.0);
        assert_eq!(fde(&p[..3], &t[..3]).unwrap(), 10.0);
        assert!(matches!(
            ade(&p[..3], &t[..2]),
            Err(Error::LengthMismatch { .. })
        ));
        assert!(fde(&p[..0], &t[..0]).is_err());
    }

    #[test]
    fn protocols_select_frames() {
        // Four predicted frames, keyframes at 1 and 3.
        let pred = pts(&[(1.0, 0.0), (0.0, 2.0), (0.0, 0.0), (0.0, 4.0)]);
        let truth = pts(&[(0.0, 0.0); 4]);
        let kf = [false, true, false, true];
        let mut row = [0.0; 4];
        let k = score(&pred[..4], &truth[..4], &kf, Protocol::Keyframe, &mut row).unwrap();
        assert_eq!(
            k,
            Scores {
                ade: 3.0,
                fde: 4.0,
                fd: Some(4.0)
            }
        );
        let d = score(&pred[..4], &truth[..4], &kf, Protocol::Dense, &mut row).unwrap();
        assert_eq!(
            d,
            Scores {
                ade: 7.0 / 4.0,
                fde: 4.0,
                fd: Some(4.0)
            }
        );
        // One scored frame: ADE = FDE = its distance, and no Fréchet distance (a single
        // point is not a polyline; method.md §10).
        let one = [false, true, false, false];
        let k1 = score(&pred[..4], &truth[..4], &one, Protocol::Keyframe, &mut row).unwrap();
        assert_eq!(
            k1,
            Scores {
                ade: 2.0,
                fde: 2.0,
                fd: None
            }
        );
        let d1 = score(
            &pred[..1],
            &truth[..1],
            &one[..1],
            Protocol::Dense,
            &mut row,
        )
        .unwrap();
        assert_eq!(
            d1,
            Scores {
                ade: 1.0,
                fde: 1.0,
                fd: None
            }
        );
        // Keyframe protocol with no predicted keyframe is an error, not a silent zero.
        assert!(
            score(
                &pred[..4],
                &truth[..4],
                &[false; 4],
                Protocol::Keyframe,
                &mut row
            )
            .is_err()
        );
        // The row only needs the scored frames.
        assert!(
            score(
                &pred[..4],
                &truth[..4],
                &kf,
                Protocol::Keyframe,
                &mut row[..2]
            )
            .is_ok()
        );
        assert!(score(&pred[..4], &truth[..4], &kf[..3], Protocol::Dense, &mut row).is_err());
    }

    #[test]
    fn aggregate_is_the_unweighted_mean() {
        let mut agg = Aggregate::new();
        assert_eq!(agg.mean(), None);
        agg.push(Scores {
            ade: 1.0,
            fde: 2.0,
            fd: Some(3.0),
        });
        agg.push(Scores {
            ade: 3.0,
            fde: 4.0,
            fd: Some(5.0),
        });
        assert_eq!(agg.count(), 2);
        assert_eq!(
            agg.mean(),
            Some(Mean {
                ade: 2.0,
                fde: 3.0,
                fd: Some(4.0),
                n: 2,
                fd_n: 2,
            })
        );
        // A trajectory without FD counts for ADE and FDE only: ADE (1 + 3 + 8) / 3 = 4,
        // FDE (2 + 4 + 12) / 3 = 6, FD still (3 + 5) / 2 = 4.
        agg.push(Scores {
            ade: 8.0,
            fde: 12.0,
            fd: None,
        });
        assert_eq!((agg.count(), agg.fd_count()), (3, 2));
        assert_eq!(
            agg.mean(),
            Some(Mean {
                ade: 4.0,
                fde: 6.0,
                fd: Some(4.0),
                n: 3,
                fd_n: 2,
            })
        );
    }

    #[test]
    fn fd_mean_is_absent_when_no_trajectory_has_it() {
        let mut agg = Aggregate::new();
        agg.push(Scores {
            ade: 2.0,
            fde: 2.0,
            fd: None,
        });
        assert_eq!(
            agg.mean(),
            Some(Mean {
                ade: 2.0,
                fde: 2.0,
                fd: None,
                n: 1,
                fd_n: 0,
            })
        );
    }

    #[test]
    fn protocol_names_round_trip() {
        for p in Protocol::ALL {
            assert_eq!(p.name().parse::<Protocol>(), Ok(p));
        }
        assert!("sparse".parse::<Protocol>().is_err());
    }
}
