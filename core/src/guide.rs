//! A model's test-time guidance source (method.md §6 step 2, §7): one of the hand-made
//! [`Extrapolator`]s, or a fitted [`Kinematic`] predictor (the `matched:kinematic`
//! recipe of method.md §8.3), whose weights a bundle carries.
//!
//! Every runtime computes a model's guidance through [`Guide::goals`], so the goals are
//! the same bits wherever the model runs.
//!
//! ```
//! use sutureformer_core::extrapolate::Extrapolator;
//! use sutureformer_core::geometry::{FrameSize, Point};
//! use sutureformer_core::guide::Guide;
//!
//! let observed = [Point::new(0.1, 0.2), Point::new(0.2, 0.2)];
//! let mut goals = [Point::default(); 2];
//! let guide = Guide::Extrapolator(Extrapolator::ConstantVelocity);
//! guide.goals(&observed, &[true, true], FrameSize::new(11, 11)?, &mut goals)?;
//! assert!((goals[1].x - 0.4).abs() < 1e-6);
//! # Ok::<(), sutureformer_core::Error>(())
//! ```

use core::fmt;

use crate::Result;
use crate::extrapolate::Extrapolator;
use crate::geometry::{FrameSize, Point};
use crate::kinematic::Kinematic;

/// The manifest name of kinematic guidance (`extrapolator = "kinematic"`).
pub const KINEMATIC: &str = "kinematic";

/// Where a model's guidance points come from.
#[derive(Debug, Clone, Copy)]
pub enum Guide<'a> {
    /// A hand-made extrapolator of the observed path.
    Extrapolator(Extrapolator),
    /// A fitted kinematic predictor of the observed path (no scene values).
    Kinematic(Kinematic<'a>),
}

impl Guide<'_> {
    /// The name a model manifest records: the extrapolator's, or [`KINEMATIC`].
    pub const fn name(&self) -> &'static str {
        match self {
            Guide::Extrapolator(e) => e.name(),
            Guide::Kinematic(_) => KINEMATIC,
        }
    }

    /// Writes `out.len()` guidance points for the observed path (normalised, in time
    /// order, at least one point) with its keyframe flags (one per point; the
    /// extrapolators ignore them, the kinematic predictor reads the keyframes' timing).
    /// `frame` is the clip's frame size.
    pub fn goals(
        &self,
        observed: &[Point],
        is_keyframe: &[bool],
        frame: FrameSize,
        out: &mut [Point],
    ) -> Result<()> {
        match self {
            Guide::Extrapolator(e) => e.extrapolate(observed, frame, out),
            Guide::Kinematic(k) => k.predict(observed, is_keyframe, &[], out),
        }
    }
}

impl From<Extrapolator> for Guide<'_> {
    fn from(e: Extrapolator) -> Self {
        Guide::Extrapolator(e)
    }
}

impl fmt::Display for Guide<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_extrapolator_guide_is_that_extrapolator() {
        let observed = [
            Point::new(0.1, 0.1),
            Point::new(0.15, 0.12),
            Point::new(0.2, 0.16),
        ];
        let frame = FrameSize::new(101, 51).unwrap();
        for e in Extrapolator::ALL {
            let (mut a, mut b) = ([Point::default(); 4], [Point::default(); 4]);
            e.extrapolate(&observed, frame, &mut a).unwrap();
            Guide::from(e)
                .goals(&observed, &[false; 3], frame, &mut b)
                .unwrap();
            assert_eq!(a, b, "{e}");
            assert_eq!(Guide::from(e).name(), e.name());
        }
    }
}
