//! Native kernels of the SutureFormer runtime (method.md §5, `models/train/WEIGHTS.md`):
//! 3×3 convolution, mean pool, linear layers, LayerNorm, ReLU, exact GELU, softmax,
//! multi-head attention over a causal prefix.
//!
//! Determinism: every reduction has one fixed order, written out in the code, and nothing
//! is fused into a multiply-add (Rust never contracts `a * b + c`). Dot products and sums
//! use eight explicit partial sums (lane `i mod 8`) combined as a fixed tree, then the
//! tail in order; a compiler may vectorise that, but cannot reorder it, so x86-64, wasm32
//! and ARM produce the same bits. The convolution accumulates each output element as
//! `bias`, then input channels in order, then the 9 taps row-major; it vectorises across
//! output channels and columns only, never across the reduction. Transcendentals go
//! through [`libm`].
//!
//! Weights are [`Tensor`]s: little-endian `f32` bytes borrowed from the weights file,
//! decoded on the fly with `f32::from_le_bytes` (no alignment requirement, no copy).
//! Every kernel checks its slice lengths and returns an [`Error`] instead of panicking.
//!
//! ```
//! use sutureformer_core::nn::{Linear, Tensor};
//! let w: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0].iter().flat_map(|v| v.to_le_bytes()).collect();
//! let b: Vec<u8> = [0.5f32, -0.5].iter().flat_map(|v| v.to_le_bytes()).collect();
//! let lin = Linear::new(Tensor::from_le_bytes(&w)?, Tensor::from_le_bytes(&b)?, 2, 2)?;
//! let mut y = [0.0; 2];
//! lin.forward(&[1.0, 1.0], &mut y)?;
//! assert_eq!(y, [3.5, 6.5]);
//! # Ok::<(), sutureformer_core::Error>(())
//! ```

use crate::{Error, Result};

/// The LayerNorm epsilon of the family (`norm_eps`).
pub const NORM_EPS: f32 = 1e-5;

/// The most output channels a convolution tile computes together. (Tiles of 8 made
/// LLVM vectorise across the channels instead of the positions: 8-lane vectors over
/// channels with the positions one by one, 30–100× slower; measured with `bench --layers`.)
const CONV_CHANNELS: usize = 4;
/// The most output positions one convolution tile covers (AVX-512: 4 vectors of 16).
const MAX_CONV_TILE: usize = 64;
/// The columns of one output row the wide register tiles of
/// [`Conv3x3::forward_registers`] cover, at stride 1 and 2: 4 channels × 6 or 5 columns,
/// whose 24 or 20 sums, 4 weights and the inputs in flight fit the Cortex-M7's 32
/// single-precision registers (6 columns at stride 2 spilled to the stack: 2.52
/// instructions a multiply-add on the kf6 student's first layer against 2.07 with 4).
const WIDE_TILE: [usize; 2] = [6, 5];

/// The register tiles of one output row of `wo` columns, with tiles of `wide` columns
/// first or not: the wide ones, then at most one each of 4 (any number without the wide
/// ones), 2 and 1 columns.
fn row_tile_count(wo: usize, wide: Option<usize>) -> usize {
    let (full, rest) = match wide {
        Some(w) => (wo / w, wo % w),
        None => (0, wo),
    };
    full + rest / 4 + rest % 4 / 2 + rest % 2
}

/// Whether a row of `wo` output columns at `stride` starts with wide tiles
/// ([`WIDE_TILE`]): where that takes fewer tiles than 4-column ones (a tile's bias,
/// ReLU and stores cost the same for fewer columns). On the kf6 student: its 64- and
/// 32-column rows at stride 2 and 16-column rows at stride 1 (6 + 6 + 4), not its
/// 16-column rows at stride 2 (5 + 5 + 5 + 1 is no fewer than 4 × 4) nor its 8-column
/// ones (5 + 2 + 1, 6 + 2: measured slower than 4 + 4).
fn wide_tiles(stride: usize, wo: usize) -> bool {
    let w = WIDE_TILE[usize::from(stride != 1)];
    row_tile_count(wo, Some(w)) < row_tile_count(wo, None)
}
/// Grid positions a convolution computes before copying them out (its stage holds this
/// many per output channel of a tile, about 16 KB for 4 channels).
pub const STAGE_POSITIONS: usize = 1024;

/// A borrowed row-major tensor of little-endian `f32` values (zero-copy view of weight
/// bytes; any alignment).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tensor<'a> {
    bytes: &'a [u8],
}

impl<'a> Tensor<'a> {
    /// A view of `bytes` as little-endian `f32` values; the length must be a multiple of 4.
    pub fn from_le_bytes(bytes: &'a [u8]) -> Result<Self> {
        if !bytes.len().is_multiple_of(4) {
            return Err(Error::LengthMismatch {
                what: "tensor bytes (multiple of 4)",
                expected: bytes.len() / 4 * 4,
                found: bytes.len(),
            });
        }
        Ok(Self { bytes })
    }

    /// Number of `f32` values.
    pub fn len(self) -> usize {
        self.bytes.len() / 4
    }

    /// Whether the tensor holds no value.
    pub fn is_empty(self) -> bool {
        self.bytes.is_empty()
    }

    /// The underlying bytes.
    pub fn as_bytes(self) -> &'a [u8] {
        self.bytes
    }

    /// Value `i`, or `None` past the end.
    pub fn get(self, i: usize) -> Option<f32> {
        let b = self
            .bytes
            .get(i.checked_mul(4)?..i.checked_mul(4)?.checked_add(4)?)?;
        Some(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// All values in order.
    pub fn iter(self) -> impl Iterator<Item = f32> + 'a {
        self.bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// Values `start .. start + len`, or `None` if that range is not inside the tensor.
    pub fn slice(self, start: usize, len: usize) -> Option<Tensor<'a>> {
        let lo = start.checked_mul(4)?;
        let hi = start.checked_add(len)?.checked_mul(4)?;
        Some(Tensor {
            bytes: self.bytes.get(lo..hi)?,
        })
    }

    /// The values as an `f32` slice when the bytes allow it (4-byte aligned, on a
    /// little-endian target): a layer then reads its weights with word loads instead
    /// of assembling each from bytes (on the Cortex-M 3 instructions a multiply-add
    /// instead of ~4.3). `None` otherwise; the values are the same either way.
    pub fn as_f32s(self) -> Option<&'a [f32]> {
        if cfg!(target_endian = "big") {
            return None;
        }
        // SAFETY: every bit pattern is a valid f32, and `align_to` returns a middle part
        // only of correctly aligned, in-bounds f32s; taken only when nothing is left
        // before or after it, so it covers exactly the tensor's bytes (little-endian
        // on this target, so each f32 has the value `from_le_bytes` reads).
        let (head, values, tail) = unsafe { self.bytes.align_to::<f32>() };
        (head.is_empty() && tail.is_empty()).then_some(values)
    }

    /// Value `i` (crate-internal: callers have validated the shape).
    #[inline(always)]
    pub(crate) fn at(self, i: usize) -> f32 {
        let b = &self.bytes[4 * i..4 * i + 4];
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }
}

fn le(b: &[u8]) -> f32 {
    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

/// The fixed combination of eight partial sums.
fn combine(a: [f32; 8]) -> f32 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

/// `Σ w_i x_i` with `w` as little-endian bytes (`w.len() == 4 x.len()`, checked by callers).
fn dot_le(w: &[u8], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let wc = w.chunks_exact(32);
    let xc = x.chunks_exact(8);
    let (wr, xr) = (wc.remainder(), xc.remainder());
    for (wb, xb) in wc.zip(xc) {
        for l in 0..8 {
            acc[l] += le(&wb[4 * l..4 * l + 4]) * xb[l];
        }
    }
    let mut tail = 0.0f32;
    for (wb, &xv) in wr.chunks_exact(4).zip(xr) {
        tail += le(wb) * xv;
    }
    combine(acc) + tail
}

/// `Σ a_i b_i` over two equally long `f32` slices, in the fixed order of this module.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let ac = a.chunks_exact(8);
    let bc = b.chunks_exact(8);
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut tail = 0.0f32;
    for (&x, &y) in ar.iter().zip(br) {
        tail += x * y;
    }
    combine(acc) + tail
}

/// [`dot`] of two rows `a`, `b` with `x` at once (each `x.len()` long): each row's eight
/// partial sums and tail in `dot`'s order, so the same two values.
#[inline(always)]
fn dot2(a: &[f32], b: &[f32], x: &[f32]) -> [f32; 2] {
    let n = x.len().min(a.len()).min(b.len());
    let (mut sa, mut sb) = ([0.0f32; 8], [0.0f32; 8]);
    let full = n - n % 8;
    for ((ac, bc), xc) in a[..full]
        .chunks_exact(8)
        .zip(b[..full].chunks_exact(8))
        .zip(x[..full].chunks_exact(8))
    {
        for l in 0..8 {
            sa[l] += ac[l] * xc[l];
            sb[l] += bc[l] * xc[l];
        }
    }
    let (mut ta, mut tb) = (0.0f32, 0.0f32);
    for i in full..n {
        ta += a[i] * x[i];
        tb += b[i] * x[i];
    }
    [combine(sa) + ta, combine(sb) + tb]
}

/// `Σ x_i` in the fixed order of this module.
pub fn sum(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let c = x.chunks_exact(8);
    let r = c.remainder();
    for v in c {
        for l in 0..8 {
            acc[l] += v[l];
        }
    }
    let mut tail = 0.0f32;
    for &v in r {
        tail += v;
    }
    combine(acc) + tail
}

fn check_eq(what: &'static str, expected: usize, found: usize) -> Result<()> {
    if expected != found {
        return Err(Error::LengthMismatch {
            what,
            expected,
            found,
        });
    }
    Ok(())
}

fn check_room(what: &'static str, needed: usize, available: usize) -> Result<()> {
    if available < needed {
        return Err(Error::BufferTooSmall {
            what,
            needed,
            available,
        });
    }
    Ok(())
}

/// A fully connected layer in PyTorch's layout: `weight [n_out, n_in]`, `y = W x + b`.
#[derive(Debug, Clone, Copy)]
pub struct Linear<'a> {
    weight: Tensor<'a>,
    bias: Tensor<'a>,
    n_in: usize,
    n_out: usize,
}

impl<'a> Linear<'a> {
    /// A layer from its weight (`n_out × n_in`) and bias (`n_out`).
    pub fn new(weight: Tensor<'a>, bias: Tensor<'a>, n_in: usize, n_out: usize) -> Result<Self> {
        check_eq(
            "linear weight (n_out * n_in)",
            n_in.saturating_mul(n_out),
            weight.len(),
        )?;
        check_eq("linear bias (n_out)", n_out, bias.len())?;
        Ok(Self {
            weight,
            bias,
            n_in,
            n_out,
        })
    }

    /// Input width.
    pub fn n_in(&self) -> usize {
        self.n_in
    }

    /// Output width.
    pub fn n_out(&self) -> usize {
        self.n_out
    }

    /// `out[o] = Σ_i W[o, i] x[i] + b[o]`; `x` has `n_in` values, `out` `n_out`.
    pub fn forward(&self, x: &[f32], out: &mut [f32]) -> Result<()> {
        check_eq("linear input", self.n_in, x.len())?;
        check_eq("linear output", self.n_out, out.len())?;
        if self.n_in == 0 {
            self.forward_rows_from(0, self.n_out, &[], x, out);
            return Ok(());
        }
        let Some(weights) = self.weight.as_f32s() else {
            let rows = self.weight.bytes.chunks_exact(4 * self.n_in);
            for (o, (y, w)) in out.iter_mut().zip(rows).enumerate() {
                *y = dot_le(w, x) + self.bias.at(o);
            }
            return Ok(());
        };
        self.forward_range(weights, x, out, 0, self.n_out);
        Ok(())
    }

    /// [`forward`](Self::forward) of `n` inputs at once: `xs` holds `n` rows of `n_in`
    /// values, `outs` receives `n` rows of `n_out`, each the bits `forward` gives it. The
    /// weights are walked once in blocks of rows that stay in the L1 cache while every
    /// input passes through them, instead of once per input (a Transformer layer of the
    /// kf6 teacher reads 0.5 MB of weights; six tokens one by one stream 3 MB through L2).
    pub fn forward_many(&self, n: usize, xs: &[f32], outs: &mut [f32]) -> Result<()> {
        check_eq(
            "linear inputs (n * n_in)",
            n.saturating_mul(self.n_in),
            xs.len(),
        )?;
        check_eq(
            "linear outputs (n * n_out)",
            n.saturating_mul(self.n_out),
            outs.len(),
        )?;
        if self.n_out == 0 {
            return Ok(());
        }
        let weights = match self.weight.as_f32s() {
            Some(w) if self.n_in > 0 => w,
            // No inputs (every row the biases) or unaligned weights: one input at a time.
            _ => {
                for (j, out) in outs.chunks_exact_mut(self.n_out).enumerate() {
                    self.forward(&xs[j * self.n_in..][..self.n_in], out)?;
                }
                return Ok(());
            }
        };
        // Rows a block: ~32 KB of weights, a multiple of eight (the widest row tile).
        let block = (LINEAR_BLOCK_VALUES / self.n_in).max(8) / 8 * 8;
        let mut o = 0;
        while o < self.n_out {
            let end = (o + block).min(self.n_out);
            for (x, out) in xs
                .chunks_exact(self.n_in)
                .zip(outs.chunks_exact_mut(self.n_out))
            {
                self.forward_range(weights, x, out, o, end);
            }
            o = end;
        }
        Ok(())
    }

    /// Rows `o .. end` of [`forward`](Self::forward) on f32 weights (`n_in > 0`, lengths
    /// checked) by the widest kernel this target has.
    fn forward_range(&self, weights: &[f32], x: &[f32], out: &mut [f32], o: usize, end: usize) {
        // The same sums as `dot_le` (same lanes, same order), on f32 loads.
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.forward_rows_avx2(o, end, weights, x, out) };
                return;
            }
        }
        #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
        {
            self.forward_rows_simd128(o, end, weights, x, out);
            return;
        }
        #[allow(unreachable_code)]
        self.forward_rows_from(o, end, weights, x, out);
    }
}

/// The weights [`Linear::forward_many`] keeps in L1 per block of rows (32 KB).
const LINEAR_BLOCK_VALUES: usize = 8192;

impl Linear<'_> {
    /// [`forward`](Self::forward) on f32 weights ([`Tensor::as_f32s`]; lengths checked) for
    /// rows `o .. end`: each by [`dot`], on the Cortex-M two at a time by [`dot2`] (each
    /// load of `x` serves both rows' sums, 16 of its 32 single-precision registers); with
    /// no inputs, the biases. The x86-64 and wasm32 vector paths call it for their last
    /// rows.
    fn forward_rows_from(
        &self,
        mut o: usize,
        end: usize,
        weights: &[f32],
        x: &[f32],
        out: &mut [f32],
    ) {
        let n = self.n_in;
        if n == 0 {
            for (r, y) in out[..end].iter_mut().enumerate().skip(o) {
                *y = self.bias.at(r);
            }
            return;
        }
        if cfg!(target_arch = "arm") {
            while o + 2 <= end {
                let (w0, w1) = (&weights[o * n..][..n], &weights[(o + 1) * n..][..n]);
                let [s0, s1] = dot2(w0, w1, x);
                out[o] = s0 + self.bias.at(o);
                out[o + 1] = s1 + self.bias.at(o + 1);
                o += 2;
            }
        }
        for (y, w) in out[o..end].iter_mut().zip(weights[o * n..].chunks_exact(n)) {
            *y = dot(w, x) + self.bias.at(o);
            o += 1;
        }
    }

    /// [`forward_rows_from`](Self::forward_rows_from) with AVX2, eight rows at a time,
    /// then four, then one by [`dot`]: row `o`'s eight partial sums are lanes of one
    /// register, the same products added in the same order (no FMA), then the same tree
    /// and tail, so the same bits. One row at a time is bound by the latency of its one
    /// chain of adds (~1.6 multiply-adds a cycle); eight chains side by side share each
    /// load of `x` and fill the adders.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    unsafe fn forward_rows_avx2(
        &self,
        mut o: usize,
        end: usize,
        weights: &[f32],
        x: &[f32],
        out: &mut [f32],
    ) {
        let end = end.min(out.len());
        while o + 8 <= end {
            // SAFETY: AVX2 (this function's contract), o + 8 <= out.len().
            unsafe { self.rows_avx2::<8>(weights, x, o, out) };
            o += 8;
        }
        while o + 4 <= end {
            // SAFETY: AVX2 (this function's contract), o + 4 <= out.len().
            unsafe { self.rows_avx2::<4>(weights, x, o, out) };
            o += 4;
        }
        self.forward_rows_from(o, end, weights, x, out);
    }

    /// Rows `o .. o + R` of [`forward_rows_avx2`](Self::forward_rows_avx2) (`n_in > 0`).
    ///
    /// # Safety
    /// The CPU must support AVX2; `o + R <= out.len()`, `weights` holds `out.len()` rows
    /// of `n_in` and `x` `n_in` values.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    unsafe fn rows_avx2<const R: usize>(
        &self,
        weights: &[f32],
        x: &[f32],
        o: usize,
        out: &mut [f32],
    ) {
        use core::arch::x86_64::*;
        let n = self.n_in;
        let full = n - n % 8;
        let w = weights[o * n..][..R * n].as_ptr();
        let mut acc = [_mm256_setzero_ps(); R];
        let mut i = 0;
        while i < full {
            // SAFETY: i + 8 <= full <= n, and row r < R starts at r n in `w`.
            let xv = unsafe { _mm256_loadu_ps(x.as_ptr().add(i)) };
            for (r, a) in acc.iter_mut().enumerate() {
                let wv = unsafe { _mm256_loadu_ps(w.add(r * n + i)) };
                *a = _mm256_add_ps(*a, _mm256_mul_ps(wv, xv));
            }
            i += 8;
        }
        // Four rows' trees side by side: their lanes transposed, so that lane j of each
        // vector is row g + j, and `combine`'s adds in its order, then the tail and the
        // bias.
        let transpose = |v: [__m128; 4]| {
            let t0 = _mm_unpacklo_ps(v[0], v[1]);
            let t1 = _mm_unpacklo_ps(v[2], v[3]);
            let t2 = _mm_unpackhi_ps(v[0], v[1]);
            let t3 = _mm_unpackhi_ps(v[2], v[3]);
            [
                _mm_movelh_ps(t0, t1),
                _mm_movehl_ps(t1, t0),
                _mm_movelh_ps(t2, t3),
                _mm_movehl_ps(t3, t2),
            ]
        };
        let half = |l: [__m128; 4]| _mm_add_ps(_mm_add_ps(l[0], l[1]), _mm_add_ps(l[2], l[3]));
        for g in (0..R).step_by(4) {
            let rows: [__m256; 4] = [acc[g], acc[g + 1], acc[g + 2], acc[g + 3]];
            let lo = transpose(rows.map(|v| _mm256_castps256_ps128(v)));
            let hi = transpose(rows.map(|v| _mm256_extractf128_ps::<1>(v)));
            let sums = _mm_add_ps(half(lo), half(hi));
            let mut tails = [0.0f32; 4];
            let mut bias = [0.0f32; 4];
            for (j, (tail, b)) in tails.iter_mut().zip(&mut bias).enumerate() {
                let r = o + g + j;
                for (&wv, &xv) in weights[r * n + full..][..n - full].iter().zip(&x[full..n]) {
                    *tail += wv * xv;
                }
                *b = self.bias.at(r);
            }
            // SAFETY: four f32s from four-f32 arrays, and into out[o + g .. o + g + 4]
            // (o + R <= out.len(), this function's contract).
            unsafe {
                let y = _mm_add_ps(
                    _mm_add_ps(sums, _mm_loadu_ps(tails.as_ptr())),
                    _mm_loadu_ps(bias.as_ptr()),
                );
                _mm_storeu_ps(out.as_mut_ptr().add(o + g), y);
            }
        }
    }

    /// [`forward_rows_from`](Self::forward_rows_from) with SIMD128, four rows at a time,
    /// then one by [`dot`]: row `o`'s eight partial sums are two registers of four lanes, the same
    /// products added in the same order (relaxed SIMD is off, so no fused multiply-add),
    /// then the same tree and tail: the same bits.
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    fn forward_rows_simd128(
        &self,
        mut o: usize,
        end: usize,
        weights: &[f32],
        x: &[f32],
        out: &mut [f32],
    ) {
        use core::arch::wasm32::{
            f32x4, f32x4_add, f32x4_mul, f32x4_splat, i32x4_shuffle, v128, v128_load, v128_store,
        };
        const R: usize = 4;
        let n = self.n_in;
        let full = n - n % 8;
        let end = end.min(out.len());
        while o + R <= end {
            let w = weights[o * n..][..R * n].as_ptr();
            let zero = f32x4_splat(0.0);
            let mut acc = [[zero; 2]; R];
            let mut i = 0;
            while i < full {
                // SAFETY: i + 8 <= full <= n values of `x`, and of row r < R, which
                // starts at r n in `w`; v128_load has no alignment requirement.
                let (x0, x1) = unsafe {
                    let p = x.as_ptr().add(i);
                    (
                        v128_load(p.cast::<v128>()),
                        v128_load(p.add(4).cast::<v128>()),
                    )
                };
                for (r, a) in acc.iter_mut().enumerate() {
                    let (w0, w1) = unsafe {
                        let p = w.add(r * n + i);
                        (
                            v128_load(p.cast::<v128>()),
                            v128_load(p.add(4).cast::<v128>()),
                        )
                    };
                    a[0] = f32x4_add(a[0], f32x4_mul(w0, x0));
                    a[1] = f32x4_add(a[1], f32x4_mul(w1, x1));
                }
                i += 8;
            }
            // The four rows' trees side by side: transposed, lane r of each vector
            // is row r, and the adds are `combine`'s, in its order.
            let t = |v: [v128; 4]| {
                let ab_lo = i32x4_shuffle::<0, 4, 1, 5>(v[0], v[1]);
                let cd_lo = i32x4_shuffle::<0, 4, 1, 5>(v[2], v[3]);
                let ab_hi = i32x4_shuffle::<2, 6, 3, 7>(v[0], v[1]);
                let cd_hi = i32x4_shuffle::<2, 6, 3, 7>(v[2], v[3]);
                [
                    i32x4_shuffle::<0, 1, 4, 5>(ab_lo, cd_lo),
                    i32x4_shuffle::<2, 3, 6, 7>(ab_lo, cd_lo),
                    i32x4_shuffle::<0, 1, 4, 5>(ab_hi, cd_hi),
                    i32x4_shuffle::<2, 3, 6, 7>(ab_hi, cd_hi),
                ]
            };
            let lo = t([acc[0][0], acc[1][0], acc[2][0], acc[3][0]]);
            let hi = t([acc[0][1], acc[1][1], acc[2][1], acc[3][1]]);
            let half = |l: [v128; 4]| f32x4_add(f32x4_add(l[0], l[1]), f32x4_add(l[2], l[3]));
            let sums = f32x4_add(half(lo), half(hi));
            let mut tails = [0.0f32; R];
            for (r, tail) in tails.iter_mut().enumerate() {
                for (&wv, &xv) in weights[(o + r) * n + full..][..n - full]
                    .iter()
                    .zip(&x[full..n])
                {
                    *tail += wv * xv;
                }
            }
            let tails = f32x4(tails[0], tails[1], tails[2], tails[3]);
            let bias = f32x4(
                self.bias.at(o),
                self.bias.at(o + 1),
                self.bias.at(o + 2),
                self.bias.at(o + 3),
            );
            let y = f32x4_add(f32x4_add(sums, tails), bias);
            // SAFETY: o + 4 <= out.len() (the loop's condition).
            unsafe { v128_store(out.as_mut_ptr().add(o).cast::<v128>(), y) };
            o += R;
        }
        self.forward_rows_from(o, end, weights, x, out);
    }
}

