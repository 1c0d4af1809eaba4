//! Frame-by-frame encoding with cached CNN features and attention keys/values.

use super::arch::slot;
use super::regions::Regions;
use super::{Model, check_finite, check_point};
use crate::geometry::Point;
use crate::nn;
use crate::observe::GuidanceMode;
use crate::{Error, Result};

/// The counters of a stream: how many frames it holds and where. It borrows nothing —
/// the model and the memory come with each call — so a front end can keep it beside the
/// model's bytes and the memory it owns (a `session::Session` does) and open the
/// [`Model`] only when a call needs it. [`Stream`] is the same with the model and the
/// memory borrowed once.
///
/// Memory comes from the caller ([`Model::stream_len`]`(capacity)` values) and holds, per
/// cached frame, the CNN feature, every layer's key and value, and the output after the
/// final LayerNorm (the `z_ctx` of that prefix); [`new`](Self::new) also repacks the
/// model's convolution weights into it. Every later call must pass that memory and the
/// model the state was opened with: a model of another shape (crop, stride, widths,
/// memory size) is refused, and one with other weights would read the first one's
/// packed convolutions.
///
/// Observation stride `S` ([`Model::obs_stride`], data-format.md §4): frames `0, S, 2S, …`
/// enter the cache. A newest frame off the stride is still encoded — it attends to the
/// cache and to itself, exactly as it would as the last frame of an observation — but
/// does not enter the cache: the next frame replaces it. So after every push,
/// [`z_ctx`](Self::z_ctx) is the `z_ctx` of the observation that ends at that frame.
///
/// A full [`Model::encode`] pushes the frames that [`super::kept_frame`] selects all at
/// once (`push_all`: the same operations in the same order on each
/// token, the Linears on all tokens together), so the streamed `z_ctx` equals it bit for
/// bit.
///
/// ```no_run
/// use sutureformer_core::geometry::Point;
/// use sutureformer_core::model::{Model, StreamState};
/// # fn run(model: &Model<'_>, frame: &[f32]) -> sutureformer_core::Result<()> {
/// let mut memory = vec![0.0; model.stream_len(64)];
/// let mut state = StreamState::new(model, 64, &mut memory)?; // the model must be `causal`
/// state.push(model, &mut memory, frame, Point::new(0.4, 0.6))?;
/// let z_ctx = state.z_ctx(&memory);
/// # let _ = z_ctx; Ok(()) }
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamState {
    /// The shape of the model the memory was laid out and packed for: crop, stride and
    /// [`Model::stream_len`]`(capacity)`.
    crop: usize,
    stride: usize,
    memory_len: usize,
    /// Where the features and the outputs start in the memory, and their widths.
    feats: usize,
    outs: usize,
    feat_len: usize,
    d_model: usize,
    capacity: usize,
    /// Frames pushed (video frames, on and off the stride).
    len: usize,
    /// Cache slots filled by on-stride frames.
    cached: usize,
    /// Whether the newest frame sits, off the stride, in slot `cached`.
    pending: bool,
}

/// Cache slots a stream of `capacity` frames needs at stride `stride`: every on-stride
/// frame, plus one for a newest frame off the stride.
pub(crate) fn slots(capacity: usize, stride: usize) -> usize {
    match (capacity, stride) {
        (0, _) => 0,
        (c, 0 | 1) => c,
        (c, s) => (c - 1) / s + 2,
    }
}

/// Region indices of a stream's memory (see [`Model::stream_regions`]).
mod region {
    pub const FEATS: usize = 1;
    pub const OUTS: usize = 2;
    pub const PACKED: usize = 3;
    pub const WORK: usize = 4;
}

/// The error of a model that does not fit a stream state's memory.
const OTHER_MODEL: Error = Error::Unsupported {
    what: "a stream state with a model of another shape than the one it was opened with",
};

