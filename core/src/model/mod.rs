//! The SutureFormer family on the native kernels of [`crate::nn`]: any size, weights
//! borrowed zero-copy from `weights.safetensors`, scratch memory from the caller, no
//! allocation and no panic on any input.
//!
//! - Loading: [`Model::from_safetensors`] reads the architecture from the file's
//!   `__metadata__` ([`Model::with_architecture`] takes it from the caller) and validates
//!   the whole file: header syntax, the exact set of tensor names of `models/train/WEIGHTS.md`
//!   (see [`Architecture::tensor`]), dtype `F32`, shapes, data offsets inside the file,
//!   non-overlapping and covering the data section, and every weight finite. `δ_max`
//!   comes from the model's manifest and is a required argument.
//! - Encoding: [`Model::encode`] maps `T` observed frames (`[T, 4, S, S]` CHW `f32`, the
//!   crops of [`crate::observe`]) and their coordinates to `z_ctx` (`D` values). Pass only
//!   the valid frames: with the causal mask trailing padding cannot change them, so this
//!   is the contract's `mask`. `T` above the position table is an error.
//! - Streaming: [`Stream`] takes the frames of a `causal`-guidance model one at a time,
//!   caching per-frame CNN features and per-layer keys and values; each frame costs one
//!   CNN pass plus `O(T)` attention and gives exactly (bit for bit) the `z_ctx` of a full
//!   recompute: [`Model::encode`] runs the same operations on every token in the same
//!   order, only its Linears on all tokens at once (each weight block read once for all
//!   of them, [`nn::Linear::forward_many`]). Its counters are
//!   a [`StreamState`], which borrows nothing (the model and the memory come with each
//!   call), for a holder that keeps the model's bytes and the memory itself.
//! - Reopening: [`Model::layout`] records where the validated tensors lie; a
//!   [`ModelLayout`] borrows nothing and opens the model again over the same bytes with
//!   no parsing or validation (for a holder that owns the bytes, e.g. a prediction
//!   session's front end).
//! - Policy: [`Model::step`] gives the 9 direction logits and the magnitude for one
//!   state.
//! - [`Runtime`] pairs a model with its scratch buffer and implements the backend traits
//!   of [`crate::rollout`].
//!
//! Scratch: [`Model::scratch_len`]`(max_t)` `f32`s serve every call for up to `max_t`
//! frames (for the reference teacher at `T = 16` about 1.1 M values, 4.4 MB; most of it
//! is two CNN activation buffers).
//!
//! ```no_run
//! use sutureformer_core::geometry::Point;
//! use sutureformer_core::model::Model;
//! # fn run(bytes: &[u8], images: &[f32], coords: &[Point]) -> sutureformer_core::Result<()> {
//! let model = Model::from_safetensors(bytes, 0.05)?; // δ_max from model.json
//! let mut scratch = vec![0.0; model.scratch_len(coords.len())];
//! let mut z = vec![0.0; model.d_model()];
//! model.encode(images, coords, &mut scratch, &mut z)?;
//! let out = model.step(&z, coords[coords.len() - 1], Point::new(0.5, 0.5), &[0.0], &mut scratch)?;
//! # let _ = out; Ok(()) }
//! ```

mod arch;
mod coords;
pub(crate) mod json;
mod parts;
mod regions;
pub(crate) mod safetensors;
mod stream;

pub use arch::{
    Architecture, Dims, MAX_CONVS, MAX_DIM, MAX_FREQS, MAX_HIDDEN, MAX_LAYERS, MAX_RANK,
    MAX_TENSORS, Shape, TensorSpec,
};
pub use coords::coord_features;
pub use json::{Cursor as JsonCursor, MAX_DEPTH as MAX_JSON_DEPTH};
pub use parts::{EncoderLinear, EncoderNorm};
pub use stream::{Stream, StreamState};

pub use crate::name::{NAME_CAP, Name};

use arch::slot;
use json::{MAX_ARCH_JSON, unescape};
use regions::Regions;
use safetensors::Header;

use crate::geometry::{N_ACTIONS, Point};
use crate::nn::{self, Conv3x3, Linear, Tensor};
use crate::observe::{CROP, GuidanceMode, MAX_CROP};
use crate::rollout::{Encode, Policy, PolicyOutput};
use crate::step_input::StepIndex;
use crate::{Error, Result};

/// Splits `n` values off the front of `buf`, or reports the buffer too small.
fn take<'b>(
    buf: &'b mut [f32],
    n: usize,
    what: &'static str,
) -> Result<(&'b mut [f32], &'b mut [f32])> {
    let available = buf.len();
    buf.split_at_mut_checked(n).ok_or(Error::BufferTooSmall {
        what,
        needed: n,
        available,
    })
}

/// Checks that every value of `v` is finite: [`Error::NonFinite`] naming `what` and the
/// first infinity's or NaN's index otherwise. Every entry point of the model runs it on
/// its inputs (a frame, coordinates); public so that a caller (or `sutureformer bench`)
/// can check or time it alone.
pub fn check_finite(what: &'static str, v: &[f32]) -> Result<()> {
    match first_non_finite(v) {
        Some(index) => Err(Error::NonFinite { what, index }),
        None => Ok(()),
    }
}

/// The index of `v`'s first infinity or NaN: blocks of 64 without an early exit inside
/// ([`finite_block`]), then the first bad block searched for the index. The CPU feature
/// is looked up once a call, not once a block.
fn first_non_finite(v: &[f32]) -> Option<usize> {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { first_non_finite_avx2(v) };
    }
    first_bad_block(v)
}