/// A 3×3 convolution with padding 1, stride 1 or 2 and a bias, PyTorch's
/// cross-correlation: `y[o,r,c] = b[o] + Σ_{i,kr,kc} w[o,i,kr,kc] x[i, s r + kr - 1, s c + kc - 1]`
/// with zeros outside the input. Weight layout `[c_out, c_in, 3, 3]`.
#[derive(Debug, Clone, Copy)]
pub struct Conv3x3<'a> {
    weight: Tensor<'a>,
    bias: Tensor<'a>,
    c_in: usize,
    c_out: usize,
    stride: usize,
}

impl<'a> Conv3x3<'a> {
    /// A convolution from its weight (`c_out × c_in × 3 × 3`), bias (`c_out`) and stride.
    pub fn new(
        weight: Tensor<'a>,
        bias: Tensor<'a>,
        c_in: usize,
        c_out: usize,
        stride: usize,
    ) -> Result<Self> {
        if stride != 1 && stride != 2 {
            return Err(Error::Unsupported {
                what: "convolution stride other than 1 or 2",
            });
        }
        check_eq(
            "convolution weight (c_out * c_in * 9)",
            c_out.saturating_mul(c_in).saturating_mul(9),
            weight.len(),
        )?;
        check_eq("convolution bias (c_out)", c_out, bias.len())?;
        Ok(Self {
            weight,
            bias,
            c_in,
            c_out,
            stride,
        })
    }