impl StreamState {
    /// An empty stream for up to `capacity` frames (at most the position table) over
    /// `memory` (at least [`Model::stream_len`]`(capacity)` values). The model's guidance
    /// mode ([`Model::guidance`], from its manifest or metadata) must be `causal`: under
    /// `window` every frame's guidance channel changes as points arrive, so cached
    /// features go stale.
    pub fn new(model: &Model<'_>, capacity: usize, memory: &mut [f32]) -> Result<Self> {
        if model.guidance() != GuidanceMode::Causal {
            return Err(Error::Unsupported {
                what: "streaming a window-guidance model (only causal models stream; encode every time)",
            });
        }
        Self::open(model, capacity, memory)
    }

    /// A stream without the mode check (for full encodes).
    pub(crate) fn open(model: &Model<'_>, capacity: usize, memory: &mut [f32]) -> Result<Self> {
        if capacity > model.arch.max_len {
            return Err(Error::CapacityExceeded {
                what: "observed frames (position table rows)",
                capacity: model.arch.max_len,
                requested: capacity,
            });
        }
        let regions = model.stream_regions(capacity);
        let [_, _, _, packed, _] = regions.split(memory, "stream memory")?;
        model.pack_convs(packed)?;
        Ok(Self {
            crop: model.crop,
            stride: model.obs_stride,
            memory_len: regions.total(),
            feats: regions.start(region::FEATS),
            outs: regions.start(region::OUTS),
            feat_len: model.arch.cnn_feat,
            d_model: model.arch.d_model,
            capacity,
            len: 0,
            cached: 0,
            pending: false,
        })
    }

    /// Frames pushed so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no frame has been pushed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The most frames the stream holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Forgets the frames from `len` on (e.g. to seek back). `len` is at most
    /// [`len`](Self::len), and frame `len - 1` must be one whose output is still held: on
    /// the stride, or the newest frame.
    pub fn rewind(&mut self, len: usize) -> Result<()> {
        if len > self.len {
            return Err(Error::OutOfRange {
                what: "stream rewind length",
                index: 0,
                value: len as f64,
            });
        }
        if len == self.len {
            return Ok(());
        }
        let s = self.stride.max(1);
        if len > 0 && !(len - 1).is_multiple_of(s) {
            return Err(Error::OutOfRange {
                what: "stream rewind length (frame len - 1 is off the stride and was not kept)",
                index: 0,
                value: len as f64,
            });
        }
        self.len = len;
        self.cached = if len == 0 { 0 } else { (len - 1) / s + 1 };
        self.pending = false;
        Ok(())
    }

    /// Forgets every frame (what [`rewind`](Self::rewind)`(0)` does, which cannot fail).
    pub fn clear(&mut self) {
        self.len = 0;
        self.cached = 0;
        self.pending = false;
    }

    /// The cache slot that holds frame `t`'s data, if it is still held.
    fn slot_of(&self, t: usize) -> Option<usize> {
        let s = self.stride.max(1);
        if t >= self.len {
            None
        } else if self.pending && t + 1 == self.len {
            Some(self.cached)
        } else if t.is_multiple_of(s) {
            Some(t / s)
        } else {
            None
        }
    }