/// [`first_non_finite`] compiled for AVX2 (32-byte vectors: twice the loads in flight of
/// SSE2).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
unsafe fn first_non_finite_avx2(v: &[f32]) -> Option<usize> {
    first_bad_block(v)
}

#[inline(always)]
fn first_bad_block(v: &[f32]) -> Option<usize> {
    const BLOCK: usize = 64;
    v.chunks(BLOCK).enumerate().find_map(|(k, b)| {
        (!finite_block(b)).then(|| k * BLOCK + b.iter().position(|x| !x.is_finite()).unwrap_or(0))
    })
}

/// Whether every value of a block is finite. On the Cortex-M7: the sum of `x · 0` over it
/// is 0 (±0 for a finite `x`, NaN for an infinity or a NaN, and NaN stays NaN through the
/// sum), four partial sums, two instructions a value against five for the bit test it
/// replaced. Elsewhere an OR of `!is_finite` over the block, which the compiler vectorises
/// freely (a boolean reduction has no order to keep; the float sums' serial tail per
/// block cost the teacher's clip 7-11 % of its encode on x86-64).
#[inline(always)]
fn finite_block(b: &[f32]) -> bool {
    #[cfg(target_arch = "arm")]
    {
        let mut s = [0.0f32; 4];
        let quads = b.chunks_exact(4);
        for x in quads.remainder() {
            s[0] += x * 0.0;
        }
        for q in quads {
            for (s, x) in s.iter_mut().zip(q) {
                *s += x * 0.0;
            }
        }
        (s[0] + s[1]) + (s[2] + s[3]) == 0.0
    }
    #[cfg(not(target_arch = "arm"))]
    {
        !b.iter().fold(false, |bad, x| bad | !x.is_finite())
    }
}

fn check_stride(stride: usize, offset: usize) -> Result<()> {
    if stride == 0 || stride > MAX_OBS_STRIDE {
        return Err(Error::InvalidWeights {
            what: "obs_stride outside 1..=512",
            name: Name::from("obs_stride"),
            offset,
        });
    }
    Ok(())
}

fn check_point(what: &'static str, p: Point) -> Result<()> {
    if !p.is_finite() {
        return Err(Error::NonFinite { what, index: 0 });
    }
    Ok(())
}

/// The largest observation stride accepted (far beyond any useful value; keeps index
/// arithmetic trivially in range).
pub const MAX_OBS_STRIDE: usize = 512;

/// Whether the CNN chains its layers through zero-padded planes ([`Model::cnn`]):
/// on the Cortex-M, whose register kernel reads padded planes; elsewhere the position
/// kernels read dense ones.
const PADDED_CHAIN: bool = cfg!(target_arch = "arm");

/// Whether observed frame `t` of an observation of `n_obs` frames enters the model under
/// observation stride `stride` (data-format.md §4): frames `0, S, 2S, …` and always the
/// last observed frame. A stride of 0 is treated as 1.
///
/// ```
/// use sutureformer_core::model::kept_frame;
/// let kept: Vec<usize> = (0..8).filter(|&t| kept_frame(t, 8, 3)).collect();
/// assert_eq!(kept, [0, 3, 6, 7]);
/// ```
pub const fn kept_frame(t: usize, n_obs: usize, stride: usize) -> bool {
    let s = if stride == 0 { 1 } else { stride };
    t < n_obs && (t.is_multiple_of(s) || t + 1 == n_obs)
}

/// A member of the SutureFormer family with its weights borrowed from a safetensors file.
#[derive(Debug, Clone)]
pub struct Model<'a> {
    arch: Architecture,
    crop: usize,
    delta_max: f32,
    guidance: GuidanceMode,
    obs_stride: usize,
    /// What the weights' `__metadata__` stated (a manifest may not contradict it).
    stated_guidance: Option<GuidanceMode>,
    stated_stride: Option<usize>,
    tensors: [Tensor<'a>; MAX_TENSORS],
}

impl<'a> Model<'a> {
    /// A model from `weights.safetensors` bytes; the architecture comes from the file's
    /// `__metadata__`, `delta_max` (normalised units, `0 < δ_max <= 1`) from the model's
    /// manifest. Crops are [`CROP`] pixels square (see [`with_crop`](Self::with_crop)).
    pub fn from_safetensors(bytes: &'a [u8], delta_max: f32) -> Result<Self> {
        Self::load(bytes, None, delta_max)
    }

    /// Like [`from_safetensors`](Self::from_safetensors) with the architecture given by
    /// the caller; when the file states one too, the two must be equal.
    pub fn with_architecture(
        bytes: &'a [u8],
        architecture: &Architecture,
        delta_max: f32,
    ) -> Result<Self> {
        Self::load(bytes, Some(architecture), delta_max)
    }

    /// The same model with guidance mode `mode` (from the model's manifest). When the
    /// weights' `__metadata__` states a mode, the two must agree.
    pub fn with_guidance(mut self, mode: GuidanceMode) -> Result<Self> {
        if self.stated_guidance.is_some_and(|m| m != mode) {
            return Err(Error::InvalidWeights {
                what: "the guidance mode in __metadata__ differs from the one given",
                name: Name::from("guidance_mode"),
                offset: 8,
            });
        }
        self.guidance = mode;
        Ok(self)
    }

    /// The same model with observation stride `stride` (`1..=`[`MAX_OBS_STRIDE`], from
    /// the manifest's `obs_stride`). When the weights' `__metadata__` states a stride,
    /// the two must agree.
    pub fn with_obs_stride(mut self, stride: usize) -> Result<Self> {
        check_stride(stride, 0)?;
        if self.stated_stride.is_some_and(|s| s != stride) {
            return Err(Error::InvalidWeights {
                what: "the observation stride in __metadata__ differs from the one given",
                name: Name::from("obs_stride"),
                offset: 8,
            });
        }
        self.obs_stride = stride;
        Ok(self)
    }