    /// Input channels.
    pub fn c_in(&self) -> usize {
        self.c_in
    }

    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.c_out
    }

    /// The stride (1 or 2).
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Output size along one axis for an input of `n`: `(n - 1) / stride + 1` (0 for 0).
    pub fn out_size(&self, n: usize) -> usize {
        if n == 0 { 0 } else { (n - 1) / self.stride + 1 }
    }

    /// The `f32` count of the `work` buffer [`forward`](Self::forward) needs for inputs of
    /// `height × width`: the repacked weights ([`packed_len`](Self::packed_len)) and
    /// [`packed_work_len`](Self::packed_work_len).
    pub fn work_len(&self, height: usize, width: usize) -> usize {
        self.packed_len()
            .saturating_add(self.packed_work_len(height, width))
    }

    /// The `f32` count of the weights repacked by [`pack`](Self::pack): `c_in · 9 · c_out`.
    pub fn packed_len(&self) -> usize {
        self.c_in.saturating_mul(9).saturating_mul(self.c_out)
    }

    /// The `f32` count of the `work` buffer [`forward_packed`](Self::forward_packed) needs.
    pub fn packed_work_len(&self, height: usize, width: usize) -> usize {
        Self::packed_work_len_for(self.c_in, self.stride, height, width)
    }

    /// [`packed_work_len`](Self::packed_work_len) of a convolution with `c_in` input
    /// channels and `stride` on `height × width` inputs, before its weights exist: the
    /// input's phase planes ([`ConvGrid`]) with a tile's slack after them, and the output
    /// grid of one block of output channels.
    pub fn packed_work_len_for(c_in: usize, stride: usize, height: usize, width: usize) -> usize {
        let g = ConvGrid::new(stride.clamp(1, 2), height, width);
        let tiles = c_in
            .saturating_mul(g.phases_len())
            .saturating_add(MAX_CONV_TILE)
            .saturating_add(CONV_CHANNELS.saturating_mul(g.stage_len()));
        // forward_registers: the padded planes.
        let registers = c_in
            .saturating_mul(height.saturating_add(2))
            .saturating_mul(width.saturating_add(2));
        if cfg!(target_arch = "arm") {
            registers
        } else {
            tiles.max(registers)
        }
    }

    /// Writes the weights in the layout this build's kernel reads on this CPU; `packed`
    /// holds at least [`packed_len`](Self::packed_len) values, and is meant only for
    /// [`forward_packed`](Self::forward_packed) of the same build on the same machine.
    /// Output channels are innermost, `packed[(ci · 9 + k) · c_out + o] = w[o, ci, k]`,
    /// so that a tile of output channels reads each tap's weights as one contiguous run,
    /// except on the Cortex-M and for the AVX2 row tiles (`packs_blocks`), which read
    /// [`pack_blocks`](Self::pack_blocks)' layout.
    pub fn pack(&self, packed: &mut [f32]) -> Result<()> {
        if self.packs_blocks() {
            return self.pack_blocks(packed);
        }
        self.pack_channels_inner(packed)
    }

    /// Whether [`pack`](Self::pack) writes [`pack_blocks`](Self::pack_blocks)' layout:
    /// on the Cortex-M, and where `forward_packed` runs the AVX2 row tiles (x86-64 with
    /// AVX2 but not AVX-512F, output channels in fours), whose tiles then read one
    /// contiguous run of `36 c_in` weights instead of `9 c_in` cache lines each (the
    /// kf6 teacher's 64-channel layers held a block's weights in L1 only this way).
    fn packs_blocks(&self) -> bool {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            self.c_out.is_multiple_of(4)
                && std::is_x86_feature_detected!("avx2")
                && !std::is_x86_feature_detected!("avx512f")
        }
        #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
        {
            cfg!(target_arch = "arm")
        }
    }

    /// [`pack`](Self::pack)'s layout with output channels innermost, `packed[(ci · 9 + k)
    /// · c_out + o] = w[o, ci, k]`, for the position tiles and the AVX-512 kernels.
    fn pack_channels_inner(&self, packed: &mut [f32]) -> Result<()> {
        check_room(
            "packed convolution weights",
            self.packed_len(),
            packed.len(),
        )?;
        let taps = self.c_in * 9;
        let rows = packed[..self.packed_len()].chunks_exact_mut(self.c_out.max(1));
        if let Some(w) = self.weight.as_f32s() {
            // Row j = ci · 9 + k of the packed layout written in order, from word loads
            // (the teacher's clip spent 4 % of its encode here with the byte loads).
            for (j, row) in rows.enumerate() {
                for (o, d) in row.iter_mut().enumerate() {
                    *d = w[o * taps + j];
                }
            }
        } else {
            for (j, row) in rows.enumerate() {
                for (o, d) in row.iter_mut().enumerate() {
                    *d = self.weight.at(o * taps + j);
                }
            }
        }
        Ok(())
    }

    /// The Cortex-M kernel's layout ([`Self::forward_registers`]): output channels in
    /// blocks of [`CONV_CHANNELS`] (the last `c_out mod 4` channels in blocks of one),
    /// block `o0 .. o0 + n` at `o0 · c_in · 9` holding `[ci][k][n]`, so that one register
    /// tile reads the `9 n` weights of one input channel as one contiguous run.
    pub fn pack_blocks(&self, packed: &mut [f32]) -> Result<()> {
        check_room(
            "packed convolution weights",
            self.packed_len(),
            packed.len(),
        )?;
        let words = self.weight.as_f32s();
        let mut o0 = 0;
        while o0 < self.c_out {
            let n = block_channels(o0, self.c_out);
            let block = &mut packed[o0 * self.c_in * 9..][..n * self.c_in * 9];
            // Written in order, `[ci][k][c]`, from word loads where the weights are
            // aligned (the kf6 teacher's clip spent ~5 % of its encode here with a
            // division and a byte load per value).
            let mut values = block.iter_mut();
            for ci in 0..self.c_in {
                for k in 0..9 {
                    for c in 0..n {
                        let i = ((o0 + c) * self.c_in + ci) * 9 + k;
                        if let Some(v) = values.next() {
                            *v = match words {
                                Some(w) => w[i],
                                None => self.weight.at(i),
                            };
                        }
                    }
                }
            }
            o0 += n;
        }
        Ok(())
    }

    /// Convolves `input` (`c_in × height × width`, CHW) into the first
    /// `c_out × out_size(height) × out_size(width)` values of `out`, applying ReLU when
    /// `relu` is set. `work` holds at least [`work_len(height, width)`](Self::work_len)
    /// values.
    ///
    /// The kernels vectorise over output positions: they compute tiles of output channels
    /// × positions in registers, each element summing its bias, then input channels in
    /// order, then the 9 taps row-major, with separate multiplies and adds (no FMA).
    /// Under `std` on x86-64 the kernel is chosen at run time per CPU and layer shape:
    /// AVX-512F row tiles, row pairs or channel vectors (`forward_avx512`), else AVX2
    /// row tiles, direct or on padded rows (`forward_avx2`); elsewhere SIMD128 row tiles
    /// on wasm32 built with `simd128`, register tiles on the Cortex-M, and the position
    /// tiles of [`ConvGrid`] (4 channels × 4 lanes) for every other shape and target. The tile
    /// shapes change only which elements are computed together, never an element's
    /// order, so every path gives the same bits (the golden hash tests compare them
    /// across targets).
    pub fn forward(
        &self,
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        check_room("convolution work", self.work_len(height, width), work.len())?;
        let (packed, work) = work.split_at_mut(self.packed_len());
        self.pack(packed)?;
        self.forward_packed(packed, input, height, width, relu, work, out)
    }

    /// [`forward`](Self::forward) with weights already repacked by [`pack`](Self::pack)
    /// (a caller that runs the convolution on many frames packs once); `work` holds at
    /// least [`packed_work_len(height, width)`](Self::packed_work_len) values.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_packed(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        check_room(
            "packed convolution weights",
            self.packed_len(),
            packed.len(),
        )?;
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F, checked just above.
                return unsafe {
                    self.forward_avx512(packed, input, height, width, relu, work, out)
                };
            }
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.forward_avx2(packed, input, height, width, relu, work, out) };
            }
        }
        self.forward_portable(packed, input, height, width, relu, work, out)
    }

    /// Checks the buffer lengths of a convolution of `height × width` inputs; returns
    /// the output size `(ho, wo)`.
    fn check_lengths(
        &self,
        input: usize,
        height: usize,
        width: usize,
        work: usize,
        out: usize,
    ) -> Result<(usize, usize)> {
        check_eq(
            "convolution input (c_in * height * width)",
            self.c_in.saturating_mul(height).saturating_mul(width),
            input,
        )?;
        let (ho, wo) = (self.out_size(height), self.out_size(width));
        check_room(
            "convolution output",
            self.c_out.saturating_mul(ho).saturating_mul(wo),
            out,
        )?;
        check_room(
            "convolution work",
            self.packed_work_len(height, width),
            work,
        )?;
        Ok((ho, wo))
    }

    /// Whether [`forward_rows_simd128`](Self::forward_rows_simd128) takes a layer: stride
    /// 1 or 2, output channels a multiple of 4, output rows a multiple of 4 columns, and
    /// room in `work` for the padded planes and the over-read of the last row.
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    fn rows_simd128_fit(&self, height: usize, width: usize, work: usize) -> bool {
        let wo = self.out_size(width);
        (self.stride == 1 || self.stride == 2)
            && self.c_out.is_multiple_of(4)
            && wo.is_multiple_of(4)
            && wo > 0
            && self.out_size(height) > 0
            && self
                .c_in
                .saturating_mul(height + 2)
                .saturating_mul(width + 2)
                .saturating_add(ROW_SLACK)
                <= work
    }

    /// [`forward`](Self::forward) with SIMD128 row tiles (wasm32 built with `simd128`):
    /// the input copied once into zero-padded `(height + 2) × (width + 2)` planes, then
    /// tiles of 4 output channels × `4 V` consecutive columns of one output row whose sums
    /// stay in registers over every input channel and tap. Per input row a tile loads its
    /// taps' vectors straight from the padded row (at stride 2, two vectors shuffled into
    /// the even and the odd columns) and per tap each channel's weight splatted from the
    /// packed weights, where [`forward_with`](Self::forward_with)'s position tiles fill
    /// phase planes, stage the sums and copy them out. Every output sums its bias, input
    /// channels and taps in the definition's order with separate multiplies and adds
    /// (relaxed SIMD is off), padding included: the same bits as every other path.
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    #[allow(clippy::too_many_arguments)]
    fn forward_rows_simd128(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        check_room(
            "packed convolution weights",
            self.packed_len(),
            packed.len(),
        )?;
        let (ph, pw) = (height + 2, width + 2);
        let padded_len = self.c_in * ph * pw;
        check_room("convolution work", padded_len + ROW_SLACK, work.len())?;
        let (planes, slack) = work.split_at_mut(padded_len);
        pad_planes(input, height, width, planes);
        slack[..ROW_SLACK].fill(0.0);
        let st = RowSteps {
            plane: ph * pw,
            height: ph,
            width: pw,
            c_in: self.c_in,
            c_out: self.c_out,
            plane_out: ho * wo,
            wo,
            relu,
        };
        let (x, w, y) = (work.as_ptr(), packed.as_ptr(), out.as_mut_ptr());
        self.simd128_row_tiles(ho, wo, |bias, at, two| {
            // SAFETY: the tile reads input channels < c_in, padded rows `stride · r + kr
            // <= stride · (ho - 1) + 2 < height + 2` and padded columns up to `stride ·
            // (c0 + 4 V - 1) + 3 <= width + 2`, within the planes or the ROW_SLACK zeros
            // after them (checked above); weights of channels o0 .. o0 + 4 <= c_out of
            // every tap of `packed` (checked); and writes channels o0 .. o0 + 4, row r <
            // ho, columns c0 .. c0 + 4 V <= wo of the checked output.
            unsafe {
                match (self.stride, two) {
                    (1, true) => row_tile_simd128::<1, 2>(bias, x, w, st, at, y),
                    (_, true) => row_tile_simd128::<2, 2>(bias, x, w, st, at, y),
                    (1, false) => row_tile_simd128::<1, 1>(bias, x, w, st, at, y),
                    (_, false) => row_tile_simd128::<2, 1>(bias, x, w, st, at, y),
                }
            }
        });
        Ok(())
    }

    /// Calls `tile(bias, at, two)` for every SIMD128 row tile of a layer of `ho` output
    /// rows of `wo` columns (a multiple of 4): each block of 4 output channels, each row in
    /// tiles of 8 columns (`two` vectors) and a last one of 4 where 8 do not fit.
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    fn simd128_row_tiles(
        &self,
        ho: usize,
        wo: usize,
        mut tile: impl FnMut(&[f32; 4], RowTile, bool),
    ) {
        for o0 in (0..self.c_out).step_by(4) {
            let bias = self.bias4(o0);
            for r in 0..ho {
                let mut c0 = 0;
                while c0 < wo {
                    let two = c0 + 8 <= wo;
                    tile(&bias, RowTile { o0, r, c0 }, two);
                    c0 += if two { 8 } else { 4 };
                }
            }
        }
    }

    /// Whether [`forward_direct_simd128`](Self::forward_direct_simd128) takes a layer:
    /// stride 2, output channels in fours, an even width and output rows of whole
    /// vectors (4 columns).
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    fn direct_simd128_fits(&self, height: usize, width: usize) -> bool {
        let wo = self.out_size(width);
        self.stride == 2
            && self.c_out.is_multiple_of(4)
            && width.is_multiple_of(2)
            && wo.is_multiple_of(4)
            && wo > 0
            && height > 0
    }

    /// [`forward`](Self::forward) with SIMD128 row tiles read straight from the input at
    /// stride 2 (wasm32 built with `simd128`): tiles of 4 output channels × 4 or 8
    /// columns of one output row ([`direct_tile_simd128`]), no padded copy. Per input row
    /// a vector's taps 1 and 2 are the even and odd lanes of its two loads (columns `2c ..
    /// 2c + 8`) and tap 0 is tap 2 one lane on with the last value of the previous
    /// vector's second load (zero, the padding, at the row's start): two loads and three
    /// shuffles, where the padded rows of
    /// [`forward_rows_simd128`](Self::forward_rows_simd128) take four loads and three
    /// shuffles after copying every input value once. Rows above and below the input
    /// are zero vectors; every output sums its bias, input channels and taps in the
    /// definition's order, padding included: the same bits as every other path.
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    #[allow(clippy::too_many_arguments)]
    fn forward_direct_simd128(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        let (_, st) = self.row_steps(
            packed,
            (height, width, ho, wo, relu),
            self.direct_simd128_fits(height, width),
            "direct row tiles (stride 2, channels in fours, even width, 4-column rows)",
        )?;
        let (x, w, y) = (input.as_ptr(), packed.as_ptr(), out.as_mut_ptr());
        self.simd128_row_tiles(ho, wo, |bias, at, two| {
            // SAFETY: the tile reads input channels < c_in, rows 2r - 1 .. 2r + 1 where
            // inside the input, columns 2 c0 - 4 (when c0 > 0) .. 2 (c0 + 4 V) <= 2 wo =
            // width of them; the weights of channels o0 .. o0 + 4 <= c_out of every tap
            // of the checked `packed`; and writes channels o0 .. o0 + 4, row r < ho,
            // columns c0 .. c0 + 4 V <= wo of the checked output.
            unsafe {
                if two {
                    direct_tile_simd128::<2>(bias, x, w, st, at, y);
                } else {
                    direct_tile_simd128::<1>(bias, x, w, st, at, y);
                }
            }
        });
        Ok(())
    }

    /// [`forward`](Self::forward) with 4-lane tiles: SIMD128 on wasm32 built with
    /// `simd128` (up to four vectors a tile: 1.9 ms a frame of the browser bench under
    /// Node with two, 1.0 with four), scalar registers elsewhere (one).
    #[allow(clippy::too_many_arguments)]
    fn forward_portable(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
        if self.direct_simd128_fits(height, width) {
            return self.forward_direct_simd128(packed, input, height, width, relu, work, out);
        }
        #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
        if self.rows_simd128_fit(height, width, work.len()) {
            return self.forward_rows_simd128(packed, input, height, width, relu, work, out);
        }
        #[cfg(target_arch = "wasm32")]
        return self.forward_with::<4, 4, false>(packed, input, height, width, relu, work, out);
        #[cfg(target_arch = "arm")]
        return self.forward_registers(packed, input, height, width, relu, work, out);
        #[cfg(not(any(target_arch = "wasm32", target_arch = "arm")))]
        return self.forward_with::<4, 1, false>(packed, input, height, width, relu, work, out);
    }

    /// [`forward`](Self::forward) compiled for AVX-512F: tiles of 4 channels × up to 4
    /// vectors of 16.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    fn forward_avx512(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = (self.out_size(height), self.out_size(width));
        // Row tiles wherever a row fills a vector; channel vectors on the small late
        // layers; row tiles on the other stride-2 layers; position tiles on the rest.
        let rows = self.c_out.is_multiple_of(4) && (self.stride == 1 || self.stride == 2);
        if rows && wo == PAIR_COLUMNS && width == self.stride * PAIR_COLUMNS {
            return self.forward_pairs_avx512(packed, input, height, width, relu, work, out);
        }
        if rows && wo >= 16 {
            return self.forward_rows_avx512(packed, input, height, width, relu, work, out);
        }
        if self.c_out.is_multiple_of(16) && ho.saturating_mul(wo) <= CHANNEL_VECTOR_POSITIONS {
            return self.forward_channels_avx512(packed, input, height, width, relu, work, out);
        }
        if rows && self.stride == 2 {
            return self.forward_rows_avx512(packed, input, height, width, relu, work, out);
        }
        self.forward_with::<16, 4, false>(packed, input, height, width, relu, work, out)
    }

    /// [`forward`](Self::forward) on AVX-512F for the small late layers: vectors of 16
    /// output channels (`c_out` a multiple of 16) instead of positions, where a vector
    /// of positions would be mostly padding and the phase planes cost as much as the
    /// arithmetic. Tiles of 16 channels × up to [`CHANNEL_TILE`] consecutive columns of
    /// one output row; per tap one vector of weights (the packed layout's channels are
    /// innermost) times each column's input broadcast, read from a zero-padded copy of
    /// the input. Every output sums its bias, input channels and taps in the
    /// definition's order with separate multiplies and adds: the same bits as every
    /// other path.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    fn forward_channels_avx512(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        if ho * wo == 0 {
            return Ok(());
        }
        if !self.c_out.is_multiple_of(16) {
            return Err(Error::OutOfRange {
                what: "output channels (a multiple of 16 for channel vectors)",
                index: 0,
                value: self.c_out as f64,
            });
        }
        check_room(
            "packed convolution weights",
            self.packed_len(),
            packed.len(),
        )?;
        let (ph, pw) = (height + 2, width + 2);
        let planes = &mut work[..self.c_in * ph * pw];
        pad_planes(input, height, width, planes);
        let planes = &*planes;
        let plane_out = ho * wo;
        for o0 in (0..self.c_out).step_by(16) {
            let bias = self.bias_block(o0, 16);
            for r in 0..ho {
                let mut c = 0;
                while c < wo {
                    let n = (wo - c).min(CHANNEL_TILE);
                    let mut sums = [[0.0f32; 16]; CHANNEL_TILE];
                    // The first tap of output (r, c) in the padded planes.
                    let first = self.stride * (r * pw + c);
                    // SAFETY: AVX-512F is enabled (this function's target feature). The
                    // tile reads, for every input channel ci < c_in, padded rows
                    // `stride · r + kr` (kr < 3) at columns `stride · (c + p) + kc` (p < n,
                    // kc < 3), all inside its (height + 2) × (width + 2) plane as
                    // `stride · (wo - 1) + 2 <= width + 1`, and the 16 weights of channels
                    // `o0 .. o0 + 16 <= c_out` of each tap in `packed`, whose length was
                    // checked.
                    unsafe {
                        channel_tile_avx512(
                            &bias,
                            planes.as_ptr().add(first),
                            packed.as_ptr().add(o0),
                            ChannelSteps {
                                plane: ph * pw,
                                cols: pw,
                                stride: self.stride,
                                c_in: self.c_in,
                                c_out: self.c_out,
                            },
                            n,
                            &mut sums,
                        );
                    }
                    for (p, sp) in sums.iter().take(n).enumerate() {
                        let at = o0 * plane_out + r * wo + c + p;
                        for (l, &v) in sp.iter().enumerate() {
                            out[at + l * plane_out] = if relu && v < 0.0 { 0.0 } else { v };
                        }
                    }
                    c += n;
                }
            }
        }
        Ok(())
    }

    /// [`forward`](Self::forward) on AVX-512F for stride-1 and stride-2 layers whose
    /// output channels come in fours: tiles of `N` output channels (16, 12, 8 or 4: the
    /// most that divide `c_out`) × up to `V` vectors of 16 consecutive columns of one
    /// output row (`N · V <= 16` sums), read straight from the input, without phase
    /// planes or a stage. Per input row of a tile, the three taps' vectors are loaded
    /// (masked: the columns outside the input read as the padding's zeros) — at stride 1
    /// from columns -1, 0, +1; at stride 2 as two pairs of vectors permuted into even and
    /// odd columns — and each is multiplied by the `N` channels' broadcast weights; a row
    /// of the padding above or below is a zero vector, multiplied and added like any
    /// other, so every output sums its bias, input channels and taps in the definition's
    /// order with separate multiplies and adds: the same bits as every other path.
    /// Measured on a Zen 5 core (`bench --layers`, best of five rounds): the kf6
    /// student's stride-2 layers 0–2 16.8 / 7.4 / 5.3 µs with phase planes → 12.2 / 5.0 /
    /// 3.4, its stride-1 layer 3 8.2 (channel vectors) → 5.1, the teacher's layers 0–2
    /// and 4 1.15–1.3× faster.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    fn forward_rows_avx512(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        if ho * wo == 0 {
            return Ok(());
        }
        let (n, steps) = self.row_steps(
            packed,
            (height, width, ho, wo, relu),
            true,
            "row tiles (stride 1 or 2, output channels a multiple of 4)",
        )?;
        let per_tile = 16 * (16 / n).clamp(1, 4);
        for o0 in (0..self.c_out).step_by(n) {
            let bias = self.bias_block(o0, n);
            let mut c0 = 0;
            while c0 < wo {
                let cols = (wo - c0).min(per_tile);
                // The lanes of every load and store of the tiles at these columns, the same
                // on every row.
                let masks = RowMasks::new(self.stride, c0, cols, width);
                for r in 0..ho {
                    let at = RowTile { o0, r, c0 };
                    let (x, w, y) = (input.as_ptr(), packed.as_ptr(), out.as_mut_ptr());
                    // SAFETY: AVX-512F is enabled (this function's target feature). The
                    // tile reads input channels < c_in, rows < height and (masked) columns
                    // < width of the checked `c_in × height × width` input; weights of
                    // channels o0 .. o0 + n <= c_out (n divides c_out) of every tap of
                    // `packed`, whose length was checked; and writes channels o0 .. o0 +
                    // n, row r < ho, columns c0 .. c0 + cols <= wo of the checked output.
                    unsafe {
                        match (self.stride, n, cols.div_ceil(16)) {
                            (1, 16, _) => {
                                row_tile_avx512::<1, 16, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (1, 12, _) => {
                                row_tile_avx512::<1, 12, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (1, 8, 1) => {
                                row_tile_avx512::<1, 8, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (1, 8, _) => {
                                row_tile_avx512::<1, 8, 2>(&bias, &masks, x, w, steps, at, y)
                            }
                            (1, _, 1) => {
                                row_tile_avx512::<1, 4, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (1, _, 2) => {
                                row_tile_avx512::<1, 4, 2>(&bias, &masks, x, w, steps, at, y)
                            }
                            (1, _, 3) => {
                                row_tile_avx512::<1, 4, 3>(&bias, &masks, x, w, steps, at, y)
                            }
                            (1, _, _) => {
                                row_tile_avx512::<1, 4, 4>(&bias, &masks, x, w, steps, at, y)
                            }
                            (_, 16, _) => {
                                row_tile_avx512::<2, 16, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (_, 12, _) => {
                                row_tile_avx512::<2, 12, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (_, 8, 1) => {
                                row_tile_avx512::<2, 8, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (_, 8, _) => {
                                row_tile_avx512::<2, 8, 2>(&bias, &masks, x, w, steps, at, y)
                            }
                            (_, _, 1) => {
                                row_tile_avx512::<2, 4, 1>(&bias, &masks, x, w, steps, at, y)
                            }
                            (_, _, 2) => {
                                row_tile_avx512::<2, 4, 2>(&bias, &masks, x, w, steps, at, y)
                            }
                            (_, _, 3) => {
                                row_tile_avx512::<2, 4, 3>(&bias, &masks, x, w, steps, at, y)
                            }
                            _ => row_tile_avx512::<2, 4, 4>(&bias, &masks, x, w, steps, at, y),
                        }
                    }
                }
                c0 += cols;
            }
        }
        Ok(())
    }

    /// What row tiles and row pairs share: the check that the layer is one of theirs
    /// (stride 1 or 2, `c_out` a multiple of 4, and `fits`; else an error naming `what`)
    /// and of the packed weights' length, the channels of a tile (the most of 16, 12, 8,
    /// 4 that divide `c_out`: the taps' loads and permutes spread over the most
    /// multiplies) and the layer's [`RowSteps`]. `sizes` is `(height, width, ho, wo,
    /// relu)`. The direct tiles of AVX2 and SIMD128 take only the checks and the steps.
    #[cfg(any(
        all(feature = "std", target_arch = "x86_64"),
        all(target_arch = "wasm32", target_feature = "simd128")
    ))]
    fn row_steps(
        &self,
        packed: &[f32],
        (height, width, ho, wo, relu): (usize, usize, usize, usize, bool),
        fits: bool,
        what: &'static str,
    ) -> Result<(usize, RowSteps)> {
        if !fits || !(self.stride == 1 || self.stride == 2) || !self.c_out.is_multiple_of(4) {
            return Err(Error::OutOfRange {
                what,
                index: 0,
                value: self.c_out as f64,
            });
        }
        check_room(
            "packed convolution weights",
            self.packed_len(),
            packed.len(),
        )?;
        let n = [16, 12, 8, 4]
            .into_iter()
            .find(|&n| self.c_out.is_multiple_of(n))
            .unwrap_or(4);
        let steps = RowSteps {
            plane: height * width,
            height,
            width,
            c_in: self.c_in,
            c_out: self.c_out,
            plane_out: ho * wo,
            wo,
            relu,
        };
        Ok((n, steps))
    }

    /// The biases of output channels `o0 .. o0 + 4` (a row or direct tile's block).
    #[cfg(any(
        all(feature = "std", target_arch = "x86_64"),
        all(target_arch = "wasm32", target_feature = "simd128")
    ))]
    fn bias4(&self, o0: usize) -> [f32; 4] {
        core::array::from_fn(|n| self.bias.at(o0 + n))
    }

    /// The biases of output channels `o0 .. o0 + n` (`n <= 16`), zeros after them.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    fn bias_block(&self, o0: usize, n: usize) -> [f32; 16] {
        let mut bias = [0.0f32; 16];
        for (l, b) in bias.iter_mut().enumerate().take(n) {
            *b = self.bias.at(o0 + l);
        }
        bias
    }

    /// [`forward`](Self::forward) on AVX-512F for layers with 8 output columns from rows
    /// of `8 · stride` (the 8 × 8 late layers of the students and the teacher): tiles of
    /// `N` output channels (the most of 16, 12, 8, 4 that divide `c_out`) × one vector of
    /// two output rows, whose 16 sums stay in registers. At stride 1 a tap's vector is
    /// one masked load (the two input rows are consecutive in memory; the lanes of the
    /// padding columns and rows masked off read zeros); at stride 2 two input rows are
    /// loaded and permuted into each tap's even or odd columns. Every output sums its
    /// bias, input channels and taps in the definition's order with separate multiplies
    /// and adds, padding included: the same bits as every other path.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    fn forward_pairs_avx512(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        if ho * wo == 0 {
            return Ok(());
        }
        let (n, steps) = self.row_steps(
            packed,
            (height, width, ho, wo, relu),
            wo == PAIR_COLUMNS && width == self.stride * PAIR_COLUMNS,
            "row-pair tiles (8 output columns from 8 · stride, channels in fours)",
        )?;
        for o0 in (0..self.c_out).step_by(n) {
            let bias = self.bias_block(o0, n);
            for r in (0..ho).step_by(2) {
                let at = RowTile { o0, r, c0: 0 };
                // The second row's lanes only where it exists.
                let store = if r + 1 < ho { 0xffff } else { 0x00ff };
                let (x, w, y) = (input.as_ptr(), packed.as_ptr(), out.as_mut_ptr());
                // SAFETY: AVX-512F is enabled (this function's target feature). The tile
                // reads (masked) rows < height of the checked `c_in × height × width`
                // input, the weights of channels o0 .. o0 + n <= c_out (n divides c_out)
                // of every tap of `packed`, whose length was checked, and writes channels
                // o0 .. o0 + n, rows r and (where `store` says so) r + 1 < ho, all 8
                // columns, of the checked output.
                unsafe {
                    match (self.stride, n) {
                        (1, 16) => pair_tile_avx512::<1, 16>(&bias, store, x, w, steps, at, y),
                        (1, 12) => pair_tile_avx512::<1, 12>(&bias, store, x, w, steps, at, y),
                        (1, 8) => pair_tile_avx512::<1, 8>(&bias, store, x, w, steps, at, y),
                        (1, _) => pair_tile_avx512::<1, 4>(&bias, store, x, w, steps, at, y),
                        (_, 16) => pair_tile_avx512::<2, 16>(&bias, store, x, w, steps, at, y),
                        (_, 12) => pair_tile_avx512::<2, 12>(&bias, store, x, w, steps, at, y),
                        (_, 8) => pair_tile_avx512::<2, 8>(&bias, store, x, w, steps, at, y),
                        _ => pair_tile_avx512::<2, 4>(&bias, store, x, w, steps, at, y),
                    }
                }
            }
        }
        Ok(())
    }

    /// [`forward`](Self::forward) compiled for AVX2: row tiles where the output channels
    /// come in fours ([`forward_rows_avx2`](Self::forward_rows_avx2)), else position tiles.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn forward_avx2(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        if self.c_out.is_multiple_of(4) {
            if self.direct_avx2_fits(height, width) && self.direct_avx2_pays(width) {
                return self.forward_direct_avx2(packed, input, height, width, relu, work, out);
            }
            return self.forward_rows_avx2(packed, input, height, width, relu, work, out);
        }
        self.forward_with_avx2(packed, input, height, width, relu, work, out)
    }

    /// Whether [`forward_direct_avx2`](Self::forward_direct_avx2) takes a layer of
    /// `height × width` inputs: stride 1 or 2, output channels in fours, output rows of
    /// whole vectors (8 columns), at stride 2 an even width.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    fn direct_avx2_fits(&self, height: usize, width: usize) -> bool {
        let wo = self.out_size(width);
        (self.stride == 1 || (self.stride == 2 && width.is_multiple_of(2)))
            && self.c_out.is_multiple_of(4)
            && wo.is_multiple_of(8)
            && wo > 0
            && height > 0
    }

    /// Whether the direct tiles beat the padded rows on a layer they fit (measured with
    /// `bench --layers`, Zen 3): rows of one vector (8 output columns: the copy costs ~20
    /// cycles a row whatever its length, a fifth of the student's 8 × 8 layers) at stride
    /// 1 and, with at most 16 output channels, at stride 2; and stride-2 layers of at most
    /// [`DIRECT_AVX2_CHANNELS`] output channels (the copy shared by one or two blocks
    /// costs more than the shuffles). Elsewhere the padded rows win: level at 12 channels
    /// or 16 columns, 9–10 % faster on the teacher's stride-1 layers of 16 and 32
    /// columns, 10–70 % on its stride-2 ones (25 % on its 64-channel 8 × 8 row pairs).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    fn direct_avx2_pays(&self, width: usize) -> bool {
        let pairs = self.out_size(width) == 8;
        match self.stride {
            1 => pairs,
            _ => self.c_out <= DIRECT_AVX2_CHANNELS || (pairs && self.c_out <= 16),
        }
    }

    /// [`forward`](Self::forward) on AVX2 read straight from the input, no padded copy,
    /// on weights packed by [`pack_blocks`](Self::pack_blocks): row tiles of 4 channels ×
    /// 2 vectors of 8 output columns ([`direct_tile_avx2`]; a row of 8 columns: two
    /// rows). At stride 1 a tap's vector is one load at columns `c − 1`, `c` or `c + 1`;
    /// at stride 2 four loads and three in-lane shuffles give a vector's three taps in
    /// the lane order `c, c + 1, c + 4, c + 5, c + 2, c + 3, c + 6, c + 7` (every tap the
    /// same order, so each lane is one output's sum), put back in order once per tile at
    /// the store. A row's first vector masks its column −1 off, its last the column past
    /// the row, and rows above or below the input are zero vectors.
    /// [`forward_avx2`](Self::forward_avx2) takes it where
    /// [`direct_avx2_pays`](Self::direct_avx2_pays). Every output sums its bias, input
    /// channels and taps in the definition's order, padding included: the same bits as
    /// every other path.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn forward_direct_avx2(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        let (_, st) = self.row_steps(
            packed,
            (height, width, ho, wo, relu),
            self.direct_avx2_fits(height, width),
            "direct row tiles (stride 1 or 2, channels in fours, 8-column rows, even width at stride 2)",
        )?;
        // The row of zeros a stride-1 tile reads above and below the input: `width`
        // values (its loads stay inside them; column -1 and `width` are masked off).
        check_room("convolution work (a zero row)", width, work.len())?;
        let zero_row = &mut work[..width];
        zero_row.fill(0.0);
        let (x, z) = (input.as_ptr(), zero_row.as_ptr());
        let (w, y) = (packed.as_ptr(), out.as_mut_ptr());
        let per_row = wo / 8;
        for o0 in (0..self.c_out).step_by(4) {
            let bias = self.bias4(o0);
            // One tile at output positions `at` (row, column) with the edge flags.
            macro_rules! tile {
                ($v:literal, $left:literal, $right:literal, $rows:literal, $at:expr) => {
                    // SAFETY: AVX2 is enabled (this function's target feature). A tile reads
                    // input channels < c_in, rows s·r - 1 .. s·r + 1 of its vectors where
                    // inside the input (zero vectors elsewhere), columns s·c - 1 ..
                    // s·(c + 8) + 1 of them with column -1 (a row's first vector) and `width`
                    // (its last) masked off; the weights of channels o0 .. o0 + 4 <= c_out of
                    // the checked `packed`; and writes channels o0 .. o0 + 4 at its vectors'
                    // rows < ho and columns c .. c + 8 <= wo of the checked output.
                    unsafe {
                        match self.stride {
                            1 => direct_tile_avx2::<1, $v, $left, $right, $rows>(
                                &bias, x, z, w, st, o0, $at, y,
                            ),
                            _ => direct_tile_avx2::<2, $v, $left, $right, $rows>(
                                &bias, x, z, w, st, o0, $at, y,
                            ),
                        }
                    }
                };
            }
            if per_row == 1 {
                // Rows of one vector: two rows a tile, every vector on both edges.
                let mut r = 0;
                while r < ho {
                    if r + 1 < ho {
                        tile!(2, true, true, true, [(r, 0), (r + 1, 0)]);
                    } else {
                        tile!(1, true, true, true, [(r, 0)]);
                    }
                    r += 2;
                }
                continue;
            }
            for r in 0..ho {
                let mut c = 0;
                while c < wo {
                    if c + 16 <= wo {
                        let at = [(r, c), (r, c + 8)];
                        match (c == 0, c + 16 == wo) {
                            (true, true) => tile!(2, true, true, false, at),
                            (true, false) => tile!(2, true, false, false, at),
                            (false, true) => tile!(2, false, true, false, at),
                            (false, false) => tile!(2, false, false, false, at),
                        }
                        c += 16;
                    } else {
                        // The row's last vector, after tiles of two.
                        tile!(1, false, true, false, [(r, c)]);
                        c += 8;
                    }
                }
            }
        }
        Ok(())
    }

    /// [`forward_with`](Self::forward_with) compiled for AVX2: position tiles of 4
    /// channels × up to 2 vectors of 8 ([`tile_avx2`](Self::tile_avx2)).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn forward_with_avx2(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        self.forward_with::<8, 2, true>(packed, input, height, width, relu, work, out)
    }

    /// [`forward`](Self::forward) on AVX2 for `c_out` a multiple of 4, on weights packed
    /// by [`pack_blocks`](Self::pack_blocks): row tiles of 4
    /// output channels × 2 vectors of 8 output columns ([`row_tile_avx2`]), the vectors
    /// taken in order along the output rows (a tile of a row of 8 columns covers two
    /// rows), on the input's padded rows ([`ConvGrid::fill_rows_avx2`]), copied a band
    /// of output rows at a time ([`ROW_BAND_BYTES`]) just before every block of output
    /// channels runs over that band. Where the position tiles
    /// of [`forward_with`](Self::forward_with) run over a grid of `cols >= wo` columns
    /// and stage their sums for a copy, these store each vector's outputs (ReLU in
    /// registers) straight into the output, and every tap of a kernel row is a fixed
    /// offset from one row pointer, so the loop's addresses fit the 16 general
    /// registers (the position tile's 9 tap offsets spilled). Same sums, same order, same
    /// bits.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn forward_rows_avx2(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        if ho * wo == 0 {
            return Ok(());
        }
        let packed = &packed[..self.packed_len()];
        let g = ConvGrid::new(self.stride, height, width);
        let planes = &mut work[..self.c_in * g.phases_len() + MAX_CONV_TILE];
        planes[self.c_in * g.phases_len()..].fill(0.0);
        let s = g.stride;
        let per_row = wo.div_ceil(8);
        let vectors = ho * per_row;
        // The vector `t` of the output's row-major run of vectors: its first value in a
        // channel's phase rows and in an output plane, and its columns.
        let vector = |t: usize| {
            let (r, c) = (t / per_row, t % per_row * 8);
            RowVector {
                grid: r * s * s * g.cols + c,
                out: r * wo + c,
                lanes: (wo - c).min(8),
            }
        };
        // The farthest read: the last vector's tap (2, 2 mod s) plus a vector, in the last
        // channel; within the planes and their zeroed slack.
        let reach = vector(vectors - 1).grid + 2 * s * g.cols + if s == 1 { 2 } else { g.cols } + 8;
        check_room(
            "convolution work (row tiles' reads)",
            self.c_in.saturating_sub(1) * g.phases_len() + reach,
            planes.len(),
        )?;
        let st = RowsAvx2 {
            channel: g.phases_len(),
            cols: g.cols,
            c_in: self.c_in,
            plane_out: ho * wo,
            relu,
        };
        // Bands of output rows whose padded rows take about [`ROW_BAND_BYTES`]: a band is
        // copied, then every block of output channels runs over it while it is in L1;
        // one band where fewer than [`ROW_BAND_BLOCKS`] blocks share the rows or the
        // weights, read again for each band, outweigh them.
        let row_bytes = 4 * self.c_in * s * s * g.cols;
        let banded =
            self.c_out / 4 >= ROW_BAND_BLOCKS && self.packed_len() <= self.c_in * g.phases_len();
        let band_rows = if banded {
            (ROW_BAND_BYTES / row_bytes.max(1)).max(1)
        } else {
            ho
        };
        let band = (band_rows * per_row).next_multiple_of(2);
        let mut filled = 0;
        let mut t0 = 0;
        while t0 < vectors {
            let t1 = (t0 + band).min(vectors);
            let need = if t1 == vectors {
                g.padded_rows()
            } else {
                (s * ((t1 - 1) / per_row) + 3).min(g.padded_rows())
            };
            if need > filled {
                g.fill_rows_avx2(input, self.c_in, height, width, planes, filled..need);
                filled = need;
            }
            let (x, w, y) = (planes.as_ptr(), packed.as_ptr(), out.as_mut_ptr());
            for o0 in (0..self.c_out).step_by(4) {
                let bias = self.bias4(o0);
                let mut t = t0;
                while t < t1 {
                    // SAFETY: AVX2 is enabled (this function's target feature). A tile reads
                    // input channels < c_in at its vectors' grid offsets plus taps within
                    // `reach` of the planes (checked above), the weights of channels o0 ..
                    // o0 + 4 <= c_out (4 divides c_out) of every tap of the checked `packed`,
                    // and writes channels o0 .. o0 + 4 at its vectors' `lanes` outputs, which
                    // lie in output rows < ho and columns < wo of the checked output.
                    unsafe {
                        if t + 1 < t1 {
                            let v = [vector(t), vector(t + 1)];
                            match s {
                                1 => row_tile_avx2::<1, 2>(&bias, x, w, st, o0, &v, y),
                                _ => row_tile_avx2::<2, 2>(&bias, x, w, st, o0, &v, y),
                            }
                        } else {
                            let v = [vector(t)];
                            match s {
                                1 => row_tile_avx2::<1, 1>(&bias, x, w, st, o0, &v, y),
                                _ => row_tile_avx2::<2, 1>(&bias, x, w, st, o0, &v, y),
                            }
                        }
                    }
                    t += 2;
                }
            }
            t0 = t1;
        }
        Ok(())
    }

    /// The convolution with tiles of 4 output channels (then 1 for the rest) × up to `V`
    /// vectors of `L` lanes of positions; inlined into each target-specific wrapper.
    /// `AVX2` (only from [`forward_avx2`](Self::forward_avx2)) runs the 4-channel tiles
    /// by [`tile_avx2`](Self::tile_avx2).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    #[cfg_attr(target_arch = "arm", allow(dead_code))]
    fn forward_with<const L: usize, const V: usize, const AVX2: bool>(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ho, wo) = self.check_lengths(input.len(), height, width, work.len(), out.len())?;
        let plane_out = ho * wo;
        if plane_out == 0 {
            return Ok(());
        }
        let packed = &packed[..self.packed_len()];
        let g = ConvGrid::new(self.stride, height, width);
        let (planes, stage) = work.split_at_mut(self.c_in * g.phases_len() + MAX_CONV_TILE);
        g.fill(input, self.c_in, height, width, planes);
        let planes = &*planes;
        let stage = &mut stage[..CONV_CHANNELS * g.stage_len()];
        let taps = g.taps();
        // Output rows in chunks of about STAGE_POSITIONS grid positions: the stage holds one
        // chunk of one channel block, then its outputs are copied out.
        let chunk = g.chunk_rows();
        let mut o = 0;
        while o < self.c_out {
            let nc = if o + CONV_CHANNELS <= self.c_out {
                CONV_CHANNELS
            } else {
                1
            };
            let mut r0 = 0;
            while r0 < ho {
                let rows = chunk.min(ho - r0);
                let (q0, n) = (r0 * g.cols, rows * g.cols);
                if nc == CONV_CHANNELS && AVX2 {
                    #[cfg(all(feature = "std", target_arch = "x86_64"))]
                    // SAFETY: `AVX2` is set only by `forward_avx2`, which needs AVX2.
                    unsafe {
                        self.tiles_avx2(o, q0, n, packed, planes, &g, &taps, stage)
                    };
                } else if nc == CONV_CHANNELS {
                    self.tiles::<L, CONV_CHANNELS, V>(o, q0, n, packed, planes, &g, &taps, stage);
                } else {
                    self.tiles::<L, 1, V>(o, q0, n, packed, planes, &g, &taps, stage);
                }
                // The grid's rows hold `g.cols >= wo` positions; the first `wo` are outputs.
                for c in 0..nc {
                    let grid = &stage[c * g.stage_len()..][..n];
                    let dst = &mut out[(o + c) * plane_out + r0 * wo..][..rows * wo];
                    for (d, s) in dst.chunks_exact_mut(wo).zip(grid.chunks_exact(g.cols)) {
                        for (d, &v) in d.iter_mut().zip(&s[..wo]) {
                            *d = if relu && v < 0.0 { 0.0 } else { v };
                        }
                    }
                }
                r0 += rows;
            }
            o += nc;
        }
        Ok(())
    }

    /// The convolution for a scalar FPU (the Cortex-M7, whose 32 single-precision
    /// registers it is sized for), on weights packed by [`pack_blocks`](Self::pack_blocks):
    /// register tiles of up to [`CONV_CHANNELS`] output channels × `NP` consecutive
    /// columns of one output row ([`Self::register_tile`]; `NP` is [`WIDE_TILE`] where
    /// [`wide_tiles`] says so, then 4, 2 and 1). A tile's sums stay in registers over
    /// every input channel and tap; per input row it loads the `stride · (NP - 1) + 3`
    /// consecutive values its taps read, and per tap the tile's 4 weights, for `4 NP`
    /// multiply-adds (`vmla.f32` on the Cortex-M, which rounds the product before the
    /// add: not a fused multiply-add).
    ///
    /// The tiles read either every input plane copied once into a zero-padded
    /// `(height + 2) × (width + 2)` plane, or, where that copy would cost more than
    /// staging the border tiles' inputs one by one ([`direct_reads`]: a wide first
    /// layer, few output channels over many pixels), the input itself, a tile on the
    /// border staging its rows with the zeros of the padding. Both give the same sums in
    /// the same order. On QEMU the kf6 student's convolutions cost 6.28 M instructions
    /// with the kernel before this one (blocks of 8 channels, one column at a time, whose
    /// 72 weights spilled to the stack), 7.23 M with [`ConvGrid`]'s position tiles.
    #[allow(clippy::too_many_arguments)]
    #[cfg_attr(not(any(target_arch = "arm", test)), allow(dead_code))]
    fn forward_registers(
        &self,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let read = if direct_reads(self.stride, height, width, self.c_out) {
            PlaneRead::Direct
        } else {
            PlaneRead::Copy
        };
        let layout = PlaneLayout {
            read,
            pad_out: false,
        };
        self.forward_registers_into(layout, packed, input, height, width, relu, work, out)
    }

    /// [`Self::forward_registers`] with its planes laid out as `layout` says: the input
    /// is `c_in × height × width` ([`PlaneRead::Direct`], [`PlaneRead::Copy`]) or already
    /// zero-padded, `c_in × (height + 2) × (width + 2)` ([`PlaneRead::Padded`]); the
    /// output is `c_out × ho × wo`, or with `pad_out` each plane `(ho + 2) × (wo + 2)`
    /// with its border zeroed, the next layer's padded input (so a chain of layers copies
    /// no plane: [`Model`](crate::model::Model)'s CNN on the Cortex-M). `work` holds the
    /// padded copy under [`PlaneRead::Copy`] and is not read otherwise.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_registers_into(
        &self,
        layout: PlaneLayout,
        packed: &[f32],
        input: &[f32],
        height: usize,
        width: usize,
        relu: bool,
        work: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (ph, pw) = (height.saturating_add(2), width.saturating_add(2));
        let (ho, wo) = (self.out_size(height), self.out_size(width));
        let c = self.c_in;
        check_room(
            "packed convolution weights",
            self.packed_len(),
            packed.len(),
        )?;
        match layout.read {
            PlaneRead::Padded => check_eq(
                "padded convolution input (c_in * (height + 2) * (width + 2))",
                c.saturating_mul(ph).saturating_mul(pw),
                input.len(),
            )?,
            _ => check_eq(
                "convolution input (c_in * height * width)",
                c.saturating_mul(height).saturating_mul(width),
                input.len(),
            )?,
        }
        let (oh, ow) = if layout.pad_out {
            (ho.saturating_add(2), wo.saturating_add(2))
        } else {
            (ho, wo)
        };
        check_room(
            "convolution output",
            self.c_out.saturating_mul(oh).saturating_mul(ow),
            out.len(),
        )?;
        if layout.read == PlaneRead::Copy {
            check_room(
                "convolution work",
                c.saturating_mul(ph).saturating_mul(pw),
                work.len(),
            )?;
        }
        if ho * wo == 0 {
            return Ok(());
        }
        if layout.pad_out {
            // The border the next layer reads as zeros: the first and last rows, and the
            // first and last columns between them (the tiles write the rest).
            for plane in out[..self.c_out * oh * ow].chunks_exact_mut(oh * ow) {
                let (top, rest) = plane.split_at_mut(ow);
                let (body, bottom) = rest.split_at_mut(ho * ow);
                top.fill(0.0);
                bottom.fill(0.0);
                for row in body.chunks_exact_mut(ow) {
                    row[0] = 0.0;
                    row[ow - 1] = 0.0;
                }
            }
        }
        let src: &[f32] = if layout.read != PlaneRead::Copy {
            input
        } else {
            let planes = &mut work[..self.c_in * ph * pw];
            pad_planes(input, height, width, planes);
            planes
        };
        // The planes the tiles read: the input's (a tile's first tap one row above and
        // one column left of its output), or the padded copies.
        let (rows, cols, shift) = if layout.read == PlaneRead::Direct {
            (height, width, 1)
        } else {
            (ph, pw, 0)
        };
        // What the tiles' unchecked reads and writes rely on (true by the checks above:
        // `src` is the input or the padded copy, `out` was checked for room).
        check_room("convolution planes", c * rows * cols, src.len())?;
        check_room("convolution output", self.c_out * oh * ow, out.len())?;
        let g = RowGeometry {
            rows,
            cols,
            shift,
            ho,
            wo,
            wide: wide_tiles(self.stride, wo),
            out_cols: ow,
            out_plane: oh * ow,
            out_first: if layout.pad_out { ow + 1 } else { 0 },
            relu,
        };
        let mut o0 = 0;
        while o0 < self.c_out {
            let n = block_channels(o0, self.c_out);
            let weights = &packed[o0 * self.c_in * 9..][..n * self.c_in * 9];
            let mut bias = [0.0f32; CONV_CHANNELS];
            for (c, b) in bias.iter_mut().take(n).enumerate() {
                *b = self.bias.at(o0 + c);
            }
            let t = Tile { o0, weights, bias };
            for r in 0..ho {
                // Each tile's run of columns, S · (NP - 1) + 3, is a const argument.
                match (n, self.stride) {
                    (CONV_CHANNELS, 1) => {
                        self.row_tiles::<CONV_CHANNELS, 1, { WIDE_TILE[0] }, { WIDE_TILE[0] + 2 }, 6, 4, 3>(&t, r, src, &g, out)
                    }
                    (CONV_CHANNELS, _) => {
                        self.row_tiles::<CONV_CHANNELS, 2, { WIDE_TILE[1] }, { 2 * WIDE_TILE[1] + 1 }, 9, 5, 3>(&t, r, src, &g, out)
                    }
                    (_, 1) => self.row_tiles::<1, 1, { WIDE_TILE[0] }, { WIDE_TILE[0] + 2 }, 6, 4, 3>(&t, r, src, &g, out),
                    _ => self.row_tiles::<1, 2, { WIDE_TILE[1] }, { 2 * WIDE_TILE[1] + 1 }, 9, 5, 3>(&t, r, src, &g, out),
                }
            }
            o0 += n;
        }
        Ok(())
    }

    /// Output row `r` of the output channels of `t` (`NC` of them) at stride `S`
    /// ([`Self::forward_registers`]), in register tiles of `W` columns where
    /// [`RowGeometry::wide`] says so, then of 4, 2 and 1 for the rest of the row; `RUNW`,
    /// `RUN4`, `RUN2` and `RUN1` are those tiles' runs of columns, `S · (NP - 1) + 3`
    /// (checked by [`Self::register_tile`]).
    #[inline(always)]
    fn row_tiles<
        const NC: usize,
        const S: usize,
        const W: usize,
        const RUNW: usize,
        const RUN4: usize,
        const RUN2: usize,
        const RUN1: usize,
    >(
        &self,
        t: &Tile<'_>,
        r: usize,
        src: &[f32],
        g: &RowGeometry,
        out: &mut [f32],
    ) {
        let mut c = 0;
        while g.wide && c + W <= g.wo {
            self.register_tile::<NC, W, S, RUNW>(t, r, c, src, g, out);
            c += W;
        }
        while c + 4 <= g.wo {
            self.register_tile::<NC, 4, S, RUN4>(t, r, c, src, g, out);
            c += 4;
        }
        while c + 2 <= g.wo {
            self.register_tile::<NC, 2, S, RUN2>(t, r, c, src, g, out);
            c += 2;
        }
        if c < g.wo {
            self.register_tile::<NC, 1, S, RUN1>(t, r, c, src, g, out);
        }
    }

    /// The output channels of `t` (`NC` of them) at columns `c0 .. c0 + NP` of output row
    /// `r` at stride `S`, reading runs of `RUN = S · (NP - 1) + 3` columns of `src`'s
    /// planes: each sum starts at its bias and adds the input channels in order, each
    /// one's 9 taps row-major, with separate multiplies and adds. A tile whose runs leave
    /// the planes (the input's border, read directly) stages them with zeros outside.
    #[inline(always)]
    fn register_tile<const NC: usize, const NP: usize, const S: usize, const RUN: usize>(
        &self,
        t: &Tile<'_>,
        r: usize,
        c0: usize,
        src: &[f32],
        g: &RowGeometry,
        out: &mut [f32],
    ) {
        const { assert!(RUN == S * (NP - 1) + 3) };
        let mut s = [[0.0f32; NP]; NC];
        for (sn, &b) in s.iter_mut().zip(&t.bias) {
            *sn = [b; NP];
        }
        let plane = g.rows * g.cols;
        // The tile's first row and column in the planes (may be -1 when reading directly).
        let (row0, col0) = ((S * r) as isize - g.shift, (S * c0) as isize - g.shift);
        let inside =
            row0 >= 0 && row0 as usize + 3 <= g.rows && col0 >= 0 && col0 as usize + RUN <= g.cols;
        debug_assert!(src.len() >= self.c_in * plane && t.weights.len() == self.c_in * 9 * NC);
        if inside {
            let first = row0 as usize * g.cols + col0 as usize;
            let (mut x, mut w) = (src.as_ptr(), t.weights.as_ptr());
            for _ in 0..self.c_in {
                // SAFETY: `inside` puts the three runs, `first + k · cols .. + RUN` for k <
                // 3, inside rows `row0 .. row0 + 3` of a plane (`(row0 + 3) · cols <=
                // plane`); `x` starts plane `ci < c_in` of `src`, which holds `c_in`
                // planes, and `w` the `9 NC` weights of channel `ci` of the block's
                // `c_in · 9 · NC` ([`RowGeometry::check`], [`Tile`]). The pointers move by
                // one plane and one channel's weights a channel, never past the end of
                // their buffers but for the last step, which is not read.
                unsafe {
                    let row = |k: usize| &*x.add(first + k * g.cols).cast::<[f32; RUN]>();
                    let taps = |k: usize| core::slice::from_raw_parts(w.add(3 * NC * k), 3 * NC);
                    // The three rows written out: LLVM keeps a loop over them rolled, which
                    // costs a sixth more instructions on the Cortex-M.
                    tile_row::<NC, NP, S, RUN>(&mut s, row(0), taps(0));
                    tile_row::<NC, NP, S, RUN>(&mut s, row(1), taps(1));
                    tile_row::<NC, NP, S, RUN>(&mut s, row(2), taps(2));
                    x = x.wrapping_add(plane);
                    w = w.wrapping_add(9 * NC);
                }
            }
        } else {
            let weights = t.weights.chunks_exact(9 * NC);
            for (p, w) in src.chunks_exact(plane).zip(weights) {
                let mut x = [[0.0f32; RUN]; 3];
                for (k, xk) in x.iter_mut().enumerate() {
                    let ir = row0 + k as isize;
                    if ir < 0 || ir as usize >= g.rows {
                        continue;
                    }
                    let row = &p[ir as usize * g.cols..][..g.cols];
                    for (j, v) in xk.iter_mut().enumerate() {
                        let ic = col0 + j as isize;
                        if ic >= 0 && (ic as usize) < g.cols {
                            *v = row[ic as usize];
                        }
                    }
                }
                for (xk, wk) in x.iter().zip(w.chunks_exact(3 * NC)) {
                    tile_row::<NC, NP, S, RUN>(&mut s, xk, wk);
                }
            }
        }
        let at = t.o0 * g.out_plane + g.out_first + r * g.out_cols + c0;
        debug_assert!(r < g.ho && c0 + NP <= g.wo && t.o0 + NC <= self.c_out);
        debug_assert!(out.len() >= self.c_out * g.out_plane);
        let dst = out.as_mut_ptr();
        for (n, sn) in s.iter().enumerate() {
            for (p, &v) in sn.iter().enumerate() {
                // SAFETY: output `(r, c0 + p)` of channel `o0 + n` lies in that channel's
                // plane (`r < ho`, `c0 + p < wo`: `out_first + (ho - 1) · out_cols + wo <=
                // out_plane`), and `out` holds all `c_out` planes (`RowGeometry::check`).
                unsafe {
                    *dst.add(at + n * g.out_plane + p) = if g.relu && v < 0.0 { 0.0 } else { v };
                }
            }
        }
    }

    /// Grid positions `q0 .. q0 + positions` of output channels `o0 .. o0 + N` (written to
    /// the stage from its start), in as few tiles of at most `V` vectors as cover them,
    /// balanced (5 vectors at `V = 4`: tiles of 3 and 2, not 4
    /// and 1, whose lone vector would pay a tile's overhead for `L` positions).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    #[cfg_attr(target_arch = "arm", allow(dead_code))]
    fn tiles<const L: usize, const N: usize, const V: usize>(
        &self,
        o0: usize,
        q0: usize,
        positions: usize,
        packed: &[f32],
        planes: &[f32],
        g: &ConvGrid,
        taps: &[usize; 9],
        stage: &mut [f32],
    ) {
        let mut q = 0;
        for v in balanced_tiles(positions.div_ceil(L), V) {
            let at = (o0, q0 + q, q);
            match v {
                1 => self.tile::<L, N, 1>(at, packed, planes, g, taps, stage),
                2 if V >= 2 => self.tile::<L, N, 2>(at, packed, planes, g, taps, stage),
                3 if V >= 3 => self.tile::<L, N, 3>(at, packed, planes, g, taps, stage),
                _ => self.tile::<L, N, V>(at, packed, planes, g, taps, stage),
            }
            q += v * L;
        }
    }

    /// [`tiles`](Self::tiles) of 4 channels × up to 2 vectors of 8 by
    /// [`tile_avx2`](Self::tile_avx2) (callable only where AVX2 is enabled).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn tiles_avx2(
        &self,
        o0: usize,
        q0: usize,
        positions: usize,
        packed: &[f32],
        planes: &[f32],
        g: &ConvGrid,
        taps: &[usize; 9],
        stage: &mut [f32],
    ) {
        // Two vectors a tile at most: three (12 sums, 3 inputs, a weight and a product)
        // spill from the 16 registers, 10-25 % slower (`bench --layers`).
        let mut q = 0;
        for v in balanced_tiles(positions.div_ceil(8), 2) {
            let at = (o0, q0 + q, q);
            if v == 1 {
                self.tile_avx2::<1>(at, packed, planes, g, taps, stage);
            } else {
                self.tile_avx2::<2>(at, packed, planes, g, taps, stage);
            }
            q += v * 8;
        }
    }

    /// [`tile`](Self::tile) for 4 channels × `V` vectors of 8 in AVX2 registers: the same
    /// products added in the same order (separate multiply and add, no FMA), so the same
    /// bits, but every read through a pointer checked once for the whole tile instead of a
    /// bounds check per tap (the generic tile spent about as many instructions on index
    /// arithmetic and checks as on multiply-adds). A tile whose reads would leave the
    /// buffers (never, for the sizes `forward_with` gives) runs the generic one.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    fn tile_avx2<const V: usize>(
        &self,
        (o0, q0, at): (usize, usize, usize),
        packed: &[f32],
        planes: &[f32],
        g: &ConvGrid,
        taps: &[usize; 9],
        stage: &mut [f32],
    ) {
        use core::arch::x86_64::*;
        const N: usize = 4;
        let channel = g.phases_len();
        let reach = taps.iter().copied().max().unwrap_or(0) + V * 8;
        let fits = self.c_in > 0
            && (self.c_in - 1) * channel + q0 + reach <= planes.len()
            && (self.c_in - 1) * 9 * self.c_out + 8 * self.c_out + o0 + N <= packed.len()
            && (N - 1) * g.stage_len() + at + V * 8 <= stage.len();
        if !fits {
            return self.tile::<8, N, V>((o0, q0, at), packed, planes, g, taps, stage);
        }
        let mut acc = [[_mm256_setzero_ps(); V]; N];
        for (n, a) in acc.iter_mut().enumerate() {
            *a = [_mm256_set1_ps(self.bias.at(o0 + n)); V];
        }
        let (pp, wp) = (planes.as_ptr(), packed.as_ptr());
        for ci in 0..self.c_in {
            // SAFETY: `fits`: every plane read below ends at or before
            // (c_in - 1) channel + q0 + max tap + V 8 <= planes.len(), every weight read at
            // or before (c_in - 1) 9 c_out + 8 c_out + o0 + N <= packed.len().
            unsafe {
                let p = pp.add(ci * channel + q0);
                let w = wp.add(ci * 9 * self.c_out + o0);
                for (k, &tap) in taps.iter().enumerate() {
                    let src = p.add(tap);
                    let mut x = [_mm256_setzero_ps(); V];
                    for (v, xv) in x.iter_mut().enumerate() {
                        *xv = _mm256_loadu_ps(src.add(8 * v));
                    }
                    let wk = w.add(k * self.c_out);
                    for (n, a) in acc.iter_mut().enumerate() {
                        let wv = _mm256_broadcast_ss(&*wk.add(n));
                        for (av, &xv) in a.iter_mut().zip(&x) {
                            *av = _mm256_add_ps(*av, _mm256_mul_ps(wv, xv));
                        }
                    }
                }
            }
        }
        for (n, a) in acc.iter().enumerate() {
            for (v, &av) in a.iter().enumerate() {
                // SAFETY: `fits`: n stage_len + at + 8 v + 8 <= stage.len().
                unsafe {
                    _mm256_storeu_ps(stage.as_mut_ptr().add(n * g.stage_len() + at + 8 * v), av)
                };
            }
        }
    }

    /// Output channels `o0 .. o0 + N` at grid positions `q0 .. q0 + V·L`, accumulated in
    /// registers (`acc[n][v]` is one vector) and written to the stage at `at`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    #[cfg_attr(target_arch = "arm", allow(dead_code))]
    fn tile<const L: usize, const N: usize, const V: usize>(
        &self,
        (o0, q0, at): (usize, usize, usize),
        packed: &[f32],
        planes: &[f32],
        g: &ConvGrid,
        taps: &[usize; 9],
        stage: &mut [f32],
    ) {
        let channel = g.phases_len();
        let mut acc = [[[0.0f32; L]; V]; N];
        for (n, a) in acc.iter_mut().enumerate() {
            *a = [[self.bias.at(o0 + n); L]; V];
        }
        for ci in 0..self.c_in {
            let base = ci * channel + q0;
            let w = &packed[ci * 9 * self.c_out + o0..];
            for (k, &tap) in taps.iter().enumerate() {
                let src = &planes[base + tap..][..V * L];
                let mut x = [[0.0f32; L]; V];
                for (xv, sv) in x.iter_mut().zip(src.chunks_exact(L)) {
                    xv.copy_from_slice(sv);
                }
                let mut wk = [0.0f32; N];
                wk.copy_from_slice(&w[k * self.c_out..][..N]);
                for n in 0..N {
                    for v in 0..V {
                        for l in 0..L {
                            acc[n][v][l] += wk[n] * x[v][l];
                        }
                    }
                }
            }
        }
        for (n, a) in acc.iter().enumerate() {
            let dst = &mut stage[n * g.stage_len() + at..][..V * L];
            for (d, av) in dst.chunks_exact_mut(L).zip(a) {
                d.copy_from_slice(av);
            }
        }
    }
}

