//! Frame-by-frame encoding with cached CNN features and attention keys/values.

use super::arch::slot;
use super::{Model, check_finite, check_point, take};
use crate::geometry::Point;
use crate::nn;
use crate::observe::GuidanceMode;
use crate::{Error, Result};

/// Streaming encoder of a `causal`-guidance model: frames arrive one at a time and each
/// costs one CNN pass plus attention over the frames so far.
///
/// Memory comes from the caller ([`Model::stream_len`]`(capacity)` values) and holds, per
/// frame, the CNN feature, every layer's key and value, and the output after the final
/// LayerNorm (the `z_ctx` of that prefix). A full [`Model::encode`] runs this same code,
/// so the streamed `z_ctx` equals it bit for bit.
///
/// ```no_run
/// use sutureformer_core::geometry::Point;
/// use sutureformer_core::model::{Model, Stream};
/// use sutureformer_core::observe::GuidanceMode;
/// # fn run(model: &Model<'_>, frame: &[f32]) -> sutureformer_core::Result<()> {
/// let mut memory = vec![0.0; model.stream_len(64)];
/// let mut stream = Stream::new(model, GuidanceMode::Causal, 64, &mut memory)?;
/// stream.push(frame, Point::new(0.4, 0.6))?;
/// let z_ctx = stream.z_ctx();
/// # let _ = z_ctx; Ok(()) }
/// ```
#[derive(Debug)]
pub struct Stream<'m, 'a, 's> {
    model: &'m Model<'a>,
    memory: &'s mut [f32],
    capacity: usize,
    len: usize,
}

impl<'m, 'a, 's> Stream<'m, 'a, 's> {
    /// An empty stream for up to `capacity` frames (at most the position table) over
    /// `memory`. The model's guidance mode must be `causal`: under `window` every
    /// frame's guidance channel changes as points arrive, so cached features go stale.
    pub fn new(
        model: &'m Model<'a>,
        mode: GuidanceMode,
        capacity: usize,
        memory: &'s mut [f32],
    ) -> Result<Self> {
        if mode != GuidanceMode::Causal {
            return Err(Error::Unsupported {
                what: "streaming a window-guidance model (use causal, or encode every time)",
            });
        }
        Self::open(model, capacity, memory)
    }

    /// A stream without the mode check (for full encodes).
    pub(crate) fn open(
        model: &'m Model<'a>,
        capacity: usize,
        memory: &'s mut [f32],
    ) -> Result<Self> {
        if capacity > model.arch.max_len {
            return Err(Error::CapacityExceeded {
                what: "observed frames (position table rows)",
                capacity: model.arch.max_len,
                requested: capacity,
            });
        }
        let needed = model.stream_len(capacity);
        if memory.len() < needed {
            return Err(Error::BufferTooSmall {
                what: "stream memory",
                needed,
                available: memory.len(),
            });
        }
        let stream = Self {
            model,
            memory,
            capacity,
            len: 0,
        };
        let (start, len) = stream.packed_range();
        model.pack_convs(&mut stream.memory[start..start + len])?;
        Ok(stream)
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

    /// Forgets the frames from `len` on (e.g. to seek back); `len` at most [`len`](Self::len).
    pub fn rewind(&mut self, len: usize) -> Result<()> {
        if len > self.len {
            return Err(Error::OutOfRange {
                what: "stream rewind length",
                index: 0,
                value: len as f64,
            });
        }
        self.len = len;
        Ok(())
    }

    /// Where the repacked convolution weights live: after keys/values, features and
    /// outputs (packed once when the stream opens).
    fn packed_range(&self) -> (usize, usize) {
        let a = &self.model.arch;
        let start = self.kv_len() + self.capacity * (a.cnn_feat + a.d_model);
        (start, self.model.packed_len())
    }

    fn kv_len(&self) -> usize {
        let a = &self.model.arch;
        a.n_layers * self.capacity * 2 * a.d_model
    }

    /// The CNN feature (`F` values) of frame `t`.
    pub fn features(&self, t: usize) -> Option<&[f32]> {
        let f = self.model.arch.cnn_feat;
        (t < self.len).then(|| &self.memory[self.kv_len() + t * f..][..f])
    }

    /// The output of frame `t` after the final LayerNorm: the `z_ctx` of frames `0..=t`.
    pub fn output(&self, t: usize) -> Option<&[f32]> {
        let a = &self.model.arch;
        let base = self.kv_len() + self.capacity * a.cnn_feat;
        (t < self.len).then(|| &self.memory[base + t * a.d_model..][..a.d_model])
    }

    /// `z_ctx` of all frames so far (`None` before the first).
    pub fn z_ctx(&self) -> Option<&[f32]> {
        self.len.checked_sub(1).and_then(|t| self.output(t))
    }

    /// Appends frame `image` (`4 S²` values, CHW) observed at normalised `coord`.
    pub fn push(&mut self, image: &[f32], coord: Point) -> Result<()> {
        let m = self.model;
        let a = &m.arch;
        let t = self.len;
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
        if image.len() != m.frame_len() {
            return Err(Error::LengthMismatch {
                what: "frame values vs 4 S²",
                expected: m.frame_len(),
                found: image.len(),
            });
        }
        check_finite("frame", image)?;
        check_point("coordinate", coord)?;
        let (d, f, oc) = (a.d_model, a.cnn_feat, a.coord_out);
        let cap = self.capacity;
        let (kv, rest) = self.memory.split_at_mut(self.kv_len());
        let (feats, rest) = rest.split_at_mut(cap * f);
        let (outs, rest) = rest.split_at_mut(cap * d);
        let (packed, work) = rest.split_at_mut(m.packed_len());
        let feat = &mut feats[t * f..][..f];
        m.cnn(image, packed, work, feat)?;

        let after = a.after_convs();
        let (h, rest) = take(work, d, "hidden row")?;
        {
            let (cat, cw) = take(rest, f + oc, "frame embedding input")?;
            let (cat_f, cat_c) = cat.split_at_mut(f);
            cat_f.copy_from_slice(feat);
            m.coord(after + slot::COORD_OBS, coord, cw, cat_c)?;
            m.linear(after + slot::OBS_PROJ, f + oc, d)?
                .forward(cat, h)?;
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
        let (qkv, rest) = take(rest, 3 * d, "attention q, k, v")?;
        let (o, rest) = take(rest, d, "attention output")?;
        let (tmp, rest) = take(rest, d, "layer output")?;
        let (ff, rest) = take(rest, a.d_ff, "feed-forward hidden")?;
        let (scores, _) = take(rest, t + 1, "attention scores")?;
        for l in 0..a.n_layers {
            let base = a.layer_slot(l);
            m.linear(base + slot::IN_PROJ, d, 3 * d)?.forward(h, qkv)?;
            let kvl = &mut kv[l * cap * 2 * d..][..cap * 2 * d];
            kvl[t * 2 * d..][..2 * d].copy_from_slice(&qkv[d..]);
            nn::attend(&qkv[..d], &kvl[..(t + 1) * 2 * d], a.n_heads, scores, o)?;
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
        let out = &mut outs[t * d..][..d];
        out.copy_from_slice(h);
        m.norm(a.after_layers() + slot::FINAL_NORM, out)?;
        self.len += 1;
        Ok(())
    }
}
