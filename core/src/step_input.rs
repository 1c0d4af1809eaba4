//! The policy's step input: where a step lies in its rollout (method.md §5, §8.3).
//!
//! Step `k` (0-based) of a rollout of `P = n_pred` steps enters the policy's state
//! through a Linear + ReLU embedding of a short vector: width 1 is the method's
//! `[k / P]`, width 3 adds the horizon, `[k / P, (k + 1) / P, P / ν]` with the fixed scale
//! ν = [`HORIZON_SCALE`] frames (the §8.3 fix: `k / P` alone hides `P`). The model's
//! `architecture.step_inputs` says which; every runtime computes the values here, each an
//! IEEE `f32` division of exact integers, so the same bits on every target (and as
//! PyTorch's `model.step_input`).

use crate::{Error, Result};

/// The horizon's scale ν in frames: `P / ν` is the third step input (PyTorch's
/// `config.HORIZON_SCALE`).
pub const HORIZON_SCALE: f32 = 64.0;

/// The step-input widths a model may have (`architecture.step_inputs`).
pub const STEP_INPUT_WIDTHS: [usize; 2] = [1, 3];

/// The widest step input.
pub const MAX_STEP_INPUTS: usize = 3;

/// Step `k` (0-based) of a rollout of `n_pred` steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepIndex {
    k: usize,
    n_pred: usize,
}

impl StepIndex {
    /// Step `k` of `n_pred`; `k < n_pred` (so `n_pred >= 1`).
    pub fn new(k: usize, n_pred: usize) -> Result<Self> {
        if k >= n_pred {
            return Err(Error::OutOfRange {
                what: "prediction step (k < n_pred)",
                index: k,
                value: n_pred as f64,
            });
        }
        Ok(Self { k, n_pred })
    }

    /// The step, from 0.
    pub fn k(self) -> usize {
        self.k
    }

    /// The rollout's length `P`.
    pub fn n_pred(self) -> usize {
        self.n_pred
    }

    /// The step input of a policy of `width` ([`STEP_INPUT_WIDTHS`]).
    pub fn input(self, width: usize) -> Result<StepInput> {
        let (k, n) = (self.k as f32, self.n_pred as f32);
        let values = match width {
            1 => [k / n, 0.0, 0.0],
            3 => [k / n, (k + 1.0) / n, n / HORIZON_SCALE],
            _ => {
                return Err(Error::OutOfRange {
                    what: "step input width (1 or 3)",
                    index: 0,
                    value: width as f64,
                });
            }
        };
        Ok(StepInput { values, len: width })
    }
}

/// A policy's step input: [`StepIndex::input`]'s values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInput {
    values: [f32; MAX_STEP_INPUTS],
    len: usize,
}

impl StepInput {
    /// The values, as many as the policy's width.
    pub fn as_slice(&self) -> &[f32] {
        &self.values[..self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_inputs_are_the_documented_ratios() {
        let s = StepIndex::new(3, 8).unwrap();
        assert_eq!(s.input(1).unwrap().as_slice(), [0.375]);
        // 3/8, 4/8 and 8/64 are exact in binary.
        assert_eq!(s.input(3).unwrap().as_slice(), [0.375, 0.5, 0.125]);
        // Inexact ratios are the f32 division, as PyTorch computes them.
        let t = StepIndex::new(5, 7).unwrap().input(3).unwrap();
        assert_eq!(t.as_slice(), [5.0f32 / 7.0, 6.0f32 / 7.0, 7.0f32 / 64.0]);
        assert_eq!(
            StepIndex::new(0, 1).unwrap().input(1).unwrap().as_slice(),
            [0.0]
        );
        assert!(StepIndex::new(2, 2).is_err());
        assert!(StepIndex::new(0, 0).is_err());
        assert!(s.input(2).is_err());
        assert!(s.input(0).is_err());
    }
}