/// One padded input row's three taps of a register tile ([`Conv3x3::register_tile`]):
/// `v` is the run of padded columns the tile's `NP` outputs read at stride `S` (output
/// `p`'s tap `kc` is `v[S · p + kc]`), `w` the row's 3 taps × `NC` weights.
#[inline(always)]
fn tile_row<const NC: usize, const NP: usize, const S: usize, const RUN: usize>(
    s: &mut [[f32; NP]; NC],
    v: &[f32; RUN],
    w: &[f32],
) {
    for (kc, wk) in w.chunks_exact(NC).enumerate() {
        for (sn, &wn) in s.iter_mut().zip(wk) {
            for (p, sp) in sn.iter_mut().enumerate() {
                *sp += wn * v[S * p + kc];
            }
        }
    }
}

/// The channels of the weight block of [`Conv3x3::pack_blocks`] that starts at output
/// channel `o0` of `c_out`: [`CONV_CHANNELS`] while that many remain, then one.
fn block_channels(o0: usize, c_out: usize) -> usize {
    if o0 + CONV_CHANNELS <= c_out {
        CONV_CHANNELS
    } else {
        1
    }
}

/// Columns of one output row a tile of [`Conv3x3::forward_channels_avx512`] covers: 8
/// vectors of 16 sums, a vector of weights and a broadcast input in flight.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
const CHANNEL_TILE: usize = 8;