    /// The CNN feature (`F` values) of frame `t` in the stream's `memory` (`None` unless
    /// it is held: on the stride, or the newest frame; or when `memory` is too short).
    pub fn features<'s>(&self, memory: &'s [f32], t: usize) -> Option<&'s [f32]> {
        let (f, k) = (self.feat_len, self.slot_of(t)?);
        memory.get(self.feats + k * f..self.feats + (k + 1) * f)
    }

    /// The output of frame `t` after the final LayerNorm, in the stream's `memory`: the
    /// `z_ctx` of the observation that ends at frame `t` (`None` unless it is held, as for
    /// [`features`](Self::features)).
    pub fn output<'s>(&self, memory: &'s [f32], t: usize) -> Option<&'s [f32]> {
        let (d, k) = (self.d_model, self.slot_of(t)?);
        memory.get(self.outs + k * d..self.outs + (k + 1) * d)
    }

    /// `z_ctx` of all frames so far, in the stream's `memory` (`None` before the first).
    pub fn z_ctx<'s>(&self, memory: &'s [f32]) -> Option<&'s [f32]> {
        self.len.checked_sub(1).and_then(|t| self.output(memory, t))
    }

    /// Appends frame `image` (`4 S²` values, CHW) observed at normalised `coord`: one CNN
    /// pass of `model` and attention over the cached frames, in the stream's `memory`.
    pub fn push(
        &mut self,
        model: &Model<'_>,
        memory: &mut [f32],
        image: &[f32],
        coord: Point,
    ) -> Result<()> {
        self.push_at(model, memory, self.len, image, coord)
    }

    /// Whether `m` has the shape this state's memory was laid out for.
    fn check_model(&self, m: &Model<'_>) -> Result<()> {
        let a = &m.arch;
        let same = m.crop == self.crop
            && m.obs_stride == self.stride
            && (a.d_model, a.cnn_feat) == (self.d_model, self.feat_len)
            && m.stream_len(self.capacity) == self.memory_len;
        if same { Ok(()) } else { Err(OTHER_MODEL) }
    }

    /// Pushes into this empty state every frame of the observation `images` (`[T, 4 S²]`)
    /// at `coords` (`[T]`) that [`super::kept_frame`] keeps — the state and the bits of
    /// [`push_at`](Self::push_at) of each kept frame in turn — but runs each Transformer
    /// layer on all of them at once: every Linear walks its weights once for all tokens
    /// ([`nn::Linear::forward_many`]) instead of once per token. Each token's sums are
    /// the same in the same order, and token `j` attends to the keys and values of tokens
    /// `0..=j` as a push would, so the outputs are the same bits. `memory` holds the
    /// stream's memory followed by the batch's work ([`Model::scratch_len`]`(T)`).
    pub(crate) fn push_all(
        &mut self,
        m: &Model<'_>,
        memory: &mut [f32],
        images: &[f32],
        coords: &[Point],
    ) -> Result<()> {
        self.check_model(m)?;
        if self.len != 0 {
            return Err(Error::Unsupported {
                what: "pushing a whole observation into a stream that holds frames",
            });
        }
        let t = coords.len();
        if t > self.capacity {
            return Err(Error::CapacityExceeded {
                what: "stream frames",
                capacity: self.capacity,
                requested: t,
            });
        }
        // `images.len() == T · frame_len` is checked by `Model::encode`, the only caller;
        // other lengths give wrong frames, never a panic (`chunks_exact`).
        let fl = m.frame_len();
        let a = &m.arch;
        let (d, f, stride) = (a.d_model, a.cnn_feat, m.obs_stride());
        let slots = slots(self.capacity, stride);
        let stream = m.stream_regions(self.capacity);
        let available = memory.len();
        let (head, work) = memory
            .split_at_mut_checked(stream.start(region::WORK))
            .ok_or(Error::BufferTooSmall {
                what: "stream memory",
                needed: stream.total(),
                available,
            })?;
        let [kv, feats, outs, packed] = Regions::new([
            stream.len(0),
            stream.len(region::FEATS),
            stream.len(region::OUTS),
            stream.len(region::PACKED),
        ])
        .split(head, "stream memory")?;
        let kept = || {
            images
                .chunks_exact(fl)
                .zip(coords)
                .enumerate()
                .filter(|&(k, _)| super::kept_frame(k, t, stride))
        };
        // The CNN of every kept frame, into the feature cache.
        let mut n = 0;
        for (_, (image, &c)) in kept() {
            check_finite("frame", image)?;
            check_point("coordinate", c)?;
            let feat = feats
                .get_mut(n * f..(n + 1) * f)
                .ok_or(Error::CapacityExceeded {
                    what: "stream cache slots",
                    capacity: slots,
                    requested: n + 1,
                })?;
            m.cnn(image, packed, work, feat)?;
            n += 1;
        }
        let [h, cat, cw, qkv, o, tmp, ff, scores] =
            m.batch_regions(n, slots).split(work, "encode work")?;
        // The embeddings: [feature | coordinate encoding] -> obs_proj, plus the position
        // row of each token's frame index.
        let w_cat = f + a.coord_out;
        for (j, (_, (_, &c))) in kept().enumerate() {
            let cat_j = &mut cat[j * w_cat..][..w_cat];
            cat_j[..f].copy_from_slice(&feats[j * f..][..f]);
            m.coord(
                m.arch.after_convs() + slot::COORD_OBS,
                c,
                cw,
                &mut cat_j[f..],
            )?;
        }
        let after = a.after_convs();
        m.linear(after + slot::OBS_PROJ, w_cat, d)?
            .forward_many(n, cat, h)?;
        for ((k, _), h_j) in kept().zip(h.chunks_exact_mut(d)) {
            let pos = m.tensors[after + slot::POS_TABLE].slice(k * d, d).ok_or(
                Error::CapacityExceeded {
                    what: "observed frames (position table rows)",
                    capacity: a.max_len,
                    requested: k + 1,
                },
            )?;
            for (x, p) in h_j.iter_mut().zip(pos.iter()) {
                *x += p;
            }
        }
        for l in 0..a.n_layers {
            let base = a.layer_slot(l);
            m.linear(base + slot::IN_PROJ, d, 3 * d)?
                .forward_many(n, h, qkv)?;
            let kvl = &mut kv[l * slots * 2 * d..][..slots * 2 * d];
            for (j, qkv_j) in qkv.chunks_exact(3 * d).enumerate() {
                kvl[j * 2 * d..][..2 * d].copy_from_slice(&qkv_j[d..]);
            }
            for (j, (qkv_j, o_j)) in qkv
                .chunks_exact(3 * d)
                .zip(o.chunks_exact_mut(d))
                .enumerate()
            {
                let visible = &kvl[..(j + 1) * 2 * d];
                nn::attend(&qkv_j[..d], visible, a.n_heads, &mut scores[..j + 1], o_j)?;
            }
            m.linear(base + slot::OUT_PROJ, d, d)?
                .forward_many(n, o, tmp)?;
            for (x, y) in h.iter_mut().zip(tmp.iter()) {
                *x += y;
            }
            for h_j in h.chunks_exact_mut(d) {
                m.norm(base + slot::NORM1, h_j)?;
            }
            m.linear(base + slot::FF0, d, a.d_ff)?
                .forward_many(n, h, ff)?;
            nn::gelu(ff);
            m.linear(base + slot::FF1, a.d_ff, d)?
                .forward_many(n, ff, tmp)?;
            for (x, y) in h.iter_mut().zip(tmp.iter()) {
                *x += y;
            }
            for h_j in h.chunks_exact_mut(d) {
                m.norm(base + slot::NORM2, h_j)?;
            }
        }
        for (out, h_j) in outs.chunks_exact_mut(d).zip(h.chunks_exact(d)) {
            out.copy_from_slice(h_j);
            m.norm(a.after_layers() + slot::FINAL_NORM, out)?;
        }
        self.len = t;
        self.pending = t > 0 && !(t - 1).is_multiple_of(stride);
        self.cached = n - usize::from(self.pending);
        Ok(())
    }

    /// Appends frame `t` (at least [`len`](Self::len)); frames skipped on the way must lie
    /// off the stride (a full encode skips them; they would not enter the cache).
    pub(crate) fn push_at(
        &mut self,
        m: &Model<'_>,
        memory: &mut [f32],
        t: usize,
        image: &[f32],
        coord: Point,
    ) -> Result<()> {
        self.check_model(m)?;
        let a = &m.arch;
        let stride = m.obs_stride();
        if t >= self.capacity {
            return Err(Error::CapacityExceeded {
                what: if self.capacity == a.max_len {
                    "observed frames (position table rows)"
                } else {
                    "stream frames"
                },
                capacity: self.capacity,
                requested: t + 1,
            });
        }
        // Every on-stride frame from `len` up to (excluding) `t` would be missing.
        let next_on_stride = self.len.div_ceil(stride) * stride;
        if next_on_stride < t {
            return Err(Error::OutOfRange {
                what: "frame index (an on-stride frame before it was not pushed)",
                index: t,
                value: t as f64,
            });
        }
        if image.len() != m.frame_len() {
            return Err(Error::LengthMismatch {
                what: "frame values vs 4 S²",
                expected: m.frame_len(),
                found: image.len(),
            });
        }
        check_finite("frame", image)?;
        check_point("coordinate", coord)?;
        let (d, f) = (a.d_model, a.cnn_feat);
        let slots = slots(self.capacity, stride);
        let k = self.cached; // the slot this frame uses (replacing an off-stride newest)
        let [kv, feats, outs, packed, work] = m
            .stream_regions(self.capacity)
            .split(memory, "stream memory")?;
        let feat = &mut feats[k * f..][..f];
        m.cnn(image, packed, work, feat)?;

        let after = a.after_convs();
        let [h, union] = m.frame_regions(slots).split(work, "frame work")?;
        {
            let [cat, cw] = m.embed_regions().split(union, "frame embedding")?;
            let (cat_f, cat_c) = cat.split_at_mut(f);
            cat_f.copy_from_slice(feat);
            m.coord(after + slot::COORD_OBS, coord, cw, cat_c)?;
            m.linear(after + slot::OBS_PROJ, f + a.coord_out, d)?
                .forward(cat, h)?;
            // The position-embedding row is the frame index (data-format.md §4).
            let pos = m.tensors[after + slot::POS_TABLE].slice(t * d, d).ok_or(
                Error::CapacityExceeded {
                    what: "observed frames (position table rows)",
                    capacity: a.max_len,
                    requested: t + 1,
                },
            )?;
            for (x, p) in h.iter_mut().zip(pos.iter()) {
                *x += p;
            }
        }
        let [qkv, o, tmp, ff, scores] = m.attn_regions(slots).split(union, "attention work")?;
        let scores = &mut scores[..k + 1];
        for l in 0..a.n_layers {
            let base = a.layer_slot(l);
            m.linear(base + slot::IN_PROJ, d, 3 * d)?.forward(h, qkv)?;
            let kvl = &mut kv[l * slots * 2 * d..][..slots * 2 * d];
            kvl[k * 2 * d..][..2 * d].copy_from_slice(&qkv[d..]);
            nn::attend(&qkv[..d], &kvl[..(k + 1) * 2 * d], a.n_heads, scores, o)?;
            m.linear(base + slot::OUT_PROJ, d, d)?.forward(o, tmp)?;
            for (x, y) in h.iter_mut().zip(tmp.iter()) {
                *x += y;
            }
            m.norm(base + slot::NORM1, h)?;
            m.linear(base + slot::FF0, d, a.d_ff)?.forward(h, ff)?;
            nn::gelu(ff);
            m.linear(base + slot::FF1, a.d_ff, d)?.forward(ff, tmp)?;
            for (x, y) in h.iter_mut().zip(tmp.iter()) {
                *x += y;
            }
            m.norm(base + slot::NORM2, h)?;
        }
        let out = &mut outs[k * d..][..d];
        out.copy_from_slice(h);
        m.norm(a.after_layers() + slot::FINAL_NORM, out)?;
        self.len = t + 1;
        self.pending = !t.is_multiple_of(stride);
        if !self.pending {
            self.cached += 1;
        }
        Ok(())
    }
}