    /// The same model on crops of `crop` pixels (even, `2..=1024`).
    pub fn with_crop(mut self, crop: usize) -> Result<Self> {
        if crop < 2 || !crop.is_multiple_of(2) || crop > MAX_CROP {
            return Err(Error::OutOfRange {
                what: "crop size (even, 2..=1024)",
                index: 0,
                value: crop as f64,
            });
        }
        self.crop = crop;
        Ok(self)
    }

    fn load(bytes: &'a [u8], given: Option<&Architecture>, delta_max: f32) -> Result<Self> {
        if !(delta_max.is_finite() && delta_max > 0.0 && delta_max <= 1.0) {
            return Err(Error::OutOfRange {
                what: "delta_max (0 < δ_max <= 1)",
                index: 0,
                value: f64::from(delta_max),
            });
        }
        let header = Header::parse(bytes)?;
        let stated = match header.meta.architecture {
            Some((raw, at)) => {
                let mut buf = [0u8; MAX_ARCH_JSON];
                let n = unescape(raw, at, &mut buf)?;
                Some((Architecture::from_json(&buf[..n], at)?, at))
            }
            None => None,
        };
        let arch = match (given, stated) {
            (Some(g), Some((s, at))) if *g != s => {
                return Err(Error::InvalidWeights {
                    what: "the architecture in __metadata__ differs from the one given",
                    name: Name::from("architecture"),
                    offset: at,
                });
            }
            (Some(g), _) => *g,
            (None, Some((s, _))) => s,
            (None, None) => {
                return Err(Error::InvalidWeights {
                    what: "no architecture in __metadata__",
                    name: Name::from("architecture"),
                    offset: 8,
                });
            }
        };
        arch.validate()?;
        let stated_guidance = match header.meta.guidance_mode {
            Some((raw, at)) => Some(
                core::str::from_utf8(raw)
                    .ok()
                    .and_then(|t| t.parse::<GuidanceMode>().ok())
                    .ok_or(Error::InvalidWeights {
                        what: "metadata: guidance_mode is not \"window\" or \"causal\"",
                        name: Name::from("guidance_mode"),
                        offset: at,
                    })?,
            ),
            None => None,
        };
        let stated_stride = match header.meta.obs_stride {
            Some((raw, at)) => {
                let s = core::str::from_utf8(raw)
                    .ok()
                    .filter(|t| !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit()))
                    .and_then(|t| t.parse::<usize>().ok())
                    .ok_or(Error::InvalidWeights {
                        what: "metadata: obs_stride is not a positive integer",
                        name: Name::from("obs_stride"),
                        offset: at,
                    })?;
                check_stride(s, at)?;
                Some(s)
            }
            None => None,
        };
        let count = arch.tensor_count();
        if count > MAX_TENSORS {
            return Err(Error::CapacityExceeded {
                what: "tensors",
                capacity: MAX_TENSORS,
                requested: count,
            });
        }
        let data = header.data;
        let data_start = bytes.len() - data.len();
        let mut tensors = [Tensor::default(); MAX_TENSORS];
        header.entries(&mut |e| {
            let bad = |what| Error::InvalidWeights {
                what,
                name: Name::from_bytes(e.name),
                offset: e.at,
            };
            let (slot, spec) = arch
                .slot_of(e.name)
                .and_then(|k| Some((k, arch.tensor(k)?)))
                .filter(|(_, s)| s.name.as_str().as_bytes() == e.name)
                .ok_or_else(|| bad("unexpected tensor name"))?;
            if !tensors[slot].is_empty() {
                return Err(bad("duplicate tensor"));
            }
            if e.dtype != b"F32" {
                return Err(bad("dtype is not F32"));
            }
            if e.shape != spec.shape {
                return Err(bad("shape does not match the architecture"));
            }
            if e.begin > e.end || e.end > data.len() {
                return Err(bad("data offsets outside the data section"));
            }
            if e.end - e.begin != spec.shape.numel().saturating_mul(4) {
                return Err(bad("data size does not match the shape"));
            }
            tensors[slot] = Tensor::from_le_bytes(&data[e.begin..e.end])?;
            Ok(())
        })?;
        // Every tensor present (each was bound at most once above) ...
        let mut total = 0usize;
        for (k, t) in tensors[..count].iter().enumerate() {
            if t.is_empty() {
                let name = arch.tensor(k).map_or(Name::EMPTY, |s| s.name);
                return Err(Error::InvalidWeights {
                    what: "missing tensor",
                    name,
                    offset: 8,
                });
            }
            total += t.as_bytes().len();
        }
        // ... pairwise disjoint ...
        let begin = |t: &Tensor<'_>| t.as_bytes().as_ptr() as usize - data.as_ptr() as usize;
        for (k, a) in tensors[..count].iter().enumerate() {
            let (a0, a1) = (begin(a), begin(a) + a.as_bytes().len());
            for b in &tensors[k + 1..count] {
                let (b0, b1) = (begin(b), begin(b) + b.as_bytes().len());
                if a0 < b1 && b0 < a1 {
                    return Err(Error::InvalidWeights {
                        what: "tensors overlap",
                        name: arch.tensor(k).map_or(Name::EMPTY, |s| s.name),
                        offset: data_start + a0,
                    });
                }
            }
        }
        // ... covering the data section (safetensors allows no holes) ...
        if total != data.len() {
            return Err(Error::InvalidWeights {
                what: "the data section has bytes no tensor uses",
                name: Name::EMPTY,
                offset: data_start,
            });
        }
        // ... and finite.
        for (k, t) in tensors[..count].iter().enumerate() {
            if let Some(i) = t.iter().position(|v| !v.is_finite()) {
                return Err(Error::InvalidWeights {
                    what: "non-finite weight",
                    name: arch.tensor(k).map_or(Name::EMPTY, |s| s.name),
                    offset: data_start + begin(t) + 4 * i,
                });
            }
        }
        Ok(Self {
            arch,
            crop: CROP,
            delta_max,
            guidance: stated_guidance.unwrap_or_default(),
            obs_stride: stated_stride.unwrap_or(1),
            stated_guidance,
            stated_stride,
            tensors,
        })
    }

    /// The model's [`ModelLayout`]: where its tensors lie in `bytes`, the bytes it was
    /// loaded from (an error if a tensor lies outside them).
    pub fn layout(&self, bytes: &[u8]) -> Result<ModelLayout> {
        let base = bytes.as_ptr() as usize;
        let mut ranges = [(0, 0); MAX_TENSORS];
        for (k, (r, t)) in ranges.iter_mut().zip(&self.tensors).enumerate() {
            let t = t.as_bytes();
            if t.is_empty() {
                continue;
            }
            let start = (t.as_ptr() as usize).checked_sub(base);
            *r = match start.filter(|&s| s.checked_add(t.len()).is_some_and(|e| e <= bytes.len())) {
                Some(start) => (start, t.len()),
                None => {
                    return Err(Error::InvalidWeights {
                        what: "a tensor lies outside the bytes given for the model's layout",
                        name: self.arch.tensor(k).map_or(Name::EMPTY, |s| s.name),
                        offset: 0,
                    });
                }
            };
        }
        Ok(ModelLayout {
            arch: self.arch,
            crop: self.crop,
            delta_max: self.delta_max,
            guidance: self.guidance,
            obs_stride: self.obs_stride,
            stated_guidance: self.stated_guidance,
            stated_stride: self.stated_stride,
            len: bytes.len(),
            ranges,
        })
    }

    /// The guidance mode the model was trained with (method.md §4): from the weights'
    /// `__metadata__` or [`with_guidance`](Self::with_guidance), else `window`.
    pub fn guidance(&self) -> GuidanceMode {
        self.guidance
    }

    /// The observation stride `S` (data-format.md §4): from the weights' `__metadata__`
    /// or [`with_obs_stride`](Self::with_obs_stride), else 1. Only the frames that
    /// [`kept_frame`] selects enter the encoder; each uses its frame index as its
    /// position-embedding row.
    pub fn obs_stride(&self) -> usize {
        self.obs_stride
    }

    /// The architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.arch
    }

    /// The crop size `S`.
    pub fn crop(&self) -> usize {
        self.crop
    }

    /// `δ_max`, the largest step (normalised units).
    pub fn delta_max(&self) -> f32 {
        self.delta_max
    }

    /// `D`, the length of `z_ctx`.
    pub fn d_model(&self) -> usize {
        self.arch.d_model
    }

    /// Values of one observed frame, `4 S²`.
    pub fn frame_len(&self) -> usize {
        4 * self.crop * self.crop
    }

    /// Convolution `i` of the CNN (`0 .. n_convs`) with the side of its square input, as
    /// the encoder runs it (for per-layer benchmarks and reports).
    pub fn conv_layer(&self, i: usize) -> Result<(Conv3x3<'a>, usize)> {
        if i >= self.arch.n_convs() {
            return Err(Error::Unsupported {
                what: "convolution index past the CNN",
            });
        }
        let side = self.arch.cnn_strides.as_slice()[..i]
            .iter()
            .fold(self.crop, |h, &s| (h - 1) / s + 1);
        Ok((self.conv(i)?, side))
    }

    /// How the Cortex-M's CNN ([`Self::cnn`]) lays out the planes of convolution
    /// `i` of `n_convs` with `side × side` inputs: the first reads the frame
    /// ([`nn::direct_reads`] chooses directly or through a padded copy), the others the
    /// previous layer's padded output; every layer but the last writes padded planes.
    pub fn padded_chain_layout(&self, i: usize, side: usize) -> nn::PlaneLayout {
        let ch = self.arch.cnn_channels.as_slice();
        let read = if i > 0 {
            nn::PlaneRead::Padded
        } else if nn::direct_reads(self.arch.cnn_strides.as_slice()[0], side, side, ch[1]) {
            nn::PlaneRead::Direct
        } else {
            nn::PlaneRead::Copy
        };
        nn::PlaneLayout {
            read,
            pad_out: i + 1 < self.arch.n_convs(),
        }
    }

    /// Multiply-accumulates of the convolutions of one frame.
    pub fn conv_macs(&self) -> u64 {
        let ch = self.arch.cnn_channels.as_slice();
        let mut h = self.crop as u64;
        let mut macs = 0u64;
        for (i, &s) in self.arch.cnn_strides.as_slice().iter().enumerate() {
            h = (h - 1) / s as u64 + 1;
            macs += h * h * ch[i] as u64 * ch[i + 1] as u64 * 9;
        }
        macs
    }

    /// The `f32` count of the scratch buffer that [`encode`](Self::encode) (up to `max_t`
    /// frames), [`step`](Self::step) and [`frame_features`](Self::frame_features) need
    /// (saturates at `usize::MAX` for impossible sizes).
    pub fn scratch_len(&self, max_t: usize) -> usize {
        self.encode_len(max_t).max(self.step_regions().total())
    }

    /// What [`encode`](Self::encode) of up to `max_t` frames needs: a stream's memory
    /// whose per-frame work region is at least the batch's
    /// ([`batch_regions`](Self::batch_regions)).
    fn encode_len(&self, max_t: usize) -> usize {
        let n = stream::slots(max_t, self.obs_stride);
        let stream = self.stream_regions(max_t);
        let work = stream.len(4).max(self.batch_regions(n, n).total());
        stream.start(4).saturating_add(work)
    }

    /// The `f32` count of the scratch buffer that [`step`](Self::step) alone needs: no
    /// CNN buffers, so far less than [`scratch_len`](Self::scratch_len). A device that
    /// encodes with a [`Stream`] can run its rollout on this much.
    pub fn step_scratch_len(&self) -> usize {
        self.step_regions().total()
    }

    /// The `f32` count of the memory of a [`Stream`] of up to `max_t` frames.
    pub fn stream_len(&self, max_t: usize) -> usize {
        self.stream_regions(max_t).total()
    }

    /// A stream's memory: keys/values `[L, slots, 2D]`, features `[slots, F]`, outputs
    /// `[slots, D]`, the repacked convolution weights, and the per-frame work.
    pub(crate) fn stream_regions(&self, max_t: usize) -> Regions<5> {
        let a = &self.arch;
        let n = stream::slots(max_t, self.obs_stride);
        Regions::new([
            a.n_layers.saturating_mul(n).saturating_mul(2 * a.d_model),
            n.saturating_mul(a.cnn_feat),
            n.saturating_mul(a.d_model),
            self.packed_len(),
            self.work_len(n),
        ])
    }

    /// The work of one pushed frame: the CNN, or the hidden row followed by the embedding
    /// and then the attention work (which reuse the same values).
    fn work_len(&self, slots: usize) -> usize {
        self.cnn_regions()
            .total()
            .max(self.frame_regions(slots).total())
    }

    /// The hidden row `[D]` and the space the embedding and the layers take in turn.
    fn frame_regions(&self, slots: usize) -> Regions<2> {
        let union = self
            .embed_regions()
            .total()
            .max(self.attn_regions(slots).total());
        Regions::new([self.arch.d_model, union])
    }

    /// The work of a whole observation's `n` tokens in a stream of `slots` slots
    /// (`StreamState::push_all`): hidden rows `[n, D]`, embedding inputs
    /// `[n, F + Oc]`, the coordinate encoder's work, q k v `[n, 3D]`, attention outputs
    /// `[n, D]`, layer outputs `[n, D]`, feed-forward hidden `[n, d_ff]`, and one
    /// attention score per slot.
    pub(crate) fn batch_regions(&self, n: usize, slots: usize) -> Regions<8> {
        let a = &self.arch;
        let rows = |w: usize| n.saturating_mul(w);
        Regions::new([
            rows(a.d_model),
            rows(a.cnn_feat + a.coord_out),
            self.coord_regions().total(),
            rows(3 * a.d_model),
            rows(a.d_model),
            rows(a.d_model),
            rows(a.d_ff),
            slots,
        ])
    }

    /// The frame embedding: its input `[F + Oc]` and the coordinate encoder's work.
    fn embed_regions(&self) -> Regions<2> {
        let a = &self.arch;
        Regions::new([a.cnn_feat + a.coord_out, self.coord_regions().total()])
    }

    /// A Transformer layer: q, k, v `[3D]`, attention output, layer output, feed-forward
    /// hidden, and one attention score per cache slot.
    fn attn_regions(&self, slots: usize) -> Regions<5> {
        let a = &self.arch;
        Regions::new([3 * a.d_model, a.d_model, a.d_model, a.d_ff, slots])
    }

    /// A coordinate encoder: features `[4Q]`, hidden `[H]`.
    fn coord_regions(&self) -> Regions<2> {
        Regions::new([self.arch.coord_in(), self.arch.coord_hidden])
    }

    /// The `f32` count of every convolution's repacked weights ([`Conv3x3::pack`]), which
    /// a stream keeps so that each frame's CNN pass reads them ready-made.
    pub(crate) fn packed_len(&self) -> usize {
        let ch = self.arch.cnn_channels.as_slice();
        (0..self.arch.n_convs()).fold(0usize, |n, i| {
            n.saturating_add(ch[i].saturating_mul(9).saturating_mul(ch[i + 1]))
        })
    }

    /// Convolution `i` of the CNN.
    fn conv(&self, i: usize) -> Result<Conv3x3<'a>> {
        let ch = self.arch.cnn_channels.as_slice();
        let k = self.arch.conv_slot(i);
        Conv3x3::new(
            self.tensors[k],
            self.tensors[k + 1],
            ch[i],
            ch[i + 1],
            self.arch.cnn_strides.as_slice()[i],
        )
    }

    /// Repacks every convolution's weights into `packed` ([`packed_len`](Self::packed_len)
    /// values), layer after layer.
    pub(crate) fn pack_convs(&self, packed: &mut [f32]) -> Result<()> {
        let mut rest = packed;
        for i in 0..self.arch.n_convs() {
            let conv = self.conv(i)?;
            let (mine, tail) = take(rest, conv.packed_len(), "packed convolution weights")?;
            conv.pack(mine)?;
            rest = tail;
        }
        Ok(())
    }

    /// CNN sizes: (largest activation, largest convolution work buffer). With
    /// [`PADDED_CHAIN`] the activations between layers are zero-padded planes and only
    /// the first layer may need work (its padded copy of the frame).
    fn cnn_sizes(&self) -> (usize, usize) {
        let ch = self.arch.cnn_channels.as_slice();
        let n = self.arch.n_convs();
        let (mut h, mut act, mut work) = (self.crop, 0usize, 0usize);
        for (i, &s) in self.arch.cnn_strides.as_slice().iter().enumerate() {
            let ho = (h - 1) / s + 1;
            if PADDED_CHAIN {
                let edge = if i + 1 < n { ho.saturating_add(2) } else { ho };
                act = act.max(ch[i + 1].saturating_mul(edge).saturating_mul(edge));
                if i == 0 && self.padded_chain_layout(0, h).read == nn::PlaneRead::Copy {
                    let padded = h.saturating_add(2);
                    work = ch[0].saturating_mul(padded).saturating_mul(padded);
                }
            } else {
                act = act.max(ch[i + 1].saturating_mul(ho).saturating_mul(ho));
                work = work.max(nn::Conv3x3::packed_work_len_for(ch[i], s, h, h));
            }
            h = ho;
        }
        (act, work)
    }

    /// The CNN's work: two activation buffers, the convolution work and the pooled
    /// feature.
    fn cnn_regions(&self) -> Regions<4> {
        let (act, work) = self.cnn_sizes();
        let last = self.arch.cnn_channels.as_slice()[self.arch.n_convs()];
        Regions::new([act, act, work, last])
    }

    fn head_width(&self) -> usize {
        let a = &self.arch;
        a.dir_hidden
            .as_slice()
            .iter()
            .chain(a.mag_hidden.as_slice())
            .fold(N_ACTIONS, |m, &h| m.max(h))
    }

    /// A policy step: the state, the coordinate encoders' work and two head buffers.
    fn step_regions(&self) -> Regions<4> {
        let hw = self.head_width();
        Regions::new([self.arch.d_state(), self.coord_regions().total(), hw, hw])
    }

    fn linear(&self, slot: usize, n_in: usize, n_out: usize) -> Result<Linear<'a>> {
        Linear::new(self.tensors[slot], self.tensors[slot + 1], n_in, n_out)
    }

    fn norm(&self, slot: usize, x: &mut [f32]) -> Result<()> {
        nn::layer_norm(x, self.tensors[slot], self.tensors[slot + 1])
    }

    /// The per-frame CNN feature (`F` values, after `cnn_proj`) of one observed frame
    /// (`4 S²` values, CHW). `scratch` as for [`scratch_len`](Self::scratch_len) (any `T`).
    pub fn frame_features(
        &self,
        image: &[f32],
        scratch: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        if image.len() != self.frame_len() {
            return Err(Error::LengthMismatch {
                what: "frame values vs 4 S²",
                expected: self.frame_len(),
                found: image.len(),
            });
        }
        check_finite("frame", image)?;
        if out.len() != self.arch.cnn_feat {
            return Err(Error::LengthMismatch {
                what: "CNN feature vs cnn_feat",
                expected: self.arch.cnn_feat,
                found: out.len(),
            });
        }
        let (packed, work) = take(scratch, self.packed_len(), "packed convolution weights")?;
        self.pack_convs(packed)?;
        self.cnn(image, packed, work, out)
    }

    /// The CNN on a checked frame. On the Cortex-M ([`PADDED_CHAIN`]) every layer but the
    /// last writes zero-padded planes ([`nn::PlaneLayout::pad_out`]) that the next reads
    /// as they are ([`Self::padded_chain_layout`]), so no layer copies its input into
    /// padded planes (37 k values a frame of the kf6 student, ~4.6 instructions each
    /// through `memcpy`); the same sums in the same order as the dense chain of the other
    /// targets: the same bits.
    fn cnn(&self, image: &[f32], packed: &[f32], work: &mut [f32], out: &mut [f32]) -> Result<()> {
        let ch = self.arch.cnn_channels.as_slice();
        let [a, b, cw, pooled] = self.cnn_regions().split(work, "CNN work")?;
        let n = self.arch.n_convs();
        let mut h = self.crop;
        let mut offset = 0;
        for (i, &c_in) in ch[..n].iter().enumerate() {
            let conv = self.conv(i)?;
            let layout = PADDED_CHAIN.then(|| self.padded_chain_layout(i, h));
            let len_in = match layout {
                Some(l) if l.read == nn::PlaneRead::Padded => c_in * (h + 2) * (h + 2),
                _ => c_in * h * h,
            };
            let (src, dst): (&[f32], &mut [f32]) = if i == 0 {
                (image, &mut *a)
            } else if i % 2 == 1 {
                (&a[..len_in], &mut *b)
            } else {
                (&b[..len_in], &mut *a)
            };
            let weights =
                packed
                    .get(offset..offset + conv.packed_len())
                    .ok_or(Error::BufferTooSmall {
                        what: "packed convolution weights",
                        needed: offset + conv.packed_len(),
                        available: packed.len(),
                    })?;
            match layout {
                Some(l) => conv.forward_registers_into(l, weights, src, h, h, true, cw, dst)?,
                None => conv.forward_packed(weights, src, h, h, true, cw, dst)?,
            }
            offset += conv.packed_len();
            h = conv.out_size(h);
        }
        let last = if n % 2 == 1 { &*a } else { &*b };
        nn::mean_pool(&last[..ch[n] * h * h], ch[n], h * h, pooled)?;
        let proj = self.arch.after_convs() + slot::PROJ;
        self.linear(proj, ch[n], self.arch.cnn_feat)?
            .forward(pooled, out)
    }

    /// A coordinate encoder (slots `base..base + 4`): features, Linear, ReLU, Linear.
    fn coord(&self, base: usize, p: Point, work: &mut [f32], out: &mut [f32]) -> Result<()> {
        let a = &self.arch;
        let [f, h] = self
            .coord_regions()
            .split(work, "coordinate encoder work")?;
        coords::coord_features(p, f)?;
        self.linear(base, a.coord_in(), a.coord_hidden)?
            .forward(f, h)?;
        nn::relu(h);
        self.linear(base + 2, a.coord_hidden, a.coord_out)?
            .forward(h, out)
    }

    /// `z_ctx` (`D` values) of `T = coords.len()` observed frames `images` (`[T, 4, S, S]`
    /// CHW, RGB / 255 and guidance per the model's mode) with normalised coordinates
    /// `coords`. Under an observation stride `S > 1` only the frames [`kept_frame`]
    /// selects are encoded (the others' images are not read). Never allocates; `scratch`
    /// holds at least [`scratch_len(T)`](Self::scratch_len) values.
    pub fn encode(
        &self,
        images: &[f32],
        coords: &[Point],
        scratch: &mut [f32],
        z_ctx: &mut [f32],
    ) -> Result<()> {
        let t = coords.len();
        if t == 0 {
            return Err(Error::TooFew {
                what: "observed frames",
                needed: 1,
                found: 0,
            });
        }
        let fl = self.frame_len();
        if images.len() != t.saturating_mul(fl) {
            return Err(Error::LengthMismatch {
                what: "images vs T * 4 S²",
                expected: t.saturating_mul(fl),
                found: images.len(),
            });
        }
        if z_ctx.len() != self.d_model() {
            return Err(Error::LengthMismatch {
                what: "z_ctx vs d_model",
                expected: self.d_model(),
                found: z_ctx.len(),
            });
        }
        let mut s = Stream::open(self, t, scratch)?;
        s.push_all(images, coords)?;
        let z = s.z_ctx().ok_or(Error::TooFew {
            what: "observed frames",
            needed: 1,
            found: 0,
        })?;
        z_ctx.copy_from_slice(z);
        Ok(())
    }

    /// One policy step: the 9 direction logits (action order of
    /// [`crate::geometry::ACTIONS`]) and the magnitude `sigmoid(·) δ_max` for state
    /// `(z_ctx, pos, goal, step)`, `step` the step input of
    /// [`architecture().step_inputs`](Architecture::step_inputs) values
    /// ([`StepIndex::input`](crate::step_input::StepIndex::input)). Never allocates.
    pub fn step(
        &self,
        z_ctx: &[f32],
        pos: Point,
        goal: Point,
        step: &[f32],
        scratch: &mut [f32],
    ) -> Result<PolicyOutput> {
        let a = &self.arch;
        let d = a.d_model;
        if z_ctx.len() != d {
            return Err(Error::LengthMismatch {
                what: "z_ctx vs d_model",
                expected: d,
                found: z_ctx.len(),
            });
        }
        check_finite("z_ctx", z_ctx)?;
        check_point("position", pos)?;
        check_point("goal", goal)?;
        if step.len() != a.step_inputs {
            return Err(Error::LengthMismatch {
                what: "step input vs architecture step_inputs",
                expected: a.step_inputs,
                found: step.len(),
            });
        }
        check_finite("step input", step)?;
        let [state, cw, b1, b2] = self.step_regions().split(scratch, "policy step scratch")?;
        let tail = a.after_layers();
        let (z, rest) = state.split_at_mut(d);
        z.copy_from_slice(z_ctx);
        let (e_pos, rest) = rest.split_at_mut(a.coord_out);
        let (e_guid, rest) = rest.split_at_mut(a.coord_out);
        let (e_rel, e_step) = rest.split_at_mut(a.coord_out);
        self.coord(tail + slot::COORD_POS, pos, cw, e_pos)?;
        self.coord(tail + slot::COORD_GUID, goal, cw, e_guid)?;
        self.coord(tail + slot::COORD_REL, goal - pos, cw, e_rel)?;
        let (w, b) = (
            self.tensors[tail + slot::STEP],
            self.tensors[tail + slot::STEP + 1],
        );
        // relu(Σ_j s_j w_ij + b_i): the products in order, then the bias (at width 1
        // `s w + b`, the bits of every bundle before the wider input).
        let width = step.len();
        for (i, (e, b)) in e_step.iter_mut().zip(b.iter()).enumerate() {
            let mut acc = step[0] * w.at(i * width);
            for (j, &x) in step.iter().enumerate().skip(1) {
                acc += x * w.at(i * width + j);
            }
            *e = (acc + b).max(0.0);
        }
        let mut logits = [0.0f32; N_ACTIONS];
        self.head(
            a.dir_slot(),
            a.dir_hidden.as_slice(),
            state,
            b1,
            b2,
            &mut logits,
        )?;
        let mut m = [0.0f32; 1];
        self.head(a.mag_slot(), a.mag_hidden.as_slice(), state, b1, b2, &mut m)?;
        let magnitude = nn::sigmoid(m[0]) * self.delta_max;
        check_finite("logits", &logits)?;
        check_finite("magnitude", &[magnitude])?;
        Ok(PolicyOutput { logits, magnitude })
    }

    /// A policy head: Linear layers with ReLU between them, `state` to `out`.
    fn head(
        &self,
        base: usize,
        hidden: &[usize],
        state: &[f32],
        b1: &mut [f32],
        b2: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        let ds = self.arch.d_state();
        let Some((&first, _)) = hidden.split_first() else {
            return self.linear(base, ds, out.len())?.forward(state, out);
        };
        self.linear(base, ds, first)?
            .forward(state, &mut b1[..first])?;
        nn::relu(&mut b1[..first]);
        for i in 1..hidden.len() {
            let (n_in, n_out) = (hidden[i - 1], hidden[i]);
            let (src, dst): (&[f32], &mut [f32]) = if i % 2 == 1 {
                (&b1[..n_in], &mut b2[..n_out])
            } else {
                (&b2[..n_in], &mut b1[..n_out])
            };
            self.linear(base + 2 * i, n_in, n_out)?.forward(src, dst)?;
            nn::relu(dst);
        }
        let n = hidden.len();
        let last = hidden[n - 1];
        let src = if n % 2 == 1 { &b1[..last] } else { &b2[..last] };
        self.linear(base + 2 * n, last, out.len())?
            .forward(src, out)
    }
}