/// The largest output (positions) for which AVX-512F runs a layer whose channels fill
/// vectors of 16 on channel vectors ([`Conv3x3::forward_channels_avx512`]) when neither
/// row tiles nor row pairs take it (rows of fewer than 16 columns other than the pairs'
/// 8: no shipped layer since those two; before them the late layers, where vectors of
/// positions reached about half the channel vectors' speed).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
const CHANNEL_VECTOR_POSITIONS: usize = 256;

/// The strides of [`channel_tile_avx512`]'s reads.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[derive(Debug, Clone, Copy)]
struct ChannelSteps {
    /// Values of a padded plane.
    plane: usize,
    /// Columns of a padded plane.
    cols: usize,
    /// The convolution's stride.
    stride: usize,
    /// Input channels (planes).
    c_in: usize,
    /// Output channels (the weights' innermost dimension).
    c_out: usize,
}

/// `n <= CHANNEL_TILE` columns × 16 output channels of one output row: `x` is the tile's
/// first tap in the first padded plane, `w` the first of its 16 channels' weights in the
/// packed layout (`[(ci · 9 + k) · c_out + o]`); `sums[p]` receives column `p`'s 16 sums
/// (bias, then every input channel's 9 taps row-major, separate multiplies and adds).
///
/// # Safety
/// AVX-512F must be available, and every read must be in bounds: for ci < c_in, kr, kc <
/// 3 and p < n, `x + ci · plane + kr · cols + stride · p + kc` and the 16 values at
/// `w + (ci · 9 + kr · 3 + kc) · c_out`.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "avx512f")]
unsafe fn channel_tile_avx512(
    bias: &[f32; 16],
    x: *const f32,
    w: *const f32,
    st: ChannelSteps,
    n: usize,
    sums: &mut [[f32; 16]; CHANNEL_TILE],
) {
    use core::arch::x86_64::{
        _mm512_add_ps, _mm512_loadu_ps, _mm512_mul_ps, _mm512_set1_ps, _mm512_storeu_ps,
    };
    // SAFETY: the caller guarantees the feature and the bounds (this function's contract).
    unsafe {
        let b = _mm512_loadu_ps(bias.as_ptr());
        let mut acc = [b; CHANNEL_TILE];
        for ci in 0..st.c_in {
            let xc = x.add(ci * st.plane);
            let wc = w.add(ci * 9 * st.c_out);
            for kr in 0..3 {
                let xr = xc.add(kr * st.cols);
                for kc in 0..3 {
                    let wk = _mm512_loadu_ps(wc.add((kr * 3 + kc) * st.c_out));
                    let xk = xr.add(kc);
                    if n == CHANNEL_TILE {
                        for (p, a) in acc.iter_mut().enumerate() {
                            let v = _mm512_set1_ps(*xk.add(st.stride * p));
                            *a = _mm512_add_ps(*a, _mm512_mul_ps(wk, v));
                        }
                    } else {
                        for (p, a) in acc.iter_mut().enumerate().take(n) {
                            let v = _mm512_set1_ps(*xk.add(st.stride * p));
                            *a = _mm512_add_ps(*a, _mm512_mul_ps(wk, v));
                        }
                    }
                }
            }
        }
        for (s, a) in sums.iter_mut().zip(&acc).take(n) {
            _mm512_storeu_ps(s.as_mut_ptr(), *a);
        }
    }
}

/// The vector counts of the fewest tiles of at most `most` vectors that cover `vectors`,
/// balanced (5 at `most = 4`: 3 and 2, not 4 and 1); none for no vectors.
#[cfg_attr(target_arch = "arm", allow(dead_code))]
fn balanced_tiles(vectors: usize, most: usize) -> impl Iterator<Item = usize> {
    let n = vectors.div_ceil(most.max(1));
    let (base, extra) = (
        vectors.checked_div(n).unwrap_or(0),
        vectors.checked_rem(n).unwrap_or(0),
    );
    (0..n).map(move |t| base + usize::from(t < extra))
}

/// Splits the pairs of `src` (`2 n` values) into `even[j] = src[2 j]` and `odd[j] =
/// src[2 j + 1]` (`n` values each; named for the source's columns): a stride-2 phase row
/// of [`ConvGrid::fill`]. Extra values of the longer slices are left alone.
#[cfg_attr(target_arch = "arm", allow(dead_code))]
fn split_pairs(src: &[f32], even: &mut [f32], odd: &mut [f32]) {
    for ((e, o), p) in even.iter_mut().zip(odd.iter_mut()).zip(src.chunks_exact(2)) {
        *e = p[0];
        *o = p[1];
    }
}

/// The sizes [`row_tile_avx512`] reads and writes with, the same for every tile of a
/// layer.
#[cfg(any(
    all(feature = "std", target_arch = "x86_64"),
    all(target_arch = "wasm32", target_feature = "simd128")
))]
#[derive(Debug, Clone, Copy)]
struct RowSteps {
    /// Values of an input plane (`height · width`).
    plane: usize,
    /// Input rows.
    #[cfg_attr(not(all(feature = "std", target_arch = "x86_64")), allow(dead_code))]
    height: usize,
    /// Input columns.
    width: usize,
    /// Input channels.
    c_in: usize,
    /// Output channels (the packed weights' innermost dimension).
    c_out: usize,
    /// Values of an output plane.
    plane_out: usize,
    /// Output columns.
    wo: usize,
    /// Whether the outputs go through ReLU.
    relu: bool,
}

/// The output columns of [`Conv3x3::forward_pairs_avx512`]'s layers: two output rows
/// fill a vector of 16.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
const PAIR_COLUMNS: usize = 8;

/// One tile of [`Conv3x3::forward_pairs_avx512`]: output channels `o0 .. o0 + N` at
/// output rows `r` and `r + 1` (lanes 0–7 and 8–15; the second where `store` has its
/// lanes) of a stride-`S` convolution with 8 output columns on input rows of `8 S`,
/// from the CHW input `x` and the packed weights `w` with the biases `bias[..N]`, into
/// the CHW output `y`.
///
/// # Safety
/// AVX-512F must be available; `x` holds `c_in · height · width` values (`width = 8 S`),
/// `w` the packed weights of `c_out >= o0 + N` channels, `y` `c_out · plane_out` values
/// with rows `r` (and `r + 1` where stored) of its 8-column planes, and `N` must divide
/// into `c_out` from `o0`.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "avx512f")]
unsafe fn pair_tile_avx512<const S: usize, const N: usize>(
    bias: &[f32; 16],
    store: u16,
    x: *const f32,
    w: *const f32,
    st: RowSteps,
    at: RowTile,
    y: *mut f32,
) {
    use core::arch::x86_64::{
        _mm512_add_ps, _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps, _mm512_maskz_permutex2var_ps,
        _mm512_max_ps, _mm512_mul_ps, _mm512_permutex2var_ps, _mm512_set_epi32, _mm512_set1_ps,
        _mm512_setzero_ps,
    };
    // SAFETY: the caller guarantees the feature and the bounds (this function's
    // contract); masked-off lanes are neither read nor written.
    unsafe {
        let zero = _mm512_setzero_ps();
        // Stride 2: lanes 0–7 from the first row (a), 8–15 from the second (b, indices
        // 16–31): tap 0 reads columns -1, 1, …, 13 (lanes 0 and 8 are the padding), tap
        // 1 columns 0, 2, …, 14, tap 2 columns 1, 3, …, 15.
        let tap0 = _mm512_set_epi32(29, 27, 25, 23, 21, 19, 17, 0, 13, 11, 9, 7, 5, 3, 1, 0);
        let tap1 = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
        let tap2 = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
        let mut acc = [zero; N];
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = _mm512_set1_ps(b);
        }
        let inside = |row: isize| row >= 0 && (row as usize) < st.height;
        for ci in 0..st.c_in {
            let xc = x.wrapping_add(ci * st.plane);
            let wc = w.add(ci * 9 * st.c_out + at.o0);
            for kr in 0..3 {
                // The two output rows' input rows for this tap row.
                let (r0, r1) = if S == 1 {
                    ((at.r + kr) as isize - 1, (at.r + kr) as isize)
                } else {
                    ((2 * at.r + kr) as isize - 1, (2 * at.r + kr) as isize + 1)
                };
                let rows = (u16::from(inside(r0)) * 0x00ff) | (u16::from(inside(r1)) * 0xff00);
                let taps = if S == 1 {
                    // Lanes l read input column (l mod 8) + kc - 1 of row r0 + l / 8: one
                    // run from row r0, column kc - 1.
                    let at0 = xc.wrapping_offset(r0 * st.width as isize);
                    [
                        _mm512_maskz_loadu_ps(rows & 0xfefe, at0.wrapping_offset(-1)),
                        _mm512_maskz_loadu_ps(rows, at0),
                        _mm512_maskz_loadu_ps(rows & 0x7f7f, at0.wrapping_offset(1)),
                    ]
                } else {
                    let a = _mm512_maskz_loadu_ps(
                        if inside(r0) { 0xffff } else { 0 },
                        xc.wrapping_offset(r0 * st.width as isize),
                    );
                    let b = _mm512_maskz_loadu_ps(
                        if inside(r1) { 0xffff } else { 0 },
                        xc.wrapping_offset(r1 * st.width as isize),
                    );
                    [
                        _mm512_maskz_permutex2var_ps(0xfefe, a, tap0, b),
                        _mm512_permutex2var_ps(a, tap1, b),
                        _mm512_permutex2var_ps(a, tap2, b),
                    ]
                };
                let wr = wc.add(kr * 3 * st.c_out);
                for (kc, t) in taps.iter().enumerate() {
                    for (n, a) in acc.iter_mut().enumerate() {
                        let wn = _mm512_set1_ps(*wr.add(kc * st.c_out + n));
                        *a = _mm512_add_ps(*a, _mm512_mul_ps(wn, *t));
                    }
                }
            }
        }
        for (n, &a) in acc.iter().enumerate() {
            let dst = y.add((at.o0 + n) * st.plane_out + at.r * st.wo);
            let out = if st.relu { _mm512_max_ps(zero, a) } else { a };
            _mm512_mask_storeu_ps(dst, store, out);
        }
    }
}

/// The lanes of the loads and stores of [`row_tile_avx512`]'s tiles at one run of
/// columns (the same on every output row).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[derive(Debug, Clone, Copy)]
struct RowMasks {
    /// Per vector, its 4 loads' lanes inside the input row. Stride 2: the loads start at
    /// input columns `2 (c0 + 16 v) + {-1, 15, 1, 17}` (the pair from -1 holds taps 0 —
    /// its even lanes — and 1, the pair from +1 tap 2); stride 1: `c0 + 16 v + {-1, 0,
    /// 1}`, taps 0, 1 and 2 (the fourth unused).
    loads: [[u16; 4]; 4],
    /// Per vector, its lanes inside the run's `cols` columns.
    stores: [u16; 4],
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
impl RowMasks {
    /// The masks of the `cols <= 64` output columns from `c0` at `stride` (1 or 2) on
    /// input rows of `width`.
    fn new(stride: usize, c0: usize, cols: usize, width: usize) -> Self {
        let starts: [isize; 4] = if stride == 2 {
            [-1, 15, 1, 17]
        } else {
            [-1, 0, 1, 0]
        };
        let mut m = Self {
            loads: [[0; 4]; 4],
            stores: [0; 4],
        };
        for v in 0..4 {
            let base = (stride * (c0 + 16 * v)) as isize;
            for (mi, d) in m.loads[v].iter_mut().zip(starts) {
                *mi = lane_mask(base + d, width);
            }
            m.stores[v] = lane_mask(0, cols.saturating_sub(16 * v).min(16));
        }
        m
    }
}

/// Where one tile of [`row_tile_avx512`] sits: output channels from `o0`, output row
/// `r`, columns from `c0` (as many as its [`RowMasks`] store).
#[cfg(any(
    all(feature = "std", target_arch = "x86_64"),
    all(target_arch = "wasm32", target_feature = "simd128")
))]
#[derive(Debug, Clone, Copy)]
struct RowTile {
    o0: usize,
    r: usize,
    c0: usize,
}

/// The lanes of a 16-value load from column `start` (may be negative) of a row of
/// `width` values that fall inside the row.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
fn lane_mask(start: isize, width: usize) -> u16 {
    let lo = (-start).clamp(0, 16);
    let hi = (width as isize - start).clamp(0, 16);
    if hi <= lo {
        0
    } else {
        // Bits lo .. hi.
        ((((1u32 << hi) - 1) & !((1u32 << lo) - 1)) & 0xffff) as u16
    }
}

/// One tile of [`Conv3x3::forward_rows_avx512`]: output channels `o0 .. o0 + N` at
/// columns `c0 .. c0 + cols` (`cols <= 16 V`, the lanes of `masks.stores`) of output row
/// `r` of a stride-`S` (1 or 2) convolution, from the CHW input `x` and the packed
/// weights `w` (`[(ci · 9 + k) · c_out + o]`) with the channels' biases `bias[..N]`, into
/// the CHW output `y`; `masks` is [`RowMasks::new`] of the tile's columns.
///
/// # Safety
/// AVX-512F must be available; `x` holds `c_in · height · width` values, `w` the packed
/// weights of `c_out >= o0 + N` channels, `y` `c_out · plane_out` values with `r` a row
/// and `c0 + cols <= wo` columns of its planes, and `N` must divide into `c_out` from
/// `o0`.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "avx512f")]
unsafe fn row_tile_avx512<const S: usize, const N: usize, const V: usize>(
    bias: &[f32; 16],
    masks: &RowMasks,
    x: *const f32,
    w: *const f32,
    st: RowSteps,
    at: RowTile,
    y: *mut f32,
) {
    use core::arch::x86_64::{
        _mm512_add_ps, _mm512_alignr_epi32, _mm512_castps_si512, _mm512_castsi512_ps,
        _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps, _mm512_max_ps, _mm512_mul_ps,
        _mm512_permutex2var_ps, _mm512_set_epi32, _mm512_set1_ps, _mm512_setzero_ps,
    };
    // SAFETY: the caller guarantees the feature and the bounds (this function's
    // contract); masked-off lanes are neither read nor written.
    unsafe {
        let even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
        let odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
        let zero = _mm512_setzero_ps();
        let mut acc = [[zero; V]; N];
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = [_mm512_set1_ps(b); V];
        }
        for ci in 0..st.c_in {
            let xc = x.wrapping_add(ci * st.plane);
            let wc = w.add(ci * 9 * st.c_out + at.o0);
            for kr in 0..3 {
                let row = (S * at.r + kr) as isize - 1;
                let mut taps = [[zero; 3]; V];
                if row >= 0 && (row as usize) < st.height {
                    let xr = xc.wrapping_add(row as usize * st.width);
                    for (v, t) in taps.iter_mut().enumerate() {
                        let base = (S * (at.c0 + 16 * v)) as isize;
                        let m = masks.loads[v];
                        if S == 1 {
                            *t = [
                                _mm512_maskz_loadu_ps(m[0], xr.wrapping_offset(base - 1)),
                                _mm512_maskz_loadu_ps(m[1], xr.wrapping_offset(base)),
                                _mm512_maskz_loadu_ps(m[2], xr.wrapping_offset(base + 1)),
                            ];
                            continue;
                        }
                        let a = _mm512_maskz_loadu_ps(m[0], xr.wrapping_offset(base - 1));
                        let b = _mm512_maskz_loadu_ps(m[1], xr.wrapping_offset(base + 15));
                        t[0] = _mm512_permutex2var_ps(a, even, b);
                        t[1] = _mm512_permutex2var_ps(a, odd, b);
                    }
                    if S == 2 {
                        // Tap 2's columns 2c + 1 are tap 0's 2c - 1 one lane on: each
                        // vector's but the last is tap 0's shifted by a lane with the next
                        // vector's first (one `valignd` instead of two loads and a
                        // permute); the last loads its own.
                        for v in 0..V {
                            taps[v][2] = if v + 1 < V {
                                _mm512_castsi512_ps(_mm512_alignr_epi32::<1>(
                                    _mm512_castps_si512(taps[v + 1][0]),
                                    _mm512_castps_si512(taps[v][0]),
                                ))
                            } else {
                                let base = (S * (at.c0 + 16 * v)) as isize;
                                let m = masks.loads[v];
                                let a2 = _mm512_maskz_loadu_ps(m[2], xr.wrapping_offset(base + 1));
                                let b2 = _mm512_maskz_loadu_ps(m[3], xr.wrapping_offset(base + 17));
                                _mm512_permutex2var_ps(a2, even, b2)
                            };
                        }
                    }
                }
                let wr = wc.add(kr * 3 * st.c_out);
                for kc in 0..3 {
                    for (n, a) in acc.iter_mut().enumerate() {
                        let wn = _mm512_set1_ps(*wr.add(kc * st.c_out + n));
                        for (av, t) in a.iter_mut().zip(&taps) {
                            *av = _mm512_add_ps(*av, _mm512_mul_ps(wn, t[kc]));
                        }
                    }
                }
            }
        }
        for (n, a) in acc.iter().enumerate() {
            let dst = y.add((at.o0 + n) * st.plane_out + at.r * st.wo + at.c0);
            for (v, &av) in a.iter().enumerate() {
                let out = if st.relu { _mm512_max_ps(zero, av) } else { av };
                _mm512_mask_storeu_ps(dst.add(16 * v), masks.stores[v], out);
            }
        }
    }
}

/// The most output channels of a layer [`Conv3x3::forward_direct_avx2`] takes (one or
/// two blocks of 4): with more blocks sharing it, the padded copy of
/// [`Conv3x3::forward_rows_avx2`] costs less than the direct tiles' shuffles.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
const DIRECT_AVX2_CHANNELS: usize = 8;

/// One tile of [`Conv3x3::forward_direct_avx2`]: output channels `o0 .. o0 + 4` at the
/// `V` vectors `at` (`(row, first column)` of the output, 8 columns each) of a stride-`S`
/// (1 or 2) convolution, from the CHW input `x` (rows outside it are zero vectors, read
/// from the zero row `z` at stride 1),
/// the weights `w` packed in blocks of 4 channels ([`Conv3x3::pack_blocks`]) and the
/// channels' biases, into the CHW output `y`. `LEFT`: the first vector starts its row
/// (input column −1 masked off); `RIGHT`: the last vector ends it (the input column
/// past the row masked off); `ROWS`: every vector is a whole row (both).
///
/// # Safety
/// AVX2 must be available; `x` holds `c_in · height · width` values (`width = S · wo`),
/// `z` `width` zeros, `w` the block-packed weights of `c_out >= o0 + 4` channels and `y`
/// `c_out · plane_out` values; every vector's row is `< ho` and its column `+ 8 <= wo`,
/// and the flags are as the vectors are.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn direct_tile_avx2<
    const S: usize,
    const V: usize,
    const LEFT: bool,
    const RIGHT: bool,
    const ROWS: bool,