/// A [`StreamState`] with its model and memory borrowed: streaming encoder of a
/// `causal`-guidance model whose frames arrive one at a time, each costing one CNN pass
/// plus attention over the cached frames (see [`StreamState`] for the memory, the stride
/// and why the result equals a full [`Model::encode`] bit for bit).
///
/// ```no_run
/// use sutureformer_core::geometry::Point;
/// use sutureformer_core::model::{Model, Stream};
/// # fn run(model: &Model<'_>, frame: &[f32]) -> sutureformer_core::Result<()> {
/// let mut memory = vec![0.0; model.stream_len(64)];
/// let mut stream = Stream::new(model, 64, &mut memory)?; // the model must be `causal`
/// stream.push(frame, Point::new(0.4, 0.6))?;
/// let z_ctx = stream.z_ctx();
/// # let _ = z_ctx; Ok(()) }
/// ```
#[derive(Debug)]
pub struct Stream<'m, 'a, 's> {
    model: &'m Model<'a>,
    memory: &'s mut [f32],
    state: StreamState,
}

impl<'m, 'a, 's> Stream<'m, 'a, 's> {
    /// An empty stream for up to `capacity` frames over `memory`
    /// ([`StreamState::new`]).
    pub fn new(model: &'m Model<'a>, capacity: usize, memory: &'s mut [f32]) -> Result<Self> {
        let state = StreamState::new(model, capacity, memory)?;
        Ok(Self {
            model,
            memory,
            state,
        })
    }

