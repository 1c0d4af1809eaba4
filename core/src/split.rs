//! The kfK observation/prediction split of a trajectory (method.md §2).
//!
//! With `s` the frame index (within the trajectory) of the K-th keyframe, frames `0..=s`
//! are observed and `s+1..N-1` are predicted, one prediction step per frame.
//!
//! ```
//! use sutureformer_core::split::{split, Setting, Skip};
//! let flags = [true, false, true, true, false, true];
//! let s = split(flags.iter().copied(), Setting::Kf3).unwrap();
//! assert_eq!((s.n_obs, s.n_pred), (4, 2));
//! let short = [true, false, true];
//! assert_eq!(split(short.iter().copied(), Setting::Kf3), Err(Skip::TooFewKeyframes { found: 2, needed: 4 }));
//! ```

use core::fmt;
use core::str::FromStr;

use crate::Error;

/// The two evaluation settings of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Setting {
    /// Observe up to the 6th keyframe, predict the rest (the paper's "Obs=6, Pred=3").
    Kf6,
    /// Observe up to the 3rd keyframe, predict the rest (the paper's "Obs=3, Pred=6").
    Kf3,
}

impl Setting {
    /// Both settings, kf6 first.
    pub const ALL: [Setting; 2] = [Setting::Kf6, Setting::Kf3];

    /// K, the number of observed keyframes.
    pub const fn observed_keyframes(self) -> usize {
        match self {
            Setting::Kf6 => 6,
            Setting::Kf3 => 3,
        }
    }

    /// The setting's name, `kf6` or `kf3`.
    pub const fn name(self) -> &'static str {
        match self {
            Setting::Kf6 => "kf6",
            Setting::Kf3 => "kf3",
        }
    }
}

impl fmt::Display for Setting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Setting {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "kf6" => Ok(Setting::Kf6),
            "kf3" => Ok(Setting::Kf3),
            _ => Err(Error::UnknownName {
                what: "setting (expected kf6 or kf3)",
            }),
        }
    }
}

/// Where a trajectory splits into observation and prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Split {
    /// Number of observed frames, `s + 1`.
    pub n_obs: usize,
    /// Number of predicted frames, `N - n_obs` (at least 1).
    pub n_pred: usize,
}

impl Split {
    /// Index (within the trajectory) of the last observed frame, `s`.
    pub const fn last_observed(self) -> usize {
        self.n_obs - 1
    }

    /// Total number of frames, `N`.
    pub const fn len(self) -> usize {
        self.n_obs + self.n_pred
    }

    /// Always false: a split has at least one observed and one predicted frame.
    pub const fn is_empty(self) -> bool {
        false
    }
}

/// Why a trajectory is skipped by a setting. Skips are counted, never silent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Skip {
    /// Fewer than K+1 keyframes. (With K+1 or more, the K-th keyframe is never the last
    /// frame, so at least one frame is always left to predict.)
    TooFewKeyframes {
        /// Keyframes in the trajectory.
        found: usize,
        /// Keyframes the setting needs, K+1.
        needed: usize,
    },
}

impl fmt::Display for Skip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Skip::TooFewKeyframes { found, needed } => {
                write!(f, "{found} keyframes, the setting needs {needed}")
            }
        }
    }
}

/// Splits a trajectory given its per-frame keyframe flags, in time order.
pub fn split<I: IntoIterator<Item = bool>>(
    is_keyframe: I,
    setting: Setting,
) -> Result<Split, Skip> {
    let k = setting.observed_keyframes();
    let mut seen = 0;
    let mut s = None;
    let mut n = 0;
    for (t, flag) in is_keyframe.into_iter().enumerate() {
        n = t + 1;
        if flag {
            seen += 1;
            if seen == k {
                s = Some(t);
            }
        }
    }
    let too_few = Skip::TooFewKeyframes {
        found: seen,
        needed: k + 1,
    };
    match s {
        // The (K+1)-th keyframe lies after `s`, so `n_obs < n`.
        Some(s) if seen > k => Ok(Split {
            n_obs: s + 1,
            n_pred: n - s - 1,
        }),
        _ => Err(too_few),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flags(pattern: &str) -> impl Iterator<Item = bool> + '_ {
        pattern.bytes().map(|b| b == b'K')
    }

    #[test]
    fn nine_keyframes_both_settings() {
        // K at 0, 3, 6, 9, 12, 15, 18, 21, 24 of 25 frames.
        let p: [u8; 25] = core::array::from_fn(|i| if i % 3 == 0 { b'K' } else { b'.' });
        let p = core::str::from_utf8(&p).unwrap();
        let s6 = split(flags(p), Setting::Kf6).unwrap();
        assert_eq!((s6.n_obs, s6.n_pred, s6.last_observed()), (16, 9, 15));
        let s3 = split(flags(p), Setting::Kf3).unwrap();
        assert_eq!((s3.n_obs, s3.n_pred, s3.len()), (7, 18, 25));
    }

    #[test]
    fn skips_are_explained() {
        assert_eq!(
            split(flags("K..K..K..K..K..K"), Setting::Kf6),
            Err(Skip::TooFewKeyframes {
                found: 6,
                needed: 7
            })
        );
        assert_eq!(
            split(flags(""), Setting::Kf3),
            Err(Skip::TooFewKeyframes {
                found: 0,
                needed: 4
            })
        );
        // K+1 keyframes but the (K+1)-th is not the last frame: still a valid split.
        assert_eq!(
            split(flags("KKKK.."), Setting::Kf3),
            Ok(Split {
                n_obs: 3,
                n_pred: 3
            })
        );
    }

    #[test]
    fn setting_names_round_trip() {
        for s in Setting::ALL {
            assert_eq!(s.name().parse::<Setting>(), Ok(s));
        }
        assert!("kf4".parse::<Setting>().is_err());
    }
}