>(
    bias: &[f32; 4],
    x: *const f32,
    z: *const f32,
    w: *const f32,
    st: RowSteps,
    o0: usize,
    at: [(usize, usize); V],
    y: *mut f32,
) {
    use core::arch::x86_64::{
        _mm256_add_ps, _mm256_broadcast_ss, _mm256_castpd_ps, _mm256_castps_pd, _mm256_loadu_ps,
        _mm256_maskload_ps, _mm256_max_ps, _mm256_mul_ps, _mm256_permute4x64_pd, _mm256_set1_ps,
        _mm256_setr_epi32, _mm256_setzero_ps, _mm256_shuffle_ps, _mm256_storeu_ps,
    };
    // SAFETY: the caller guarantees the feature and the bounds (this function's
    // contract); masked-off lanes are not read.
    unsafe {
        let zero = _mm256_setzero_ps();
        let mut acc = [[zero; V]; 4];
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = [_mm256_set1_ps(b); V];
        }
        let left = |v: usize| LEFT && (ROWS || v == 0);
        let right = |v: usize| RIGHT && (ROWS || v + 1 == V);
        // Lanes 1..8 (column -1 off) and 0..7 (the column past the row off).
        let no_first = || _mm256_setr_epi32(0, -1, -1, -1, -1, -1, -1, -1);
        let no_last = || _mm256_setr_epi32(-1, -1, -1, -1, -1, -1, -1, 0);
        let wc0 = w.add(o0 * st.c_in * 9);
        for ci in 0..st.c_in {
            let xc = x.add(ci * st.plane);
            let wc = wc0.add(ci * 36);
            for kr in 0..3 {
                // Each vector's input row, if inside the input (the same for every vector
                // of a tile on one row), and its column S·c there.
                let inside = |v: usize| {
                    let row = (S * at[if ROWS { v } else { 0 }].0 + kr) as isize - 1;
                    (row >= 0 && (row as usize) < st.height).then_some(row as usize)
                };
                let q = |v: usize, row: usize| xc.add(row * st.width + S * at[v].1);
                if S == 1 {
                    // A row outside the input reads the zero row (a select instead of a
                    // branch per tap: 5.1 against 3.9 µs on the student's 8 × 8 layer).
                    let q: [*const f32; V] = core::array::from_fn(|v| match inside(v) {
                        Some(row) => q(v, row),
                        None => z.add(at[v].1),
                    });
                    for kc in 0..3 {
                        let xs: [_; V] = core::array::from_fn(|v| match kc {
                            0 if left(v) => _mm256_maskload_ps(q[v].wrapping_sub(1), no_first()),
                            0 => _mm256_loadu_ps(q[v].sub(1)),
                            1 => _mm256_loadu_ps(q[v]),
                            _ if right(v) => _mm256_maskload_ps(q[v].add(1), no_last()),
                            _ => _mm256_loadu_ps(q[v].add(1)),
                        });
                        for (n, a) in acc.iter_mut().enumerate() {
                            let wn = _mm256_broadcast_ss(&*wc.add((3 * kr + kc) * 4 + n));
                            for (av, &xv) in a.iter_mut().zip(&xs) {
                                *av = _mm256_add_ps(*av, _mm256_mul_ps(wn, xv));
                            }
                        }
                    }
                    continue;
                }
                // Stride 2: columns 2c - 1 .. 2c + 15 and 2c + 1 .. 2c + 17 of output
                // column c, from column 2c (column -1 formed by a wrapping offset and
                // only read through its mask).
                let taps: [[_; 3]; V] = core::array::from_fn(|v| {
                    let Some(row) = inside(v) else {
                        return [zero; 3];
                    };
                    let q = q(v, row);
                    let a = if left(v) {
                        _mm256_maskload_ps(q.wrapping_sub(1), no_first())
                    } else {
                        _mm256_loadu_ps(q.sub(1))
                    };
                    let b = _mm256_loadu_ps(q.add(7));
                    let a2 = _mm256_loadu_ps(q.add(1));
                    let b2 = if right(v) {
                        _mm256_maskload_ps(q.add(9), no_last())
                    } else {
                        _mm256_loadu_ps(q.add(9))
                    };
                    [
                        _mm256_shuffle_ps::<0x88>(a, b),
                        _mm256_shuffle_ps::<0xDD>(a, b),
                        _mm256_shuffle_ps::<0x88>(a2, b2),
                    ]
                });
                for kc in 0..3 {
                    for (n, a) in acc.iter_mut().enumerate() {
                        let wn = _mm256_broadcast_ss(&*wc.add((3 * kr + kc) * 4 + n));
                        for (av, t) in a.iter_mut().zip(&taps) {
                            *av = _mm256_add_ps(*av, _mm256_mul_ps(wn, t[kc]));
                        }
                    }
                }
            }
        }
        for (n, a) in acc.iter().enumerate() {
            let plane = y.add((o0 + n) * st.plane_out);
            for (&av, &(r, c)) in a.iter().zip(&at) {
                // Stride 2: lanes c, c+1, c+4, c+5, c+2, c+3, c+6, c+7 back in order.
                let ordered = if S == 1 {
                    av
                } else {
                    _mm256_castpd_ps(_mm256_permute4x64_pd::<0xD8>(_mm256_castps_pd(av)))
                };
                let out = if st.relu {
                    _mm256_max_ps(zero, ordered)
                } else {
                    ordered
                };
                _mm256_storeu_ps(plane.add(r * st.wo + c), out);
            }
        }
    }
}

/// The sizes [`row_tile_avx2`] reads and writes with, the same for every tile of a layer.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[derive(Debug, Clone, Copy)]
struct RowsAvx2 {
    /// Values of one input channel's phase rows ([`ConvGrid::phases_len`]).
    channel: usize,
    /// Columns of a phase row ([`ConvGrid`]'s `cols`).
    cols: usize,
    /// Input channels.
    c_in: usize,
    /// Values of an output plane.
    plane_out: usize,
    /// Whether the outputs go through ReLU.
    relu: bool,
}

/// One vector of a [`row_tile_avx2`]: up to 8 consecutive output columns of one row.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[derive(Debug, Clone, Copy)]
struct RowVector {
    /// Offset of its first tap `(0, 0)` in a channel's phase rows.
    grid: usize,
    /// Offset of its first output in an output plane.
    out: usize,
    /// Output columns it holds (1 to 8; the lanes after them are computed and dropped).
    lanes: usize,
}

/// One tile of [`Conv3x3::forward_rows_avx2`]: output channels `o0 .. o0 + 4` at the `V`
/// vectors `vecs` of a stride-`S` (1 or 2) convolution, from padded rows `x`
/// ([`ConvGrid::fill_rows_avx2`]) and the weights `w` packed in blocks of 4 channels
/// ([`Conv3x3::pack_blocks`]: the block from `o0 · c_in · 9`, `[ci][k][n]`) with the
/// channels' biases, into the CHW output `y`. Tap `(kr, kc)` of a vector is
/// `kr · S · cols` after its first at stride 1 plus `kc`, at stride 2 plus `0`, `cols`
/// (the odd phase) or `1`. Its 8 sums a channel and vector stay in registers (4 × 2 ×
/// 8, two inputs and a weight: 11 of the 16) over every input channel and tap, added in
/// the definition's order with separate multiplies and adds.
///
/// # Safety
/// AVX2 must be available; `x` holds `c_in` channels of `st.channel` values whose reads
/// (every vector's `grid` plus a tap offset plus 8) stay inside it, `w` the weights of
/// `c_out >= o0 + 4` channels packed in blocks, and `y` `c_out · plane_out` values with every
/// vector's `out + lanes <= plane_out`.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
unsafe fn row_tile_avx2<const S: usize, const V: usize>(
    bias: &[f32; 4],
    x: *const f32,
    w: *const f32,
    st: RowsAvx2,
    o0: usize,
    vecs: &[RowVector; V],
    y: *mut f32,
) {
    use core::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_broadcast_ss, _mm256_cmpgt_epi32, _mm256_loadu_ps,
        _mm256_maskstore_ps, _mm256_max_ps, _mm256_mul_ps, _mm256_set1_epi32, _mm256_set1_ps,
        _mm256_setr_epi32, _mm256_setzero_ps, _mm256_storeu_ps,
    };
    // SAFETY: the caller guarantees the feature and the bounds (this function's contract).
    unsafe {
        let zero = _mm256_setzero_ps();
        let mut acc = [[zero; V]; 4];
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = [_mm256_set1_ps(b); V];
        }
        let row = S * st.cols;
        // The offset of tap kc within a kernel row.
        let col = |kc: usize| {
            if S == 1 {
                kc
            } else {
                kc % 2 * st.cols + kc / 2
            }
        };
        let mut xc: [*const f32; V] = core::array::from_fn(|v| x.add(vecs[v].grid));
        // The block of channels o0 .. o0 + 4: `[ci][k][n]` from o0 · c_in · 9.
        let mut wc = w.add(o0 * st.c_in * 9);
        for _ in 0..st.c_in {
            for kr in 0..3 {
                for kc in 0..3 {
                    let mut xs: [__m256; V] = [zero; V];
                    for (xv, p) in xs.iter_mut().zip(&xc) {
                        *xv = _mm256_loadu_ps(p.add(kr * row + col(kc)));
                    }
                    for (n, a) in acc.iter_mut().enumerate() {
                        let wn = _mm256_broadcast_ss(&*wc.add((3 * kr + kc) * 4 + n));
                        for (av, &xv) in a.iter_mut().zip(&xs) {
                            *av = _mm256_add_ps(*av, _mm256_mul_ps(wn, xv));
                        }
                    }
                }
            }
            for p in xc.iter_mut() {
                *p = p.add(st.channel);
            }
            wc = wc.add(36);
        }
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        for (n, a) in acc.iter().enumerate() {
            let plane = y.add((o0 + n) * st.plane_out);
            for (&av, vec) in a.iter().zip(vecs) {
                // ReLU as `v < 0 → +0` (`max(0, v)` returns v for -0 and NaN).
                let out = if st.relu { _mm256_max_ps(zero, av) } else { av };
                let dst = plane.add(vec.out);
                if vec.lanes == 8 {
                    _mm256_storeu_ps(dst, out);
                } else {
                    let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(vec.lanes as i32), lane);
                    _mm256_maskstore_ps(dst, mask, out);
                }
            }
        }
    }
}

/// The padded input rows a band of [`Conv3x3::forward_rows_avx2`] copies and then runs
/// every block of output channels over, in bytes: about half of a 32 KB L1. Zen 3, `bench
/// --layers` and single layers: the teacher's 32 → 32 stride-2 and 16 → 32 stride-1
/// layers 5–7 % faster than with the whole input copied first; no gain with 4 blocks of
/// channels or fewer (the 4 → 16 stride-2 layer on 128² inputs 3–4 % slower), and the 64
/// → 64 one, whose 147 KB of weights each band would read again, 3 % slower.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
const ROW_BAND_BYTES: usize = 16 * 1024;

/// The fewest blocks of 4 output channels for which [`Conv3x3::forward_rows_avx2`]
/// copies its input in bands of [`ROW_BAND_BYTES`] (see there).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
const ROW_BAND_BLOCKS: usize = 8;

/// Values read past the last padded plane by [`Conv3x3::forward_rows_simd128`]'s tiles
/// (their stride-2 loads of the last row's last columns), kept as zeros.
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
const ROW_SLACK: usize = 8;

/// One tile of [`Conv3x3::forward_rows_simd128`]: output channels `at.o0 .. at.o0 + 4`
/// × columns `at.c0 .. at.c0 + 4 V` of row `at.r`, read from zero-padded planes (`st`'s
/// `height`, `width` and `plane` are the padded ones), at stride `S`.
///
/// # Safety
/// The caller guarantees the bounds ([`Conv3x3::forward_rows_simd128`]).
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
#[inline(always)]
unsafe fn row_tile_simd128<const S: usize, const V: usize>(
    bias: &[f32; 4],
    x: *const f32,
    w: *const f32,
    st: RowSteps,
    at: RowTile,
    y: *mut f32,
) {
    use core::arch::wasm32::{
        f32x4_add, f32x4_mul, f32x4_splat, i32x4_shuffle, v128, v128_load, v128_load32_splat,
    };
    // SAFETY: the caller guarantees the bounds (this function's contract).
    unsafe {
        let load = |p: *const f32| v128_load(p.cast::<v128>());
        let mut acc = [[f32x4_splat(0.0); V]; 4];
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = [f32x4_splat(b); V];
        }
        for ci in 0..st.c_in {
            let xc = x.add(ci * st.plane);
            let wc = w.add(ci * 9 * st.c_out + at.o0);
            for kr in 0..3 {
                let xr = xc.add((S * at.r + kr) * st.width + S * at.c0);
                let mut taps = [[f32x4_splat(0.0); 3]; V];
                for (v, t) in taps.iter_mut().enumerate() {
                    let p = xr.add(4 * S * v);
                    *t = if S == 1 {
                        [load(p), load(p.add(1)), load(p.add(2))]
                    } else {
                        let (a, b) = (load(p), load(p.add(4)));
                        let (a2, b2) = (load(p.add(2)), load(p.add(6)));
                        [
                            i32x4_shuffle::<0, 2, 4, 6>(a, b),
                            i32x4_shuffle::<1, 3, 5, 7>(a, b),
                            i32x4_shuffle::<0, 2, 4, 6>(a2, b2),
                        ]
                    };
                }
                let wr = wc.add(kr * 3 * st.c_out);
                for kc in 0..3 {
                    for (n, a) in acc.iter_mut().enumerate() {
                        let wn = v128_load32_splat(wr.add(kc * st.c_out + n).cast::<u32>());
                        for (av, t) in a.iter_mut().zip(&taps) {
                            *av = f32x4_add(*av, f32x4_mul(wn, t[kc]));
                        }
                    }
                }
            }
        }
        store_tile_simd128(&acc, st, at, y);
    }
}

/// Stores a SIMD128 row tile's sums `acc` (4 channels × `V` vectors of 4 columns) at
/// `at` of the CHW output `y`, through ReLU as `v < 0 → +0` where `st.relu`, like every
/// other path (-0 and NaN stay).
///
/// # Safety
/// `y` holds `c_out · plane_out` values with `at.o0 + 4 <= c_out`, `at.r < ho` and `at.c0
/// + 4 V <= wo`.
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
#[inline(always)]
unsafe fn store_tile_simd128<const V: usize>(
    acc: &[[core::arch::wasm32::v128; V]; 4],
    st: RowSteps,
    at: RowTile,
    y: *mut f32,
) {
    use core::arch::wasm32::{f32x4_lt, f32x4_splat, v128, v128_andnot, v128_store};
    let zero = f32x4_splat(0.0);
    for (n, a) in acc.iter().enumerate() {
        // SAFETY: the caller guarantees the bounds (this function's contract).
        unsafe {
            let dst = y.add((at.o0 + n) * st.plane_out + at.r * st.wo + at.c0);
            for (v, &av) in a.iter().enumerate() {
                let out = if st.relu {
                    v128_andnot(av, f32x4_lt(av, zero))
                } else {
                    av
                };
                v128_store(dst.add(4 * v).cast::<v128>(), out);
            }
        }
    }
}

/// One tile of [`Conv3x3::forward_direct_simd128`]: output channels `at.o0 .. at.o0 + 4`
/// × columns `at.c0 .. at.c0 + 4 V` of output row `at.r` of a stride-2 convolution, from
/// the CHW input `x` and the packed weights `w` (`[(ci · 9 + k) · c_out + o]`) with the
/// channels' biases, into the CHW output `y`.
///
/// # Safety
/// `x` holds `c_in · height · width` values with `width = 2 wo`, `w` the packed weights
/// of `c_out >= at.o0 + 4` channels, and `y` `c_out · plane_out` values with `at.c0 + 4 V
/// <= wo` and `at.r < ho`.
#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
#[inline(always)]
unsafe fn direct_tile_simd128<const V: usize>(
    bias: &[f32; 4],
    x: *const f32,
    w: *const f32,
    st: RowSteps,
    at: RowTile,
    y: *mut f32,
) {
    use core::arch::wasm32::{
        f32x4_add, f32x4_mul, f32x4_splat, i32x4_shuffle, v128, v128_load, v128_load32_splat,
    };
    // SAFETY: the caller guarantees the bounds (this function's contract).
    unsafe {
        let load = |p: *const f32| v128_load(p.cast::<v128>());
        let zero = f32x4_splat(0.0);
        let mut acc = [[zero; V]; 4];
        for (a, &b) in acc.iter_mut().zip(bias) {
            *a = [f32x4_splat(b); V];
        }
        for ci in 0..st.c_in {
            let xc = x.add(ci * st.plane);
            let wc = w.add(ci * 9 * st.c_out + at.o0);
            for kr in 0..3 {
                let row = (2 * at.r + kr) as isize - 1;
                let mut taps = [[zero; 3]; V];
                if row >= 0 && (row as usize) < st.height {
                    let xr = xc.add(row as usize * st.width + 2 * at.c0);
                    // Columns 2 c0 - 4 .. 2 c0: the last is tap 0 of column c0.
                    let mut prev = if at.c0 == 0 { zero } else { load(xr.sub(4)) };
                    for (v, t) in taps.iter_mut().enumerate() {
                        let (a, b) = (load(xr.add(8 * v)), load(xr.add(8 * v + 4)));
                        let odd = i32x4_shuffle::<1, 3, 5, 7>(a, b);
                        *t = [
                            i32x4_shuffle::<3, 4, 5, 6>(prev, odd),
                            i32x4_shuffle::<0, 2, 4, 6>(a, b),
                            odd,
                        ];
                        prev = b;
                    }
                }
                let wr = wc.add(kr * 3 * st.c_out);
                for kc in 0..3 {
                    for (n, a) in acc.iter_mut().enumerate() {
                        let wn = v128_load32_splat(wr.add(kc * st.c_out + n).cast::<u32>());
                        for (av, t) in a.iter_mut().zip(&taps) {
                            *av = f32x4_add(*av, f32x4_mul(wn, t[kc]));
                        }
                    }
                }
            }
        }
        store_tile_simd128(&acc, st, at, y);
    }
}

/// Copies `c × height × width` planes into zero-padded `(height + 2) × (width + 2)` ones.
fn pad_planes(input: &[f32], height: usize, width: usize, planes: &mut [f32]) {
    let (ph, pw) = (height + 2, width + 2);
    for (plane, src) in planes
        .chunks_exact_mut(ph * pw)
        .zip(input.chunks_exact(height * width))
    {
        // The padding rows, then each input row between its two padding columns.
        let (top, rest) = plane.split_at_mut(pw);
        let (body, bottom) = rest.split_at_mut(height * pw);
        top.fill(0.0);
        bottom.fill(0.0);
        for (dst, src) in body.chunks_exact_mut(pw).zip(src.chunks_exact(width)) {
            dst[0] = 0.0;
            dst[pw - 1] = 0.0;
            dst[1..=width].copy_from_slice(src);
        }
    }
}

/// The planes that the tiles of [`Conv3x3::forward_registers`] read, and the output's
/// shape.
#[derive(Debug, Clone, Copy)]
#[cfg_attr(not(any(target_arch = "arm", test)), allow(dead_code))]
struct RowGeometry {
    /// Rows of a plane.
    rows: usize,
    /// Columns of a plane.
    cols: usize,
    /// 1 when the planes are the unpadded input (a tile's first tap is one row up and one
    /// column left of its output), 0 when they are padded copies.
    shift: isize,
    /// Output rows.
    ho: usize,
    /// Output columns.
    wo: usize,
    /// Whether a row starts with wide tiles ([`wide_tiles`]).
    wide: bool,
    /// Columns of an output plane (`wo`, or `wo + 2` when the output is padded).
    out_cols: usize,
    /// Values of an output plane.
    out_plane: usize,
    /// Where output `(0, 0)` lies in its plane (past the padding row and column).
    out_first: usize,
    /// Whether ReLU follows.
    relu: bool,
}

/// How [`Conv3x3::forward_registers_into`] reads its input planes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlaneRead {
    /// The input itself, `c_in × height × width`: tiles on the border stage their rows
    /// with the padding's zeros.
    Direct,
    /// A zero-padded copy of each input plane, made in the work buffer.
    Copy,
    /// The input already zero-padded, `c_in × (height + 2) × (width + 2)` (the output of
    /// a layer run with [`PlaneLayout::pad_out`]).
    Padded,
}

/// The plane layout of one [`Conv3x3::forward_registers_into`] call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlaneLayout {
    /// How the input planes are read.
    pub read: PlaneRead,
    /// Whether the output planes are written zero-padded, `(ho + 2) × (wo + 2)`.
    pub pad_out: bool,
}

/// One block of output channels of [`Conv3x3::forward_registers`]: its first channel,
/// its weights (of [`Conv3x3::pack_blocks`]) and its biases (the first `NC` used).
#[derive(Debug, Clone, Copy)]
#[cfg_attr(not(any(target_arch = "arm", test)), allow(dead_code))]
struct Tile<'w> {
    o0: usize,
    weights: &'w [f32],
    bias: [f32; CONV_CHANNELS],
}