    /// A stream without the mode check (for full encodes).
    pub(crate) fn open(
        model: &'m Model<'a>,
        capacity: usize,
        memory: &'s mut [f32],
    ) -> Result<Self> {
        let state = StreamState::open(model, capacity, memory)?;
        Ok(Self {
            model,
            memory,
            state,
        })
    }

    /// Frames pushed so far.
    pub fn len(&self) -> usize {
        self.state.len()
    }

    /// Whether no frame has been pushed.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }

    /// The most frames the stream holds.
    pub fn capacity(&self) -> usize {
        self.state.capacity()
    }

    /// Forgets the frames from `len` on ([`StreamState::rewind`]).
    pub fn rewind(&mut self, len: usize) -> Result<()> {
        self.state.rewind(len)
    }

    /// The CNN feature (`F` values) of frame `t` (`None` unless it is held: on the
    /// stride, or the newest frame).
    pub fn features(&self, t: usize) -> Option<&[f32]> {
        self.state.features(self.memory, t)
    }

    /// The output of frame `t` after the final LayerNorm: the `z_ctx` of the observation
    /// that ends at frame `t` (`None` unless it is held, as for
    /// [`features`](Self::features)).
    pub fn output(&self, t: usize) -> Option<&[f32]> {
        self.state.output(self.memory, t)
    }

    /// `z_ctx` of all frames so far (`None` before the first).
    pub fn z_ctx(&self) -> Option<&[f32]> {
        self.state.z_ctx(self.memory)
    }

    /// Appends frame `image` (`4 S²` values, CHW) observed at normalised `coord`.
    pub fn push(&mut self, image: &[f32], coord: Point) -> Result<()> {
        self.state.push(self.model, self.memory, image, coord)
    }

    /// Pushes every kept frame of a whole observation into this empty stream
    /// ([`StreamState::push_all`]).
    pub(crate) fn push_all(&mut self, images: &[f32], coords: &[Point]) -> Result<()> {
        self.state.push_all(self.model, self.memory, images, coords)
    }
}

#[cfg(test)]
mod tests {
    use super::slots;

    #[test]
    fn slot_counts() {
        assert_eq!(slots(0, 3), 0);
        assert_eq!(slots(5, 1), 5);
        // Frames 0..5 at stride 3: 0 and 3 cached, plus one off-stride newest.
        assert_eq!(slots(5, 3), 3);
        assert_eq!(slots(1, 3), 2);
        assert_eq!(slots(4, 3), 3);
    }
}
