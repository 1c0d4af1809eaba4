//! One buffer cut into consecutive regions: the same value sizes the buffer and splits
//! it, so a size reported by [`super::Model::scratch_len`] can never drift from the
//! splits the kernels make.

use crate::{Error, Result};

/// The lengths of `N` consecutive regions of one `f32` buffer.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Regions<const N: usize> {
    lens: [usize; N],
}

impl<const N: usize> Regions<N> {
    /// Regions of the given lengths, in order.
    pub(crate) const fn new(lens: [usize; N]) -> Self {
        Self { lens }
    }

    /// The values all regions need together (saturating at `usize::MAX` for impossible
    /// sizes, which no buffer can then satisfy).
    pub(crate) fn total(&self) -> usize {
        self.lens.iter().fold(0usize, |n, &l| n.saturating_add(l))
    }

    /// The length of region `i`.
    pub(crate) fn len(&self, i: usize) -> usize {
        self.lens[i]
    }

    /// The offset of region `i` from the start of the buffer.
    pub(crate) fn start(&self, i: usize) -> usize {
        self.lens[..i]
            .iter()
            .fold(0usize, |n, &l| n.saturating_add(l))
    }

    /// Cuts the front of `buf` into the regions (the rest of `buf` is not handed out), or
    /// reports `what` too small.
    pub(crate) fn split<'b>(
        &self,
        mut buf: &'b mut [f32],
        what: &'static str,
    ) -> Result<[&'b mut [f32]; N]> {
        let needed = self.total();
        if buf.len() < needed {
            return Err(Error::BufferTooSmall {
                what,
                needed,
                available: buf.len(),
            });
        }
        let mut out: [&'b mut [f32]; N] = core::array::from_fn(|_| <&mut [f32]>::default());
        for (o, &n) in out.iter_mut().zip(&self.lens) {
            let (head, tail) = core::mem::take(&mut buf).split_at_mut(n);
            *o = head;
            buf = tail;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_splits_agree() {
        let r = Regions::new([2, 0, 3]);
        assert_eq!(r.total(), 5);
        assert_eq!(r.start(2), 2);
        let mut buf = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        let [a, b, c] = r.split(&mut buf, "test").unwrap();
        assert_eq!((a.len(), b.len(), c.len()), (2, 0, 3));
        assert_eq!(c[0], 3.0);
        let mut short = [0.0f32; 4];
        assert_eq!(
            r.split(&mut short, "test").unwrap_err(),
            Error::BufferTooSmall {
                what: "test",
                needed: 5,
                available: 4
            }
        );
        assert_eq!(Regions::new([usize::MAX, 1]).total(), usize::MAX);
    }
}