/// Where a validated [`Model`]'s tensors lie in its weights bytes, and everything else it
/// knows (architecture, crop, `δ_max`, guidance mode, stride), borrowing nothing: a
/// holder of the bytes keeps it beside them and opens the model again at each use with
/// [`open`](Self::open), which only re-slices the bytes (no parsing, no validation;
/// loading validates the whole file and costs about half a streamed frame of the
/// shipped student, opening costs a copy of this value).
///
/// ```
/// # fn run(bytes: &[u8]) -> sutureformer_core::Result<()> {
/// use sutureformer_core::model::Model;
/// let model = Model::from_safetensors(bytes, 0.05)?;
/// let layout = model.layout(bytes)?; // borrows nothing
/// let again = layout.open(bytes)?;
/// assert_eq!(again.architecture(), model.architecture());
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct ModelLayout {
    arch: Architecture,
    crop: usize,
    delta_max: f32,
    guidance: GuidanceMode,
    obs_stride: usize,
    stated_guidance: Option<GuidanceMode>,
    stated_stride: Option<usize>,
    /// The length of the bytes the model was loaded from.
    len: usize,
    /// `(start, length)` of each tensor in those bytes.
    ranges: [(usize, usize); MAX_TENSORS],
}

impl ModelLayout {
    /// The architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.arch
    }

    /// The crop size `S`.
    pub fn crop(&self) -> usize {
        self.crop
    }

    /// The guidance mode ([`Model::guidance`]).
    pub fn guidance(&self) -> GuidanceMode {
        self.guidance
    }

    /// The observation stride ([`Model::obs_stride`]).
    pub fn obs_stride(&self) -> usize {
        self.obs_stride
    }

    /// The model over `bytes`, which must be the bytes the layout was taken from (the
    /// same contents; any address): only their length is checked, every tensor is sliced
    /// where loading found it.
    pub fn open<'a>(&self, bytes: &'a [u8]) -> Result<Model<'a>> {
        if bytes.len() != self.len {
            return Err(Error::LengthMismatch {
                what: "weights bytes vs the model layout's",
                expected: self.len,
                found: bytes.len(),
            });
        }
        let mut tensors = [Tensor::default(); MAX_TENSORS];
        for (t, &(start, len)) in tensors.iter_mut().zip(&self.ranges) {
            let range = bytes.get(start..start + len).ok_or(Error::LengthMismatch {
                what: "weights bytes vs the model layout's",
                expected: self.len,
                found: bytes.len(),
            })?;
            *t = Tensor::from_le_bytes(range)?;
        }
        Ok(Model {
            arch: self.arch,
            crop: self.crop,
            delta_max: self.delta_max,
            guidance: self.guidance,
            obs_stride: self.obs_stride,
            stated_guidance: self.stated_guidance,
            stated_stride: self.stated_stride,
            tensors,
        })
    }
}