/// What staging one value of a border tile costs against copying one into a padded
/// plane, for [`direct_reads`], measured on QEMU: the kf6 student's second layer (8 × 31
/// border tiles of 27 values a channel block, 66 × 66 planes) costs 660 k instructions
/// read directly and 632 k on padded copies, its first 1.22 M and 1.36 M.
const STAGE_COST: usize = 3;

/// Whether [`Conv3x3::forward_registers`] reads the input directly (staging the border
/// tiles) rather than a zero-padded copy: when the values the border tiles stage, per
/// input channel (tiles × channel blocks × 3 rows × their run), are fewer than a padded
/// plane's, weighted by [`STAGE_COST`]. True for the kf6 student's first layer (4
/// channels in and out on 128 × 128 pixels), false from the second on.
pub fn direct_reads(stride: usize, height: usize, width: usize, c_out: usize) -> bool {
    let out = |n: usize| (n.saturating_sub(1)) / stride + 1;
    let (ho, wo) = (out(height), out(width));
    let wide = wide_tiles(stride, wo);
    let w = WIDE_TILE[usize::from(stride != 1)];
    let tiles_per_row = row_tile_count(wo, wide.then_some(w));
    // Each staged tile counted at the widest tile's run.
    let run = stride * (if wide { w } else { 4 } - 1) + 3;
    // Rows whose taps leave the input: the first, and the last when it reads row `height`.
    let edge_rows = 1 + usize::from(ho > 1 && stride * (ho - 1) + 2 > height);
    // Tiles of an inner row on the border: the first, and the last when it reads column
    // `width`.
    let edge_cols = (1 + usize::from(stride * (wo - 1) + 2 > width)).min(tiles_per_row);
    let edge_tiles = (edge_rows.min(ho).saturating_mul(tiles_per_row))
        .saturating_add(ho.saturating_sub(edge_rows).saturating_mul(edge_cols));
    let staged = edge_tiles
        .saturating_mul(c_out.div_ceil(CONV_CHANNELS))
        .saturating_mul(3 * run);
    staged.saturating_mul(STAGE_COST)
        < height
            .saturating_add(2)
            .saturating_mul(width.saturating_add(2))
}

/// Where a 3×3 convolution with padding 1 reads its taps: the input zero-padded to
/// `(height + 2) × (width + 2)`, split into `stride²` phase planes (phase `(a, b)` holds
/// padded rows `a, a + s, …` and columns `b, b + s, …`), each `rows × cols`. Output
/// `(r, c)` is position `q = r · cols + c` of an output grid `ho × cols` (`cols >= wo`;
/// the extra columns are computed and dropped), and tap `(kr, kc)` of every position is
/// the same offset from `q` in phase `(kr mod s, kc mod s)`: contiguous runs of positions
/// read contiguous runs of input, at every stride and across output rows.
#[derive(Debug, Clone, Copy)]
pub struct ConvGrid {
    stride: usize,
    /// Rows of a phase plane.
    rows: usize,
    /// Columns of a phase plane and of the output grid.
    cols: usize,
    /// Output rows.
    out_rows: usize,
}

impl ConvGrid {
    /// The grid of a stride-`stride` (1 or 2) convolution on `height × width` inputs.
    pub fn new(stride: usize, height: usize, width: usize) -> Self {
        let s = stride.max(1);
        Self {
            stride: s,
            rows: height.saturating_add(2).div_ceil(s),
            cols: width.saturating_add(2).div_ceil(s),
            out_rows: if height == 0 { 0 } else { (height - 1) / s + 1 },
        }
    }

    /// Values of one input channel's phase planes.
    pub fn phases_len(&self) -> usize {
        self.stride
            .saturating_mul(self.stride)
            .saturating_mul(self.rows)
            .saturating_mul(self.cols)
    }

    /// Output rows of one chunk: about [`STAGE_POSITIONS`] grid positions, at least one row.
    pub fn chunk_rows(&self) -> usize {
        (STAGE_POSITIONS / self.cols.max(1)).max(1)
    }

    /// Values of one output channel's stage: a chunk of rows and a tile's slack.
    pub fn stage_len(&self) -> usize {
        self.chunk_rows()
            .min(self.out_rows)
            .saturating_mul(self.cols)
            .saturating_add(MAX_CONV_TILE)
    }

    /// Offsets of taps `k = 3 kr + kc` from a position, within one channel's phases.
    fn taps(&self) -> [usize; 9] {
        let s = self.stride;
        let plane = self.rows * self.cols;
        core::array::from_fn(|k| {
            let (kr, kc) = (k / 3, k % 3);
            ((kr % s) * s + kc % s) * plane + (kr / s) * self.cols + kc / s
        })
    }

    /// Writes the phase planes of `c_in` CHW input planes of `height × width` into
    /// `planes` (`c_in · phases_len()` values, then the tile slack, which is zeroed):
    /// every phase row is the copied (stride 1) or de-interleaved (stride 2) input row it
    /// holds, with zeros only where it holds padding.
    #[inline(always)]
    fn fill(&self, input: &[f32], c_in: usize, height: usize, width: usize, planes: &mut [f32]) {
        let (s, cols) = (self.stride, self.cols);
        let plane = self.rows * cols;
        let phases_len = self.phases_len();
        let (planes, slack) = planes.split_at_mut(c_in * phases_len);
        slack.fill(0.0);
        for ci in 0..c_in {
            let phases = &mut planes[ci * phases_len..][..phases_len];
            let src_plane = &input[ci * height * width..][..height * width];
            for a in 0..s {
                for i in 0..self.rows {
                    // Phase row i of phases (a, ·) holds padded row y = s·i + a, which is
                    // input row y - 1 when 1 <= y <= height.
                    let y = s * i + a;
                    if y == 0 || y > height {
                        for b in 0..s {
                            phases[(a * s + b) * plane + i * cols..][..cols].fill(0.0);
                        }
                        continue;
                    }
                    let src = &src_plane[(y - 1) * width..][..width];
                    if s == 1 {
                        let dst = &mut phases[i * cols..][..cols];
                        dst[0] = 0.0;
                        dst[1..=width].copy_from_slice(src);
                        dst[width + 1..].fill(0.0);
                    } else {
                        // Padded column x + 1 of input column x: phase b = (x + 1) mod 2,
                        // column (x + 1) / 2. So even[j + 1] = src[2j + 1], odd[j] = src[2j].
                        let (even_at, odd_at) =
                            (a * 2 * plane + i * cols, (a * 2 + 1) * plane + i * cols);
                        let (lo, hi) = phases.split_at_mut(odd_at);
                        let even = &mut lo[even_at..][..cols];
                        let odd = &mut hi[..cols];
                        let pairs = width / 2;
                        even[0] = 0.0;
                        split_pairs(&src[..2 * pairs], &mut odd[..pairs], &mut even[1..=pairs]);
                        even[pairs + 1..].fill(0.0);
                        if width % 2 == 1 {
                            odd[pairs] = src[width - 1];
                            odd[pairs + 1..].fill(0.0);
                        } else {
                            odd[pairs..].fill(0.0);
                        }
                    }
                }
            }
        }
    }
}

impl ConvGrid {
    /// Padded rows of one input channel in [`fill_rows_avx2`](Self::fill_rows_avx2)'s
    /// layout: `stride · rows`, of `stride · cols` values each.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    fn padded_rows(&self) -> usize {
        self.stride * self.rows
    }

    /// Writes padded rows `ys` of `c_in` CHW input planes of `height × width` into
    /// `planes` (`c_in · phases_len()` values), for [`Conv3x3::forward_rows_avx2`]: per
    /// input channel [`padded_rows`](Self::padded_rows) rows `y` of `stride · cols`
    /// values each, at stride 1 the zero-padded row (`cols = width + 2`), at stride 2 its
    /// even padded columns then its odd ones (`cols` each), so that the planes hold the
    /// same phase rows as [`fill`](Self::fill), row by row instead of phase by phase.
    /// Output row `r`'s taps of kernel row `kr` start `kr · stride · cols` after tap `(0,
    /// 0)` of its first column. Stride-2 rows are split 8 pairs at a time in AVX2
    /// registers (the student's convolutions spent ~30 % of their time in the scalar
    /// fill), and every value a row holds past its input is a single store (`cols` is
    /// `width + 2` at stride 1, `pairs + 1` or `pairs + 2` at stride 2: a `fill` of one
    /// value was a call to `memset`).
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    #[target_feature(enable = "avx2")]
    fn fill_rows_avx2(
        &self,
        input: &[f32],
        c_in: usize,
        height: usize,
        width: usize,
        planes: &mut [f32],
        ys: core::ops::Range<usize>,
    ) {
        use core::arch::x86_64::{
            _mm256_castpd_ps, _mm256_castps_pd, _mm256_loadu_ps, _mm256_permute4x64_pd,
            _mm256_shuffle_ps, _mm256_storeu_ps,
        };
        let (s, cols) = (self.stride, self.cols);
        let channel = self.phases_len();
        let planes = planes[..c_in * channel].chunks_exact_mut(channel.max(1));
        for (phases, src_plane) in planes.zip(input.chunks_exact((height * width).max(1))) {
            let rows =
                phases[ys.start * s * cols..ys.end * s * cols].chunks_exact_mut((s * cols).max(1));
            for (y, row) in ys.clone().zip(rows) {
                // Padded row y is input row y - 1 when 1 <= y <= height.
                if y == 0 || y > height {
                    row.fill(0.0);
                    continue;
                }
                let src = &src_plane[(y - 1) * width..][..width];
                if s == 1 {
                    row[0] = 0.0;
                    row[1..=width].copy_from_slice(src);
                    row[width + 1] = 0.0;
                    continue;
                }
                // Padded column x + 1 of input column x: even[j + 1] = src[2j + 1],
                // odd[j] = src[2j].
                let (even, odd) = row.split_at_mut(cols);
                let pairs = width / 2;
                let blocks = pairs / 8;
                even[0] = 0.0;
                for k in 0..blocks {
                    // SAFETY: AVX2 is enabled (this function's target feature); the loads
                    // read src[16k .. 16k + 16] within its 2 pairs values, the stores
                    // write odd[8k .. 8k + 8] within odd[..pairs] and even[8k + 1 .. 8k +
                    // 9] within even[1..=pairs] (cols >= pairs + 1).
                    unsafe {
                        let a = _mm256_loadu_ps(src.as_ptr().add(16 * k));
                        let b = _mm256_loadu_ps(src.as_ptr().add(16 * k + 8));
                        // [a0 a2 b0 b2 | a4 a6 b4 b6] → [a0 a2 a4 a6 b0 b2 b4 b6].
                        let e = _mm256_castpd_ps(_mm256_permute4x64_pd::<0xD8>(_mm256_castps_pd(
                            _mm256_shuffle_ps::<0x88>(a, b),
                        )));
                        let o = _mm256_castpd_ps(_mm256_permute4x64_pd::<0xD8>(_mm256_castps_pd(
                            _mm256_shuffle_ps::<0xDD>(a, b),
                        )));
                        _mm256_storeu_ps(odd.as_mut_ptr().add(8 * k), e);
                        _mm256_storeu_ps(even.as_mut_ptr().add(8 * k + 1), o);
                    }
                }
                let done = 8 * blocks;
                if done < pairs {
                    split_pairs(
                        &src[2 * done..2 * pairs],
                        &mut odd[done..pairs],
                        &mut even[done + 1..=pairs],
                    );
                }
                if width % 2 == 1 {
                    even[pairs + 1] = 0.0;
                    odd[pairs] = src[width - 1];
                    odd[pairs + 1] = 0.0;
                } else {
                    odd[pairs] = 0.0;
                }
            }
        }
    }
}

/// Global average pool: `out[c] = (Σ x[c, ·]) / plane` for `channels` planes of `plane`
/// values each.
pub fn mean_pool(x: &[f32], channels: usize, plane: usize, out: &mut [f32]) -> Result<()> {
    check_eq(
        "mean pool input (channels * plane)",
        channels.saturating_mul(plane),
        x.len(),
    )?;
    check_eq("mean pool output (channels)", channels, out.len())?;
    if plane == 0 {
        return Err(Error::TooFew {
            what: "mean pool plane",
            needed: 1,
            found: 0,
        });
    }
    let n = plane as f32;
    for (o, p) in out.iter_mut().zip(x.chunks_exact(plane)) {
        *o = sum(p) / n;
    }
    Ok(())
}

/// In-place LayerNorm over the whole slice: `(x - mean) / sqrt(var + 1e-5) · weight + bias`
/// with the biased variance.
pub fn layer_norm(x: &mut [f32], weight: Tensor<'_>, bias: Tensor<'_>) -> Result<()> {
    check_eq("layer norm weight", x.len(), weight.len())?;
    check_eq("layer norm bias", x.len(), bias.len())?;
    if x.is_empty() {
        return Ok(());
    }
    let n = x.len() as f32;
    let mean = sum(x) / n;
    let mut acc = [0.0f32; 8];
    let c = x.chunks_exact(8);
    let r = c.remainder();
    for v in c {
        for l in 0..8 {
            let d = v[l] - mean;
            acc[l] += d * d;
        }
    }
    let mut tail = 0.0f32;
    for &v in r {
        let d = v - mean;
        tail += d * d;
    }
    let var = (combine(acc) + tail) / n;
    let inv = 1.0 / libm::sqrtf(var + NORM_EPS);
    for (i, v) in x.iter_mut().enumerate() {
        *v = (*v - mean) * inv * weight.at(i) + bias.at(i);
    }
    Ok(())
}

/// In-place ReLU.
pub fn relu(x: &mut [f32]) {
    for v in x {
        if *v < 0.0 {
            *v = 0.0;
        }
    }
}

/// In-place exact GELU, `x · 0.5 · (1 + erf(x / √2))` (erf from libm).
pub fn gelu(x: &mut [f32]) {
    for v in x {
        *v = *v * 0.5 * (1.0 + libm::erff(*v * core::f32::consts::FRAC_1_SQRT_2));
    }
}

/// `1 / (1 + exp(-x))`.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + libm::expf(-x))
}

/// In-place numerically stable softmax (exp through libm, sum in order). Every value
/// must be finite and the slice non-empty.
pub fn softmax(x: &mut [f32]) -> Result<()> {
    if x.is_empty() {
        return Err(Error::TooFew {
            what: "softmax input",
            needed: 1,
            found: 0,
        });
    }
    let mut max = f32::NEG_INFINITY;
    for (i, &v) in x.iter().enumerate() {
        if !v.is_finite() {
            return Err(Error::NonFinite {
                what: "softmax input",
                index: i,
            });
        }
        max = max.max(v);
    }
    let mut total = 0.0f32;
    for v in x.iter_mut() {
        *v = libm::expf(*v - max);
        total += *v;
    }
    for v in x.iter_mut() {
        *v /= total;
    }
    Ok(())
}

