//! The sinusoidal coordinate features that every coordinate encoder of the model starts
//! from (method.md §5).

use crate::geometry::Point;
use crate::{Error, Result};

/// The sinusoidal coordinate features of `p` with `Q = out.len() / 4` frequencies:
/// `[sin(2^j x) j<Q, cos(2^j x) j<Q, sin(2^j y) j<Q, cos(2^j y) j<Q]`, no π factor; `2^j x`
/// is the exact `f32` product, as in the PyTorch code. `out.len()` must be a multiple of
/// 4 and `Q <= 64`.
pub fn coord_features(p: Point, out: &mut [f32]) -> Result<()> {
    let q = out.len() / 4;
    if !out.len().is_multiple_of(4) || q > 64 {
        return Err(Error::LengthMismatch {
            what: "coordinate features (4 Q, Q <= 64)",
            expected: q.min(64) * 4,
            found: out.len(),
        });
    }
    let (sx, rest) = out.split_at_mut(q);
    let (cx, rest) = rest.split_at_mut(q);
    let (sy, cy) = rest.split_at_mut(q);
    for j in 0..q {
        // 2^j exactly (j <= 64 keeps the exponent in range).
        let f = f32::from_bits((127 + j as u32) << 23);
        let (x, y) = (p.x * f, p.y * f);
        sx[j] = libm::sinf(x);
        cx[j] = libm::cosf(x);
        sy[j] = libm::sinf(y);
        cy[j] = libm::cosf(y);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_are_sines_and_cosines_of_powers_of_two() {
        let mut f = [0.0f32; 8];
        coord_features(Point::new(0.25, 1.0), &mut f).unwrap();
        assert_eq!(f[0], libm::sinf(0.25));
        assert_eq!(f[1], libm::sinf(0.5));
        assert_eq!(f[2], libm::cosf(0.25));
        assert_eq!(f[7], libm::cosf(2.0));
    }

    #[test]
    fn a_length_off_the_multiple_of_four_is_an_error() {
        assert!(coord_features(Point::new(0.0, 0.0), &mut [0.0; 6]).is_err());
        assert!(coord_features(Point::new(0.0, 0.0), &mut [0.0; 4 * 65]).is_err());
    }
}