/// A [`Model`] with its scratch buffer: the native backend of [`crate::rollout`].
#[derive(Debug)]
pub struct Runtime<'m, 'a, 's> {
    model: &'m Model<'a>,
    scratch: &'s mut [f32],
}

impl<'m, 'a, 's> Runtime<'m, 'a, 's> {
    /// A runtime over `scratch` (at least [`Model::scratch_len`] of the longest
    /// observation it will encode).
    pub fn new(model: &'m Model<'a>, scratch: &'s mut [f32]) -> Self {
        Self { model, scratch }
    }

    /// The model.
    pub fn model(&self) -> &Model<'a> {
        self.model
    }
}

impl Encode for Runtime<'_, '_, '_> {
    type Error = Error;

    fn z_len(&self) -> usize {
        self.model.d_model()
    }

    fn encode(&mut self, images: &[f32], coords: &[Point], z_ctx: &mut [f32]) -> Result<()> {
        self.model.encode(images, coords, self.scratch, z_ctx)
    }
}

impl Policy for Runtime<'_, '_, '_> {
    type Error = Error;

    fn step(
        &mut self,
        z_ctx: &[f32],
        pos: Point,
        goal: Point,
        step: StepIndex,
    ) -> Result<PolicyOutput> {
        let input = step.input(self.model.arch.step_inputs)?;
        self.model
            .step(z_ctx, pos, goal, input.as_slice(), self.scratch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_finite_finds_the_first_bad_value_at_any_index() {
        let mut v = [1.0f32; 200];
        v[7] = f32::MAX;
        v[8] = -f32::MAX;
        v[9] = f32::MIN_POSITIVE / 2.0; // subnormal
        assert!(check_finite("v", &v).is_ok());
        assert!(check_finite("v", &[]).is_ok());
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -f32::NAN] {
            for at in [0, 63, 64, 65, 130, 199] {
                let mut w = v;
                w[at] = bad;
                if at < 199 {
                    w[199] = f32::NAN; // a later bad value does not hide the first
                }
                match check_finite("v", &w) {
                    Err(Error::NonFinite { what, index }) => {
                        assert_eq!((what, index), ("v", at), "{bad} at {at}")
                    }
                    other => panic!("{bad} at {at}: {other:?}"),
                }
            }
        }
    }
}