/// Multi-head attention of one query over a causal prefix of cached keys and values.
///
/// `q` is the query row (`D = n_heads · d_head` values); `kv` holds the `n` visible keys'
/// rows `[k (D) | v (D)]`, i.e. frames `0..=i` for query frame `i` (the causal mask) and
/// only valid frames (the padding mask: valid frames come first, so trailing padding is
/// simply absent). Per head, `score_j = (q · k_j) · (1/√d_head)`, `a = softmax(score)`,
/// `out = Σ_j a_j v_j`; heads are concatenated in order. `scores` holds at least `n`
/// values.
pub fn attend(
    q: &[f32],
    kv: &[f32],
    n_heads: usize,
    scores: &mut [f32],
    out: &mut [f32],
) -> Result<()> {
    let d = q.len();
    if n_heads == 0 || !d.is_multiple_of(n_heads) {
        return Err(Error::LengthMismatch {
            what: "attention query vs a multiple of n_heads",
            expected: d / n_heads.max(1) * n_heads.max(1),
            found: d,
        });
    }
    check_eq("attention output", d, out.len())?;
    let row = 2 * d;
    if row == 0 || !kv.len().is_multiple_of(row) || kv.is_empty() {
        return Err(Error::LengthMismatch {
            what: "attention keys/values (a positive multiple of 2 D)",
            expected: row,
            found: kv.len(),
        });
    }
    let n = kv.len() / row;
    check_room("attention scores", n, scores.len())?;
    let scores = &mut scores[..n];
    let dh = d / n_heads;
    let scale = (1.0 / libm::sqrt(dh as f64)) as f32;
    for h in 0..n_heads {
        let qh = &q[h * dh..][..dh];
        for (s, kvj) in scores.iter_mut().zip(kv.chunks_exact(row)) {
            *s = dot(qh, &kvj[h * dh..][..dh]) * scale;
        }
        softmax(scores)?;
        let oh = &mut out[h * dh..][..dh];
        oh.fill(0.0);
        for (&a, kvj) in scores.iter().zip(kv.chunks_exact(row)) {
            let vh = &kvj[d + h * dh..][..dh];
            for (o, &v) in oh.iter_mut().zip(vh) {
                *o += a * v;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    fn bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// `dot2` (two rows at once, the Cortex-M's Linear) gives `dot`'s bits for each row,
    /// with and without a tail.
    #[test]
    fn two_rows_at_once_are_two_dots() {
        for n in [0, 3, 8, 13, 64, 144] {
            let (a, b, x) = (pseudo(n, 31), pseudo(n, 32), pseudo(n, 33));
            let [sa, sb] = dot2(&a, &b, &x);
            assert_eq!(sa.to_bits(), dot(&a, &x).to_bits(), "row a, n = {n}");
            assert_eq!(sb.to_bits(), dot(&b, &x).to_bits(), "row b, n = {n}");
        }
    }

    /// `forward_many` gives every input `forward`'s bits: several row blocks (64 inputs:
    /// 128 rows a block, 300 rows; 1,000 inputs: 8 rows a block), a partial last block,
    /// widths with tails, no inputs, no outputs, no rows, and weights one byte off; wrong
    /// lengths are errors.
    #[test]
    fn many_inputs_at_once_are_each_forward() {
        let shapes = [(64, 300), (1000, 21), (13, 5), (128, 384), (0, 5), (7, 0)];
        for &(n_in, n_out) in &shapes {
            let w = pseudo(n_in * n_out, 41);
            let b = pseudo(n_out, 42);
            let wb = bytes(&w);
            let mut shifted = vec![0u8; wb.len() + 1];
            shifted[1..].copy_from_slice(&wb);
            let aligned: Vec<f32> = w.clone();
            // SAFETY: the bytes of a live Vec<f32>, as long as it.
            let aligned_bytes = unsafe {
                core::slice::from_raw_parts(aligned.as_ptr().cast::<u8>(), 4 * aligned.len())
            };
            let bb = bytes(&b);
            let bias = Tensor::from_le_bytes(&bb).unwrap();
            for weights in [aligned_bytes, &shifted[1..]] {
                let lin = Linear::new(Tensor::from_le_bytes(weights).unwrap(), bias, n_in, n_out)
                    .unwrap();
                for n in [0, 1, 6] {
                    let xs = pseudo(n * n_in, 43 + n as u32);
                    let mut many = vec![f32::NAN; n * n_out];
                    lin.forward_many(n, &xs, &mut many).unwrap();
                    for j in 0..n {
                        let mut one = vec![0.0; n_out];
                        lin.forward(&xs[j * n_in..][..n_in], &mut one).unwrap();
                        let got = &many[j * n_out..][..n_out];
                        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(got), bits(&one), "{n_in}x{n_out}, input {j} of {n}");
                    }
                }
                let mut out = vec![0.0; 2 * n_out];
                let xs = pseudo(2 * n_in + 1, 9);
                assert!(
                    lin.forward_many(2, &xs, &mut out).is_err(),
                    "{n_in}x{n_out}"
                );
                assert!(lin.forward_many(3, &xs[..2 * n_in], &mut out).is_err());
            }
        }
    }

    /// A Linear layer gives the same bits from aligned weights (read as f32) and from
    /// weights one byte off (assembled from bytes), with and without a tail of fewer than
    /// 8 inputs, and both equal the fixed-order dot product.
    #[test]
    fn linear_weights_aligned_or_not_give_the_same_bits() {
        for &(n_in, n_out) in &[(8, 3), (13, 5), (3, 2), (32, 7), (128, 16), (17, 9), (0, 5)] {
            let w = pseudo(n_in * n_out, 21);
            let b = pseudo(n_out, 22);
            let x = pseudo(n_in, 23);
            let wb = bytes(&w);
            let bb = bytes(&b);
            // The same bytes at an f32-aligned start and one byte after one.
            let aligned: Vec<f32> = w.clone();
            // SAFETY: the bytes of a live Vec<f32>, as long as it.
            let aligned_bytes = unsafe {
                core::slice::from_raw_parts(aligned.as_ptr().cast::<u8>(), 4 * aligned.len())
            };
            let mut shifted = vec![0u8; wb.len() + 1];
            shifted[1..].copy_from_slice(&wb);
            let t_aligned = Tensor::from_le_bytes(aligned_bytes).unwrap();
            let t_shifted = Tensor::from_le_bytes(&shifted[1..]).unwrap();
            assert!(t_aligned.as_f32s().is_some() || cfg!(target_endian = "big"));
            assert!(t_shifted.as_f32s().is_none() || w.is_empty());
            let bias = Tensor::from_le_bytes(&bb).unwrap();
            let (mut ya, mut ys) = (vec![0.0; n_out], vec![0.0; n_out]);
            let lin = Linear::new(t_aligned, bias, n_in, n_out).unwrap();
            lin.forward(&x, &mut ya).unwrap();
            // The portable row blocks, whatever `forward` dispatched to on this host.
            let mut yp = vec![0.0; n_out];
            lin.forward_rows_from(0, n_out, &aligned, &x, &mut yp);
            Linear::new(t_shifted, bias, n_in, n_out)
                .unwrap()
                .forward(&x, &mut ys)
                .unwrap();
            for o in 0..n_out {
                let want = dot(&w[o * n_in..][..n_in], &x) + b[o];
                assert_eq!(
                    ya[o].to_bits(),
                    want.to_bits(),
                    "aligned {n_in}x{n_out} row {o}"
                );
                assert_eq!(
                    ys[o].to_bits(),
                    want.to_bits(),
                    "shifted {n_in}x{n_out} row {o}"
                );
                assert_eq!(
                    yp[o].to_bits(),
                    want.to_bits(),
                    "portable rows {n_in}x{n_out} row {o}"
                );
            }
        }
    }

    /// Straightforward reference convolution.
    #[allow(clippy::too_many_arguments)]
    fn conv_ref(
        x: &[f32],
        ci: usize,
        h: usize,
        w: usize,
        wt: &[f32],
        b: &[f32],
        co: usize,
        s: usize,
    ) -> Vec<f32> {
        let (ho, wo) = ((h - 1) / s + 1, (w - 1) / s + 1);
        let mut y = vec![0.0f32; co * ho * wo];
        for o in 0..co {
            for r in 0..ho {
                for c in 0..wo {
                    let mut acc = b[o];
                    for i in 0..ci {
                        for kr in 0..3 {
                            for kc in 0..3 {
                                let ir = (s * r + kr) as isize - 1;
                                let ic = (s * c + kc) as isize - 1;
                                let v = if ir < 0 || ic < 0 || ir >= h as isize || ic >= w as isize
                                {
                                    0.0
                                } else {
                                    x[i * h * w + ir as usize * w + ic as usize]
                                };
                                acc += wt[((o * ci + i) * 3 + kr) * 3 + kc] * v;
                            }
                        }
                    }
                    y[(o * ho + r) * wo + c] = acc;
                }
            }
        }
        y
    }

    fn pseudo(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2654435761).wrapping_add(1);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s % 2001) as f32 / 1000.0 - 1.0
            })
            .collect()
    }

    /// The Cortex-M kernel on weights it packs itself, reading as `read` says, writing
    /// dense output planes.
    #[allow(clippy::too_many_arguments)]
    fn registers(
        c: &Conv3x3<'_>,
        read: PlaneRead,
        x: &[f32],
        h: usize,
        w: usize,
        relu: bool,
        work: &mut [f32],
        y: &mut [f32],
    ) -> Result<()> {
        let mut blocks = vec![0.0; c.packed_len()];
        c.pack_blocks(&mut blocks)?;
        let layout = PlaneLayout {
            read,
            pad_out: false,
        };
        c.forward_registers_into(layout, &blocks, x, h, w, relu, work, y)
    }

    /// Every compiled convolution path — the portable one, the one `forward` dispatches to
    /// and, where this CPU has the feature, the AVX2 and AVX-512F ones — against the
    /// reference, bit for bit (same per-element order: bias, channels, taps), on shapes
    /// whose output-channel counts exercise every block width and remainder. (The golden
    /// hash tests run only the path the host dispatches to; `cargo test -p
    /// sutureformer-golden` alone therefore checks the portable path only on a machine
    /// without AVX2.)
    #[test]
    fn every_convolution_path_matches_the_definition_bit_for_bit() {
        type Path = fn(
            &Conv3x3<'_>,
            &[f32],
            &[f32],
            usize,
            usize,
            bool,
            &mut [f32],
            &mut [f32],
        ) -> Result<()>;
        // The layout of every path but the Cortex-M's and the AVX2 row tiles' (whatever
        // `pack` writes on this CPU).
        let pack_inner = |c: &Conv3x3<'_>| {
            let mut p = vec![0.0; c.packed_len()];
            c.pack_channels_inner(&mut p).unwrap();
            p
        };
        let mut paths: Vec<(&str, Path)> = vec![
            ("portable", |c, p, x, h, w, r, wk, y| {
                c.forward_portable(p, x, h, w, r, wk, y)
            }),
            ("4 lanes x 4 (wasm32)", |c, p, x, h, w, r, wk, y| {
                c.forward_with::<4, 4, false>(p, x, h, w, r, wk, y)
            }),
            (
                "register tiles on padded planes (Cortex-M)",
                |c, _, x, h, w, r, wk, y| registers(c, PlaneRead::Copy, x, h, w, r, wk, y),
            ),
            (
                "register tiles on the input (Cortex-M)",
                |c, _, x, h, w, r, wk, y| registers(c, PlaneRead::Direct, x, h, w, r, wk, y),
            ),
            (
                "register tiles from and into padded planes (Cortex-M's CNN)",
                |c, _, x, h, w, r, _, y| {
                    let mut blocks = vec![0.0; c.packed_len()];
                    c.pack_blocks(&mut blocks).unwrap();
                    // The input as a previous padded layer leaves it: zero border.
                    let (ph, pw) = (h + 2, w + 2);
                    let mut padded = vec![0.0; c.c_in * ph * pw];
                    for (i, v) in x.iter().enumerate() {
                        let (ci, rc) = (i / (h * w), i % (h * w));
                        padded[ci * ph * pw + (rc / w + 1) * pw + rc % w + 1] = *v;
                    }
                    let (ho, wo) = (c.out_size(h), c.out_size(w));
                    let (oh, ow) = (ho + 2, wo + 2);
                    // A dirty output buffer: the border must come out zero.
                    let mut out = vec![f32::NAN; c.c_out * oh * ow];
                    let layout = PlaneLayout {
                        read: PlaneRead::Padded,
                        pad_out: true,
                    };
                    c.forward_registers_into(layout, &blocks, &padded, h, w, r, &mut [], &mut out)?;
                    for (i, v) in out.iter().enumerate() {
                        let (o, rc) = (i / (oh * ow), i % (oh * ow));
                        let (pr, pc) = (rc / ow, rc % ow);
                        if pr == 0 || pc == 0 || pr == oh - 1 || pc == ow - 1 {
                            assert_eq!(v.to_bits(), 0, "border value {i} of a padded output");
                        } else {
                            y[o * ho * wo + (pr - 1) * wo + pc - 1] = *v;
                        }
                    }
                    Ok(())
                },
            ),
            (
                "register tiles as chosen (Cortex-M)",
                |c, _, x, h, w, r, wk, y| {
                    let mut blocks = vec![0.0; c.packed_len()];
                    c.pack_blocks(&mut blocks).unwrap();
                    c.forward_registers(&blocks, x, h, w, r, wk, y)
                },
            ),
            // What `forward` dispatches to on this host (it packs the weights itself).
            ("dispatched", |c, _, x, h, w, r, _, y| {
                let mut work = vec![0.0; c.work_len(h, w)];
                c.forward(x, h, w, r, &mut work, y)
            }),
        ];
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                paths.push(("avx2", |c, _, x, h, w, r, wk, y| {
                    // Row tiles (on blocks) where the channels come in fours.
                    let mut p = vec![0.0; c.packed_len()];
                    if c.c_out.is_multiple_of(4) {
                        c.pack_blocks(&mut p).unwrap();
                    } else {
                        c.pack_channels_inner(&mut p).unwrap();
                    }
                    // SAFETY: the CPU supports AVX2, checked above.
                    unsafe { c.forward_avx2(&p, x, h, w, r, wk, y) }
                }));
                // The padded-row tiles on every shape they take (`forward_avx2` reads
                // narrow stride-2 layers directly).
                paths.push(("avx2 padded rows", |c, _, x, h, w, r, wk, y| {
                    let mut p = vec![0.0; c.packed_len()];
                    if c.c_out.is_multiple_of(4) {
                        c.pack_blocks(&mut p).unwrap();
                        // SAFETY: the CPU supports AVX2, checked above.
                        unsafe { c.forward_rows_avx2(&p, x, h, w, r, wk, y) }
                    } else {
                        c.pack_channels_inner(&mut p).unwrap();
                        // SAFETY: as above.
                        unsafe { c.forward_with_avx2(&p, x, h, w, r, wk, y) }
                    }
                }));
                // The direct tiles on every shape they take, whatever the channels.
                paths.push(("avx2 direct", |c, _, x, h, w, r, wk, y| {
                    let mut p = vec![0.0; c.packed_len()];
                    if c.direct_avx2_fits(h, w) {
                        c.pack_blocks(&mut p).unwrap();
                        // SAFETY: the CPU supports AVX2, checked above.
                        unsafe { c.forward_direct_avx2(&p, x, h, w, r, wk, y) }
                    } else {
                        c.pack_channels_inner(&mut p).unwrap();
                        // SAFETY: as above.
                        unsafe { c.forward_with_avx2(&p, x, h, w, r, wk, y) }
                    }
                }));
                // The position tiles on every shape (`forward_avx2` takes row tiles where
                // the channels come in fours).
                paths.push(("avx2 position tiles", |c, p, x, h, w, r, wk, y| unsafe {
                    c.forward_with_avx2(p, x, h, w, r, wk, y)
                }));
            }
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F, checked just above.
                paths.push(("avx512f", |c, p, x, h, w, r, wk, y| unsafe {
                    c.forward_avx512(p, x, h, w, r, wk, y)
                }));
                // Channel vectors on every shape whose channels fill them, whatever its
                // size (the others take the portable path).
                paths.push(("avx512f channel vectors", |c, p, x, h, w, r, wk, y| {
                    if c.c_out.is_multiple_of(16) {
                        // SAFETY: the CPU supports AVX-512F, checked above.
                        unsafe { c.forward_channels_avx512(p, x, h, w, r, wk, y) }
                    } else {
                        c.forward_portable(p, x, h, w, r, wk, y)
                    }
                }));
            }
        }
        for &(ci, co, h, w, s) in &[
            (4, 61, 9, 7, 1),
            (3, 45, 8, 8, 2),
            (2, 29, 7, 9, 2),
            (5, 7, 6, 5, 1),
            (5, 12, 6, 5, 1),
            (4, 8, 9, 7, 1),
            (1, 1, 1, 1, 1),
            // Grids of several tiles, with remainders of every width (positions 8·10,
            // 33·35, 17·18, 64·65, …).
            (4, 8, 64, 64, 2),
            (8, 12, 32, 32, 1),
            (3, 9, 33, 17, 2),
            (16, 16, 8, 8, 1),
            (12, 16, 16, 16, 2),
            (2, 5, 1, 40, 1),
            (2, 6, 40, 1, 2),
            // Channel-vector shapes: tiles of 8 columns and a remainder, stride 2 on odd
            // sizes.
            (5, 16, 9, 13, 1),
            (3, 32, 5, 11, 2),
            // A row wider than a stage chunk (one row a chunk).
            (1, 4, 3, 1100, 1),
            // Stride-2 rows split 16 pairs at a time with a remainder and an odd last
            // column (35 pairs + 1).
            (3, 5, 7, 71, 2),
            // Row tiles (stride 2, channels in fours): 4 channels × 3 vectors with a
            // partial one, 12 × 1, 8 × 2 partial, 4 × 4, five blocks of 4, 16 × 1.
            (4, 4, 31, 67, 2),
            (8, 12, 32, 32, 2),
            (5, 16, 33, 35, 2),
            (4, 4, 128, 128, 2),
            (3, 20, 9, 40, 2),
            (2, 16, 40, 21, 2),
            // Row tiles of 8 blocks of channels, their padded rows copied in bands
            // (`ROW_BAND_BYTES`): 2 bands at stride 2 (2 vectors a row, the second
            // partial) and at stride 1 (3 vectors a row: tiles across rows).
            (4, 32, 64, 30, 2),
            (8, 32, 40, 20, 1),
            // Row tiles at stride 1: 8 × 2 partial, 16 × 1 partial, 4 × 4 and 4 × 3,
            // five blocks of 4 on full rows.
            (3, 8, 5, 37, 1),
            (4, 16, 7, 19, 1),
            (2, 4, 6, 50, 1),
            (5, 20, 17, 16, 1),
            // Row pairs (8 output columns): stride 1 on 8 × 8 and 7 × 8 (a lone last
            // row), stride 2 on 16 × 16 and 15 × 16, channels 16, 12, 8 and 4.
            (16, 16, 8, 8, 1),
            (3, 12, 7, 8, 1),
            (16, 16, 16, 16, 2),
            (5, 8, 15, 16, 2),
            (2, 4, 3, 16, 2),
            (64, 64, 16, 16, 2),
            // Direct stride-2 tiles of 2 and 1 vectors in a row (24 columns).
            (3, 4, 6, 48, 2),
            // Direct stride-1 tiles: rows of 8 (pairs, a lone last row), 16, 24, 32, 40.
            (5, 8, 7, 8, 1),
            (3, 4, 4, 16, 1),
            (2, 8, 3, 24, 1),
            (4, 4, 5, 32, 1),
            (3, 12, 2, 40, 1),
        ] {
            let x = pseudo(ci * h * w, 11);
            let wt = pseudo(co * ci * 9, 12);
            let b = pseudo(co, 13);
            let (wb, bb) = (bytes(&wt), bytes(&b));
            let conv = Conv3x3::new(
                Tensor::from_le_bytes(&wb).unwrap(),
                Tensor::from_le_bytes(&bb).unwrap(),
                ci,
                co,
                s,
            )
            .unwrap();
            let packed = pack_inner(&conv);
            let mut work = vec![0.0; conv.packed_work_len(h, w)];
            let (ho, wo) = (conv.out_size(h), conv.out_size(w));
            let want = conv_ref(&x, ci, h, w, &wt, &b, co, s);
            for (name, path) in &paths {
                let mut y = vec![f32::NAN; co * ho * wo];
                // Work left as NaN: a path that reads what it did not write (another
                // path's copy of the same rows, a row not yet copied) gives NaN.
                work.fill(f32::NAN);
                path(&conv, &packed, &x, h, w, false, &mut work, &mut y).unwrap();
                assert!(
                    y.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{name}: ci {ci} co {co} {h}x{w} stride {s}"
                );
                work.fill(f32::NAN);
                path(&conv, &packed, &x, h, w, true, &mut work, &mut y).unwrap();
                assert!(
                    y.iter().zip(&want).all(|(a, b)| *a == b.max(0.0)),
                    "{name} with ReLU: ci {ci} co {co} {h}x{w} stride {s}"
                );
            }
        }
        std::println!(
            "convolution paths checked: {:?}",
            paths.iter().map(|p| p.0).collect::<Vec<_>>()
        );
    }

    #[test]
    fn pairs_split_into_even_and_odd_columns() {
        for n in 0..80 {
            let src: Vec<f32> = (0..2 * n).map(|i| i as f32).collect();
            let (mut even, mut odd) = (vec![-1.0; n + 2], vec![-1.0; n + 2]);
            split_pairs(&src, &mut even[..n], &mut odd[..n]);
            for j in 0..n {
                assert_eq!((even[j], odd[j]), ((2 * j) as f32, (2 * j + 1) as f32));
            }
            // Nothing past the n values is written.
            assert_eq!((even[n], odd[n]), (-1.0, -1.0));
        }
    }

    #[test]
    fn tiles_are_balanced_and_cover_every_vector() {
        assert_eq!(balanced_tiles(5, 4).collect::<Vec<_>>(), [3, 2]);
        assert_eq!(balanced_tiles(8, 4).collect::<Vec<_>>(), [4, 4]);
        assert_eq!(balanced_tiles(3, 2).collect::<Vec<_>>(), [2, 1]);
        assert_eq!(balanced_tiles(0, 2).count(), 0);
        for most in 1..5 {
            for v in 0..40 {
                let t: Vec<usize> = balanced_tiles(v, most).collect();
                assert_eq!(t.iter().sum::<usize>(), v);
                assert!(t.iter().all(|&x| x >= 1 && x <= most));
                assert!(t.iter().max().unwrap_or(&0) - t.iter().min().unwrap_or(&0) <= 1);
            }
        }
    }

    #[test]
    fn wide_register_tiles_only_where_they_take_fewer_tiles() {
        // 64 columns: 12 of 5 + one of 4 = 13 against 16 of 4; 32: 6 of 5 + one of 2 = 7
        // against 8; 16 at stride 2: 3 of 5 + one of 1 = 4, no fewer than 4 of 4; 16 at
        // stride 1: 6 + 6 + 4 = 3; 8: 5 + 2 + 1 = 3 or 6 + 2 = 2 against 4 + 4 = 2.
        assert_eq!(row_tile_count(64, Some(5)), 13);
        assert_eq!(row_tile_count(64, None), 16);
        assert_eq!(row_tile_count(32, Some(5)), 7);
        assert_eq!(row_tile_count(16, Some(5)), 4);
        assert_eq!(row_tile_count(16, Some(6)), 3);
        assert_eq!(row_tile_count(8, Some(5)), 3);
        assert_eq!(row_tile_count(8, Some(6)), 2);
        assert_eq!(row_tile_count(7, None), 3);
        assert_eq!(row_tile_count(0, Some(5)), 0);
        let wide = [(2, 64), (2, 32), (2, 16), (1, 16), (2, 8), (1, 8), (1, 0)]
            .map(|(s, wo)| wide_tiles(s, wo));
        assert_eq!(wide, [true, true, false, true, false, false, false]);
    }

    #[test]
    fn the_cortex_m_kernel_reads_the_wide_first_layers_directly() {
        // The kf6 student's layers (stride, input edge, c_out). conv 0: 13 tiles of the
        // first row (12 of 5 columns, 1 of 4) + 63 first-column tiles, 1 block, 3 rows of
        // 11: 2,508 staged values at 3 each against a 130 x 130 padded plane (16,900);
        // conv 1: (7 + 31) x 2 x 33 = 2,508 (x 3 = 7,524) against 4,356.
        let layers = [
            (2, 128, 4),
            (2, 64, 8),
            (2, 32, 12),
            (1, 16, 16),
            (2, 16, 16),
            (1, 8, 16),
        ];
        let direct: Vec<bool> = layers
            .iter()
            .map(|&(s, n, c)| direct_reads(s, n, n, c))
            .collect();
        assert_eq!(direct, [true, false, false, false, false, false]);
        // One pixel: 1 tile staging 3 rows of 6 (18) against a 3 x 3 plane. Huge sizes
        // decide without overflow.
        assert!(!direct_reads(1, 1, 1, 1));
        assert!(!direct_reads(2, 1, 1 << 20, usize::MAX / 64));
    }

    #[test]
    fn kernels_reject_bad_lengths() {
        let wb = bytes(&[0.0; 9]);
        let bb = bytes(&[0.0]);
        let conv = Conv3x3::new(
            Tensor::from_le_bytes(&wb).unwrap(),
            Tensor::from_le_bytes(&bb).unwrap(),
            1,
            1,
            1,
        )
        .unwrap();
        let mut work = vec![0.0; conv.work_len(4, 4)];
        let mut y = vec![0.0; 15];
        assert!(
            conv.forward(&[0.0; 16], 4, 4, true, &mut work, &mut y)
                .is_err()
        );
        assert!(
            conv.forward(&[0.0; 15], 4, 4, true, &mut work, &mut y)
                .is_err()
        );
        assert!(
            Conv3x3::new(
                Tensor::from_le_bytes(&wb).unwrap(),
                Tensor::from_le_bytes(&bb).unwrap(),
                1,
                1,
                3
            )
            .is_err()
        );
        assert!(Tensor::from_le_bytes(&[0, 0, 0]).is_err());
        let b3 = bytes(&[0.0; 3]);
        let lin = Linear::new(
            Tensor::from_le_bytes(&wb).unwrap(),
            Tensor::from_le_bytes(&b3).unwrap(),
            3,
            3,
        )
        .unwrap();
        assert!(lin.forward(&[0.0; 2], &mut [0.0; 3]).is_err());
        assert!(lin.forward(&[0.0; 3], &mut [0.0; 4]).is_err());
        assert!(softmax(&mut []).is_err());
        assert!(softmax(&mut [0.0, f32::NAN]).is_err());
        assert!(attend(&[0.0; 4], &[0.0; 7], 2, &mut [0.0; 1], &mut [0.0; 4]).is_err());
        assert!(attend(&[0.0; 4], &[0.0; 16], 2, &mut [0.0; 1], &mut [0.0; 4]).is_err());
    }

    #[test]
    fn small_kernels() {
        let x = pseudo(37, 7);
        let want: f32 = x.iter().zip(&x).map(|(a, b)| a * b).sum();
        assert!((dot(&x, &x) - want).abs() < 1e-4);
        assert!((sum(&x) - x.iter().sum::<f32>()).abs() < 1e-4);
        let mut g = [-1.0f32, 0.0, 1.0];
        gelu(&mut g);
        assert!((g[0] + 0.158_655_26).abs() < 1e-6);
        assert_eq!(g[1], 0.0);
        assert!((g[2] - 0.841_344_7).abs() < 1e-6);
        let ones = bytes(&[1.0; 4]);
        let zeros = bytes(&[0.0; 4]);
        let mut v = [1.0f32, 2.0, 3.0, 4.0];
        layer_norm(
            &mut v,
            Tensor::from_le_bytes(&ones).unwrap(),
            Tensor::from_le_bytes(&zeros).unwrap(),
        )
        .unwrap();
        assert!((sum(&v)).abs() < 1e-6);
        assert!((v[3] - 1.341_636).abs() < 1e-5);
        let mut p = [0.0f32; 3];
        mean_pool(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3, 2, &mut p).unwrap();
        assert_eq!(p, [1.5, 3.5, 5.5]);
    }

    #[test]
    fn attention_weights_only_the_given_prefix() {
        // One head of 2: query (1, 0); keys (1, 0) and (0, 0); values 1 and 3.
        let kv = [1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 3.0, 3.0];
        let mut out = [0.0; 2];
        let mut scores = [0.0; 2];
        attend(&[1.0, 0.0], &kv, 1, &mut scores, &mut out).unwrap();
        let s = libm::expf(1.0 / libm::sqrtf(2.0));
        let a0 = s / (s + 1.0);
        assert!((out[0] - (a0 + 3.0 * (1.0 - a0))).abs() < 1e-6);
        attend(&[1.0, 0.0], &kv[..4], 1, &mut scores, &mut out).unwrap();
        assert_eq!(out, [1.0, 1.0]);
    }
}
