//! The learned kinematic predictor (method.md §7, `kinematic`): a linear map, fitted by
//! ridge regression on a training split, from the observed path — no pixels — to the
//! future path. It is both a baseline every vision model must beat and test-time guidance
//! (its predictions are the goal points `g_k`, one per predicted frame, like the
//! extrapolators of [`crate::extrapolate`]).
//!
//! # Features
//!
//! All positions are normalised (method.md §1). With `n` observed points, `p` the last
//! one, `q_i` the point `i` frames before it (the first observed point when `i >= n`),
//! `P` the number of frames to predict and `K` the layout's keyframe slots, the feature
//! vector is, in this order ([`Layout::n_features`] values):
//!
//! | values | feature |
//! |---:|---|
//! | 2 | `p` |
//! | 2 (`H-1`) | `q_i - p` for `i = 1..H-1`, `H` = [`HISTORY`] |
//! | 2 | `(q_{H-1} - p) · P / (H-1)`: the mean velocity of the history over the horizon |
//! | 6 `K` | per keyframe slot `j = 0..K-1`: `c_j - p`, `d_j`, `d_j / P` and `(c_j - p) · P / d_j` (zero when `d_j = 0`) |
//! | 2 | `P`, `n` |
//! | `S` | the scene values, in the order the weights were fitted with |
//!
//! Slot `j` holds the `j`-th most recent observed keyframe `c_j` (slot 0 may be `p`
//! itself) and `d_j`, the frames from it to `p`. Slots without a keyframe of their own
//! repeat the oldest observed keyframe, or hold the first observed point when no
//! observed frame is a keyframe. The products with `P` give the linear map the
//! constant-velocity extrapolations to the end of the horizon, which it cannot form from
//! the raw values.
//!
//! # Outputs
//!
//! `A` anchors ([`Layout::anchors`]): the displacement from `p` at the fractions
//! `(a+1)/A` of the horizon, i.e. `(a+1) P / A` frames after `p` ([`Layout::anchor_targets`]
//! samples the truth there by linear interpolation between frames). Predicted frame
//! `k = 0..P-1` lies `k+1` frames after `p`; its point is the linear interpolation of the
//! anchors (with displacement 0 at `p` itself) at fraction `(k+1)/P`, so the prediction is
//! dense whatever `P` is. The segment and its weight come from exact integer division, so
//! every target gives the same bits. Every point is clamped into `[0, 1]²`.
//!
//! # Weights
//!
//! A safetensors file (read by the same strict header reader as the model's weights),
//! little-endian `F32` tensors, with `F` features and `O = 2A` outputs (`x` then `y` per
//! anchor):
//!
//! | tensor | shape | role |
//! |---|---|---|
//! | `mean` | `[F]` | feature means of the training set |
//! | `scale` | `[F]` | feature standard deviations (1 for constant features), positive |
//! | `weight` | `[O, F]` | the regression weights on the standardised features |
//! | `bias` | `[O]` | the intercepts |
//!
//! output `o` = `bias[o] + Σ_f weight[o, f] · (x_f - mean[f]) / scale[f]`, in `f64`, in
//! feature order. `__metadata__` must hold `architecture`, the JSON text of the layout
//! ([`Layout::write_architecture`]: `{"kind":"kinematic","version":1,"history":10,
//! "keyframes":K,"anchors":A,"scene":S}`), and may hold `format` (`"sutureformer"`) and
//! `format_version` (`"1"`) as the model's weights do; other keys (the CLI records the
//! scene feature names and the fit there) are ignored. The tensors are borrowed from the
//! bytes, nothing is copied or allocated, and [`Kinematic::predict`] works on the stack.
//!
//! ```
//! use sutureformer_core::geometry::Point;
//! use sutureformer_core::kinematic::Layout;
//! // One anchor at the end of the horizon: the frames before it are interpolated.
//! let layout = Layout::new(1, 1, 0)?;
//! let mut out = [Point::default(); 4];
//! layout.interpolate(Point::new(0.2, 0.5), &[0.4, 0.0], &mut out)?;
//! assert!((out[1].x - 0.4).abs() < 1e-6 && (out[3].x - 0.6).abs() < 1e-6);
//! # Ok::<(), sutureformer_core::Error>(())
//! ```

use core::fmt;

use crate::extrapolate::HISTORY;
use crate::geometry::Point;
use crate::model::Name;
use crate::model::json::{Cursor, MAX_ARCH_JSON, unescape};
use crate::model::safetensors::Header;
use crate::nn::Tensor;
use crate::{Error, Result};

/// The `kind` of the layout's architecture text.
pub const KIND: &str = "kinematic";
/// The layout format version this reader understands.
pub const VERSION: usize = 1;
/// The most keyframe slots a layout may have.
pub const MAX_KEYFRAMES: usize = 16;
/// The most anchors a layout may have.
pub const MAX_ANCHORS: usize = 64;
/// The most scene values a layout may have.
pub const MAX_SCENE: usize = 64;
/// Features that do not depend on the layout: `p`, the history, its velocity, `P`, `n`.
const FIXED_FEATURES: usize = 2 + 2 * (HISTORY - 1) + 2 + 2;
/// Features per keyframe slot.
const SLOT_FEATURES: usize = 6;
/// The most features a layout may have.
pub const MAX_FEATURES: usize = FIXED_FEATURES + SLOT_FEATURES * MAX_KEYFRAMES + MAX_SCENE;
/// The most outputs a layout may have.
pub const MAX_OUTPUTS: usize = 2 * MAX_ANCHORS;
/// The four tensors of a weights file, in the order of [`Kinematic`]'s fields.
pub const TENSORS: [&str; 4] = ["mean", "scale", "weight", "bias"];

/// The shape of a kinematic predictor: its keyframe slots, anchors and scene values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Layout {
    keyframes: usize,
    anchors: usize,
    scene: usize,
}

impl Layout {
    /// A layout; `keyframes` in `1..=MAX_KEYFRAMES`, `anchors` in `1..=MAX_ANCHORS`,
    /// `scene` at most [`MAX_SCENE`].
    pub fn new(keyframes: usize, anchors: usize, scene: usize) -> Result<Self> {
        let check = |what, value: usize, lo: usize, hi: usize| {
            if value < lo {
                Err(Error::TooFew {
                    what,
                    needed: lo,
                    found: value,
                })
            } else if value > hi {
                Err(Error::CapacityExceeded {
                    what,
                    capacity: hi,
                    requested: value,
                })
            } else {
                Ok(())
            }
        };
        check("kinematic keyframe slots", keyframes, 1, MAX_KEYFRAMES)?;
        check("kinematic anchors", anchors, 1, MAX_ANCHORS)?;
        check("kinematic scene values", scene, 0, MAX_SCENE)?;
        Ok(Self {
            keyframes,
            anchors,
            scene,
        })
    }

    /// Keyframe slots `K`.
    pub const fn keyframes(&self) -> usize {
        self.keyframes
    }

    /// Anchors `A`.
    pub const fn anchors(&self) -> usize {
        self.anchors
    }

    /// Scene values `S`.
    pub const fn scene(&self) -> usize {
        self.scene
    }

    /// Features `F`.
    pub const fn n_features(&self) -> usize {
        FIXED_FEATURES + SLOT_FEATURES * self.keyframes + self.scene
    }

    /// Outputs `O = 2A`.
    pub const fn n_outputs(&self) -> usize {
        2 * self.anchors
    }

    /// Writes the layout as the JSON text of the weights' `architecture` metadata.
    pub fn write_architecture<W: fmt::Write>(&self, w: &mut W) -> fmt::Result {
        write!(
            w,
            "{{\"kind\":\"{KIND}\",\"version\":{VERSION},\"history\":{HISTORY},\"keyframes\":{},\"anchors\":{},\"scene\":{}}}",
            self.keyframes, self.anchors, self.scene
        )
    }

    /// Reads the layout from its JSON text (`at`: the text's offset in the file, for
    /// errors). Every key is required once; unknown keys are errors.
    fn from_json(text: &[u8], at: usize) -> Result<Self> {
        let bad = |what, name: &str, offset| Error::InvalidWeights {
            what,
            name: Name::from(name),
            offset,
        };
        let mut c = Cursor::new(text, at);
        let (mut kind, mut version, mut history) = (false, false, false);
        let (mut keyframes, mut anchors, mut scene) = (None, None, None);
        c.object(|c, key, key_at| {
            let slot = match key {
                b"kind" if !kind => {
                    kind = true;
                    if c.string()? != KIND.as_bytes() {
                        return Err(bad(
                            "architecture: kind is not \"kinematic\"",
                            "kind",
                            key_at,
                        ));
                    }
                    return Ok(());
                }
                b"version" if !version => {
                    version = true;
                    if c.size()? != VERSION {
                        return Err(bad(
                            "architecture: unsupported kinematic version (expected 1)",
                            "version",
                            key_at,
                        ));
                    }
                    return Ok(());
                }
                b"history" if !history => {
                    history = true;
                    if c.size()? != HISTORY {
                        return Err(bad(
                            "architecture: history differs from this reader's (10)",
                            "history",
                            key_at,
                        ));
                    }
                    return Ok(());
                }
                b"keyframes" if keyframes.is_none() => &mut keyframes,
                b"anchors" if anchors.is_none() => &mut anchors,
                b"scene" if scene.is_none() => &mut scene,
                b"kind" | b"version" | b"history" | b"keyframes" | b"anchors" | b"scene" => {
                    return Err(Error::InvalidWeights {
                        what: "architecture: duplicate key",
                        name: Name::from_bytes(key),
                        offset: key_at,
                    });
                }
                _ => {
                    return Err(Error::InvalidWeights {
                        what: "architecture: unknown key",
                        name: Name::from_bytes(key),
                        offset: key_at,
                    });
                }
            };
            *slot = Some(c.size()?);
            Ok(())
        })?;
        c.end()?;
        let (true, true, true, Some(k), Some(a), Some(s)) =
            (kind, version, history, keyframes, anchors, scene)
        else {
            return Err(bad(
                "architecture: needs kind, version, history, keyframes, anchors and scene",
                "architecture",
                at,
            ));
        };
        Layout::new(k, a, s)
    }

    /// Writes the [`Layout::n_features`] features of an observed path (see the module
    /// documentation) into `out`. `observed` (normalised, in time order, at least one)
    /// and `is_keyframe` are aligned per observed frame; `n_pred` is the number of frames
    /// to predict (at least 1); `scene` holds [`Layout::scene`] values.
    pub fn features(
        &self,
        observed: &[Point],
        is_keyframe: &[bool],
        n_pred: usize,
        scene: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        check_path(observed, is_keyframe)?;
        if n_pred == 0 {
            return Err(Error::TooFew {
                what: "frames to predict",
                needed: 1,
                found: 0,
            });
        }
        self.check_scene(scene)?;
        let nf = self.n_features();
        let available = out.len();
        let out = out.get_mut(..nf).ok_or(Error::BufferTooSmall {
            what: "kinematic features",
            needed: nf,
            available,
        })?;
        let n = observed.len();
        let p = observed[n - 1];
        let (px, py) = (f64::from(p.x), f64::from(p.y));
        let horizon = n_pred as f64;
        let at = |i: usize| observed[(n - 1).saturating_sub(i)];
        let mut k = 0;
        let mut put = |v: f64| {
            out[k] = v;
            k += 1;
        };
        put(px);
        put(py);
        for i in 1..HISTORY {
            let q = at(i);
            put(f64::from(q.x) - px);
            put(f64::from(q.y) - py);
        }
        let q = at(HISTORY - 1);
        let per = horizon / (HISTORY - 1) as f64;
        put((f64::from(q.x) - px) * per);
        put((f64::from(q.y) - py) * per);
        // Observed keyframes, most recent first; missing slots repeat the oldest one.
        let mut keys = is_keyframe
            .iter()
            .enumerate()
            .rev()
            .filter(|(_, k)| **k)
            .map(|(i, _)| i);
        let mut idx = keys.next().unwrap_or(0);
        for j in 0..self.keyframes {
            if j > 0 {
                idx = keys.next().unwrap_or(idx);
            }
            let c = observed[idx];
            let (dx, dy) = (f64::from(c.x) - px, f64::from(c.y) - py);
            let d = (n - 1 - idx) as f64;
            put(dx);
            put(dy);
            put(d);
            put(d / horizon);
            if d > 0.0 {
                put(dx * horizon / d);
                put(dy * horizon / d);
            } else {
                put(0.0);
                put(0.0);
            }
        }
        put(horizon);
        put(n as f64);
        for &v in scene {
            put(v);
        }
        Ok(())
    }

    /// Checks that `scene` holds [`Layout::scene`] finite values.
    fn check_scene(&self, scene: &[f64]) -> Result<()> {
        if scene.len() != self.scene {
            return Err(Error::LengthMismatch {
                what: "scene values (the weights' scene features)",
                expected: self.scene,
                found: scene.len(),
            });
        }
        match scene.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(Error::NonFinite {
                what: "scene values",
                index,
            }),
            None => Ok(()),
        }
    }

    /// Writes the [`Layout::n_outputs`] training targets of a future path: the
    /// displacement from `last` at each anchor, linearly interpolated between frames
    /// (`future[k]` lies `k+1` frames after `last`; at least one).
    pub fn anchor_targets(&self, last: Point, future: &[Point], out: &mut [f64]) -> Result<()> {
        if !last.is_finite() {
            return Err(Error::NonFinite {
                what: "last observed point",
                index: 0,
            });
        }
        if future.is_empty() {
            return Err(Error::TooFew {
                what: "future points",
                needed: 1,
                found: 0,
            });
        }
        if let Some(index) = future.iter().position(|p| !p.is_finite()) {
            return Err(Error::NonFinite {
                what: "future points",
                index,
            });
        }
        let no = self.n_outputs();
        let available = out.len();
        let out = out.get_mut(..no).ok_or(Error::BufferTooSmall {
            what: "kinematic anchor targets",
            needed: no,
            available,
        })?;
        let p = future.len();
        let a = self.anchors;
        // Frame `t` frames after `last` (t = 0 is `last`).
        let frame = |t: usize| if t == 0 { last } else { future[t - 1] };
        for (j, o) in out.chunks_exact_mut(2).enumerate() {
            // (j+1) P / A frames after `last`: integer part q, remainder r (of A).
            let num = (j + 1).saturating_mul(p);
            // (Saturation is unreachable for a slice in memory; min keeps indices valid.)
            let (q, r) = ((num / a).min(p), num % a);
            let lo = frame(q);
            let (mut x, mut y) = (f64::from(lo.x), f64::from(lo.y));
            if r > 0 && q < p {
                let hi = frame(q + 1);
                let w = r as f64 / a as f64;
                x += w * (f64::from(hi.x) - x);
                y += w * (f64::from(hi.y) - y);
            }
            o[0] = x - f64::from(last.x);
            o[1] = y - f64::from(last.y);
        }
        Ok(())
    }

    /// Writes `out.len()` predicted points from `last` and the [`Layout::n_outputs`]
    /// anchor displacements (see the module documentation); non-finite displacements
    /// count as zero. Every point is clamped into `[0, 1]²`.
    pub fn interpolate(&self, last: Point, anchors: &[f64], out: &mut [Point]) -> Result<()> {
        if !last.is_finite() {
            return Err(Error::NonFinite {
                what: "last observed point",
                index: 0,
            });
        }
        if anchors.len() != self.n_outputs() {
            return Err(Error::LengthMismatch {
                what: "kinematic anchor displacements",
                expected: self.n_outputs(),
                found: anchors.len(),
            });
        }
        let a = self.anchors;
        let p = out.len();
        // Displacement at anchor position `s` (0: `last` itself, `s` in 1..=A: anchor s-1).
        let disp = |s: usize, axis: usize| -> f64 {
            if s == 0 {
                return 0.0;
            }
            let v = anchors[2 * (s - 1) + axis];
            if v.is_finite() { v } else { 0.0 }
        };
        for (k, g) in out.iter_mut().enumerate() {
            // Fraction (k+1)/P of the horizon is anchor position (k+1) A / P.
            let num = (k + 1).saturating_mul(a);
            let (s, r) = ((num / p).min(a), num % p);
            let w = r as f64 / p as f64;
            let lerp = |axis: usize| {
                let lo = disp(s, axis);
                if r == 0 || s >= a {
                    lo
                } else {
                    lo + w * (disp(s + 1, axis) - lo)
                }
            };
            *g = Point::new(
                (f64::from(last.x) + lerp(0)) as f32,
                (f64::from(last.y) + lerp(1)) as f32,
            )
            .clamp_unit();
        }
        Ok(())
    }
}

/// Checks an observed path: non-empty, finite, aligned with its keyframe flags.
fn check_path(observed: &[Point], is_keyframe: &[bool]) -> Result<()> {
    if observed.is_empty() {
        return Err(Error::TooFew {
            what: "observed points",
            needed: 1,
            found: 0,
        });
    }
    if is_keyframe.len() != observed.len() {
        return Err(Error::LengthMismatch {
            what: "keyframe flags vs observed points",
            expected: observed.len(),
            found: is_keyframe.len(),
        });
    }
    if let Some(index) = observed.iter().position(|p| !p.is_finite()) {
        return Err(Error::NonFinite {
            what: "observed points",
            index,
        });
    }
    Ok(())
}

/// A fitted kinematic predictor, its weights borrowed from a safetensors file.
#[derive(Debug, Clone, Copy)]
pub struct Kinematic<'a> {
    layout: Layout,
    mean: Tensor<'a>,
    scale: Tensor<'a>,
    weight: Tensor<'a>,
    bias: Tensor<'a>,
}

impl<'a> Kinematic<'a> {
    /// Reads and validates a weights file (see the module documentation): header syntax,
    /// the layout, exactly the four tensors, dtype `F32`, shapes, data offsets inside the
    /// file, non-overlapping and covering the data section, every value finite and every
    /// scale positive.
    pub fn from_safetensors(bytes: &'a [u8]) -> Result<Self> {
        let header = Header::parse(bytes)?;
        let Some((raw, at)) = header.meta.architecture else {
            return Err(Error::InvalidWeights {
                what: "no architecture in __metadata__",
                name: Name::from("architecture"),
                offset: 8,
            });
        };
        let mut buf = [0u8; MAX_ARCH_JSON];
        let n = unescape(raw, at, &mut buf)?;
        let layout = Layout::from_json(&buf[..n], at)?;
        let (nf, no) = (layout.n_features(), layout.n_outputs());
        let data = header.data;
        let data_start = bytes.len() - data.len();
        let mut found: [Option<(Tensor<'a>, usize)>; 4] = [None; 4];
        header.entries(&mut |e| {
            let bad = |what| Error::InvalidWeights {
                what,
                name: Name::from_bytes(e.name),
                offset: e.at,
            };
            let k = TENSORS
                .iter()
                .position(|t| t.as_bytes() == e.name)
                .ok_or_else(|| {
                    bad("unexpected tensor name (expected mean, scale, weight, bias)")
                })?;
            if found[k].is_some() {
                return Err(bad("duplicate tensor"));
            }
            if e.dtype != b"F32" {
                return Err(bad("dtype is not F32"));
            }
            let want: &[usize] = match k {
                0 | 1 => &[nf],
                2 => &[no, nf],
                _ => &[no],
            };
            if e.shape.as_slice() != want {
                return Err(bad("shape does not match the layout"));
            }
            if e.begin > e.end || e.end > data.len() {
                return Err(bad("data offsets outside the data section"));
            }
            if e.end - e.begin != e.shape.numel().saturating_mul(4) {
                return Err(bad("data size does not match the shape"));
            }
            found[k] = Some((Tensor::from_le_bytes(&data[e.begin..e.end])?, e.begin));
            Ok(())
        })?;
        let mut tensors = [(Tensor::default(), 0usize); 4];
        for (k, (slot, f)) in tensors.iter_mut().zip(found).enumerate() {
            *slot = f.ok_or(Error::InvalidWeights {
                what: "missing tensor",
                name: Name::from(TENSORS[k]),
                offset: 8,
            })?;
        }
        let mut total = 0usize;
        for (k, (a, a0)) in tensors.iter().enumerate() {
            let a1 = a0 + a.as_bytes().len();
            total += a.as_bytes().len();
            for (b, b0) in &tensors[k + 1..] {
                if *a0 < b0 + b.as_bytes().len() && *b0 < a1 {
                    return Err(Error::InvalidWeights {
                        what: "tensors overlap",
                        name: Name::from(TENSORS[k]),
                        offset: data_start + a0,
                    });
                }
            }
        }
        if total != data.len() {
            return Err(Error::InvalidWeights {
                what: "the data section has bytes no tensor uses",
                name: Name::EMPTY,
                offset: data_start,
            });
        }
        for (k, (t, begin)) in tensors.iter().enumerate() {
            let bad = t
                .iter()
                .position(|v| !v.is_finite() || (k == 1 && v <= 0.0));
            if let Some(i) = bad {
                return Err(Error::InvalidWeights {
                    what: if k == 1 {
                        "scale is not a positive finite number"
                    } else {
                        "non-finite weight"
                    },
                    name: Name::from(TENSORS[k]),
                    offset: data_start + begin + 4 * i,
                });
            }
        }
        let [mean, scale, weight, bias] = tensors.map(|(t, _)| t);
        Ok(Self {
            layout,
            mean,
            scale,
            weight,
            bias,
        })
    }

    /// The layout.
    pub const fn layout(&self) -> Layout {
        self.layout
    }

    /// The anchor displacements for an observed path (see [`Layout::features`] for the
    /// inputs) into `out` ([`Layout::n_outputs`] values).
    pub fn anchors(
        &self,
        observed: &[Point],
        is_keyframe: &[bool],
        n_pred: usize,
        scene: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        let (nf, no) = (self.layout.n_features(), self.layout.n_outputs());
        let available = out.len();
        let out = out.get_mut(..no).ok_or(Error::BufferTooSmall {
            what: "kinematic anchor displacements",
            needed: no,
            available,
        })?;
        let mut z = [0.0f64; MAX_FEATURES];
        let z = &mut z[..nf];
        self.layout
            .features(observed, is_keyframe, n_pred, scene, z)?;
        for (f, v) in z.iter_mut().enumerate() {
            let (m, s) = (self.mean.get(f), self.scale.get(f));
            let (Some(m), Some(s)) = (m, s) else {
                return Err(Error::InvalidWeights {
                    what: "mean or scale shorter than the layout",
                    name: Name::from("mean"),
                    offset: 8,
                });
            };
            *v = (*v - f64::from(m)) / f64::from(s);
        }
        for (o, y) in out.iter_mut().enumerate() {
            let row = self.weight.slice(o * nf, nf).zip(self.bias.get(o)).ok_or(
                Error::InvalidWeights {
                    what: "weight or bias shorter than the layout",
                    name: Name::from("weight"),
                    offset: 8,
                },
            )?;
            let mut acc = f64::from(row.1);
            for (w, v) in row.0.iter().zip(z.iter()) {
                acc += f64::from(w) * *v;
            }
            *y = acc;
        }
        Ok(())
    }

    /// Predicts one point per frame of `out` (so `P = out.len()`; `P = 0` does nothing)
    /// from the observed path (normalised, in time order, at least one point), its
    /// keyframe flags and the scene values the weights were fitted with. Every point lies
    /// in `[0, 1]²`.
    pub fn predict(
        &self,
        observed: &[Point],
        is_keyframe: &[bool],
        scene: &[f64],
        out: &mut [Point],
    ) -> Result<()> {
        check_path(observed, is_keyframe)?;
        self.layout.check_scene(scene)?;
        if out.is_empty() {
            return Ok(());
        }
        let no = self.layout.n_outputs();
        let mut y = [0.0f64; MAX_OUTPUTS];
        self.anchors(observed, is_keyframe, out.len(), scene, &mut y[..no])?;
        self.layout
            .interpolate(observed[observed.len() - 1], &y[..no], out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::format;
    use std::string::String;
    use std::vec::Vec;

    /// A weights file for `layout` with the given tensors (in [`TENSORS`] order).
    fn file(layout: Layout, tensors: [&[f32]; 4]) -> Vec<u8> {
        file_with(layout, layout, tensors)
    }

    /// A weights file with `arch` in its metadata and the shapes of `layout`.
    fn file_with(arch_layout: Layout, layout: Layout, tensors: [&[f32]; 4]) -> Vec<u8> {
        let (nf, no) = (layout.n_features(), layout.n_outputs());
        let mut arch = String::new();
        arch_layout.write_architecture(&mut arch).unwrap();
        let shapes = [
            format!("[{nf}]"),
            format!("[{nf}]"),
            format!("[{no},{nf}]"),
            format!("[{no}]"),
        ];
        let mut header = format!(
            "{{\"__metadata__\":{{\"format\":\"sutureformer\",\"architecture\":\"{}\"}}",
            arch.replace('"', "\\\"")
        );
        let mut offset = 0;
        for (k, t) in tensors.iter().enumerate() {
            let n = 4 * t.len();
            header += &format!(
                ",\"{}\":{{\"dtype\":\"F32\",\"shape\":{},\"data_offsets\":[{offset},{}]}}",
                TENSORS[k],
                shapes[k],
                offset + n
            );
            offset += n;
        }
        header.push('}');
        let mut out = (header.len() as u64).to_le_bytes().to_vec();
        out.extend_from_slice(header.as_bytes());
        for t in tensors {
            for v in t {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    #[test]
    fn features_by_hand() {
        // 3 observed points, keyframes at 0 and 2, P = 4, one scene value.
        let l = Layout::new(3, 2, 1).unwrap();
        let obs = [
            Point::new(0.5, 0.5),
            Point::new(0.25, 0.5),
            Point::new(0.75, 0.25),
        ];
        let kf = [true, false, true];
        let mut f = [f64::NAN; MAX_FEATURES];
        l.features(&obs, &kf, 4, &[7.0], &mut f).unwrap();
        let nf = l.n_features();
        assert_eq!(nf, 2 + 18 + 2 + 18 + 2 + 1);
        let f = &f[..nf];
        assert_eq!(&f[..2], &[0.75, 0.25]);
        // q_1 = (0.25, 0.5), then q_2.. = first point (0.5, 0.5).
        assert_eq!(&f[2..4], &[-0.5, 0.25]);
        for i in 2..HISTORY {
            assert_eq!(&f[2 * i..2 * i + 2], &[-0.25, 0.25], "q_{i}");
        }
        // Velocity of the history over the horizon: (q_9 - p) * 4 / 9.
        assert_eq!(&f[20..22], &[-0.25 * (4.0 / 9.0), 0.25 * (4.0 / 9.0)]);
        // Slot 0: the last point itself; slot 1: frame 0 (d = 2); slot 2 repeats it.
        assert_eq!(&f[22..28], &[0.0; 6]);
        let slot1 = [-0.25, 0.25, 2.0, 0.5, -0.5, 0.5];
        assert_eq!(&f[28..34], &slot1);
        assert_eq!(&f[34..40], &slot1);
        assert_eq!(&f[40..], &[4.0, 3.0, 7.0]);
        // No keyframe observed: every slot holds the first point.
        let mut g = [0.0; MAX_FEATURES];
        l.features(&obs, &[false; 3], 4, &[7.0], &mut g).unwrap();
        assert_eq!(&g[22..28], &slot1);
        // Errors.
        assert!(matches!(
            l.features(&obs, &kf, 0, &[7.0], &mut g),
            Err(Error::TooFew { .. })
        ));
        assert!(matches!(
            l.features(&obs, &kf, 4, &[7.0], &mut g[..10]),
            Err(Error::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn anchors_and_interpolation_by_hand() {
        // Future moving +0.125 in x per frame; P = 3, A = 2: anchors at 1.5 and 3 frames.
        let l = Layout::new(1, 2, 0).unwrap();
        let last = Point::new(0.125, 0.5);
        let fut = [
            Point::new(0.25, 0.5),
            Point::new(0.375, 0.5),
            Point::new(0.5, 0.5),
        ];
        let mut t = [0.0; 4];
        l.anchor_targets(last, &fut, &mut t).unwrap();
        assert_eq!(t, [0.1875, 0.0, 0.375, 0.0]);
        // Interpolating those anchors gives back the linear future (frames at 1/3, 2/3, 1
        // of the horizon = anchor positions 2/3, 4/3, 2).
        let mut out = [Point::default(); 3];
        l.interpolate(last, &t, &mut out).unwrap();
        for (o, want) in out.iter().zip(&fut) {
            assert!(
                (o.x - want.x).abs() < 1e-6 && o.y == 0.5,
                "{o:?} vs {want:?}"
            );
        }
        // P < A: one frame, anchors at 0.5 and 1 frame.
        let mut t1 = [0.0; 4];
        l.anchor_targets(last, &fut[..1], &mut t1).unwrap();
        assert_eq!(t1, [0.0625, 0.0, 0.125, 0.0]);
        // Clamped, and non-finite displacements count as zero.
        l.interpolate(last, &[5.0, -5.0, f64::NAN, 0.0], &mut out)
            .unwrap();
        assert_eq!(out[0], Point::new(1.0, 0.0));
        assert_eq!(out[2], last);
        assert!(l.interpolate(last, &t[..3], &mut out).is_err());
        assert!(l.anchor_targets(last, &[], &mut t).is_err());
    }

    /// One keyframe slot, two anchors, one scene value; output 2 (x of anchor 1) is
    /// `0.5 + 2 (P - 1) / 2` on the feature `P`, every other output is its bias.
    fn hand_made() -> Vec<u8> {
        let l = Layout::new(1, 2, 1).unwrap();
        let nf = l.n_features();
        let p_feature = nf - 3;
        let mut mean = std::vec![0.0f32; nf];
        let mut scale = std::vec![1.0f32; nf];
        let mut weight = std::vec![0.0f32; 4 * nf];
        mean[p_feature] = 1.0;
        scale[p_feature] = 2.0;
        weight[2 * nf + p_feature] = 2.0;
        file(l, [&mean, &scale, &weight, &[0.0, 0.25, 0.5, 0.0]])
    }

    #[test]
    fn predict_with_hand_made_weights() {
        let bytes = hand_made();
        let k = Kinematic::from_safetensors(&bytes).unwrap();
        assert_eq!(k.layout(), Layout::new(1, 2, 1).unwrap());
        let obs = [Point::new(0.0, 0.0), Point::new(0.0, 0.0)];
        let kf = [true, true];
        let mut y = [0.0; 4];
        k.anchors(&obs, &kf, 3, &[1.0], &mut y).unwrap();
        assert_eq!(y, [0.0, 0.25, 0.5 + 2.0, 0.0]);
        // P = 2: frame 0 is anchor 0 = (0, 0.25); frame 1 is anchor 1 = (1.5 → 1, 0).
        let mut out = [Point::default(); 2];
        k.predict(&obs, &kf, &[1.0], &mut out).unwrap();
        assert_eq!(out, [Point::new(0.0, 0.25), Point::new(1.0, 0.0)]);
        // P = 4: frames at anchor positions 0.5, 1, 1.5, 2 (anchor 1's x is 3.5).
        let mut out = [Point::default(); 4];
        k.predict(&obs, &kf, &[1.0], &mut out).unwrap();
        assert_eq!(
            out,
            [
                Point::new(0.0, 0.125),
                Point::new(0.0, 0.25),
                Point::new(1.0, 0.125),
                Point::new(1.0, 0.0)
            ]
        );
        // Errors, never panics.
        assert!(matches!(
            k.predict(&obs, &[true], &[1.0], &mut out),
            Err(Error::LengthMismatch { .. })
        ));
        assert!(matches!(
            k.predict(&obs, &kf, &[], &mut out),
            Err(Error::LengthMismatch { .. })
        ));
        assert!(matches!(
            k.predict(&obs, &kf, &[f64::INFINITY], &mut out),
            Err(Error::NonFinite { .. })
        ));
        assert!(matches!(
            k.predict(&[], &[], &[1.0], &mut out),
            Err(Error::TooFew { .. })
        ));
        let nan = [Point::new(f32::NAN, 0.0)];
        assert!(matches!(
            k.predict(&nan, &[true], &[1.0], &mut out),
            Err(Error::NonFinite { .. })
        ));
        assert!(k.predict(&obs, &kf, &[1.0], &mut []).is_ok());
        assert!(matches!(
            k.anchors(&obs, &kf, 3, &[1.0], &mut [0.0; 3]),
            Err(Error::BufferTooSmall { .. })
        ));
    }

    #[test]
    fn invalid_files_are_errors() {
        let l = Layout::new(1, 2, 1).unwrap();
        let nf = l.n_features();
        let z = std::vec![0.0f32; 4 * nf];
        let one = std::vec![1.0f32; nf];
        let good = file(l, [&z[..nf], &one, &z, &z[..4]]);
        assert!(Kinematic::from_safetensors(&good).is_ok());
        for cut in [0, 7, 20, good.len() - 1] {
            assert!(
                Kinematic::from_safetensors(&good[..cut]).is_err(),
                "cut {cut}"
            );
        }
        let mut long = good.clone();
        long.extend_from_slice(&[0; 4]);
        assert!(matches!(
            Kinematic::from_safetensors(&long),
            Err(Error::InvalidWeights {
                what: "the data section has bytes no tensor uses",
                ..
            })
        ));
        let mut zero = one.clone();
        zero[3] = 0.0;
        assert!(matches!(
            Kinematic::from_safetensors(&file(l, [&z[..nf], &zero, &z, &z[..4]])),
            Err(Error::InvalidWeights {
                what: "scale is not a positive finite number",
                ..
            })
        ));
        let mut nan = z.clone();
        nan[5] = f32::NAN;
        assert!(matches!(
            Kinematic::from_safetensors(&file(l, [&z[..nf], &one, &nan, &z[..4]])),
            Err(Error::InvalidWeights {
                what: "non-finite weight",
                ..
            })
        ));
        // The tensors of one layout under the architecture of another.
        let other = Layout::new(2, 2, 1).unwrap();
        assert!(matches!(
            Kinematic::from_safetensors(&file_with(other, l, [&z[..nf], &one, &z, &z[..4]])),
            Err(Error::InvalidWeights {
                what: "shape does not match the layout",
                ..
            })
        ));
        // No architecture.
        let no_arch = {
            let h = br#"{"mean":{"dtype":"F32","shape":[0],"data_offsets":[0,0]}}"#;
            let mut v = (h.len() as u64).to_le_bytes().to_vec();
            v.extend_from_slice(h);
            v
        };
        assert!(matches!(
            Kinematic::from_safetensors(&no_arch),
            Err(Error::InvalidWeights {
                what: "no architecture in __metadata__",
                ..
            })
        ));
    }

    #[test]
    fn architecture_round_trips_and_rejects() {
        let l = Layout::new(6, 12, 3).unwrap();
        let mut t = String::new();
        l.write_architecture(&mut t).unwrap();
        assert_eq!(
            t,
            r#"{"kind":"kinematic","version":1,"history":10,"keyframes":6,"anchors":12,"scene":3}"#
        );
        assert_eq!(Layout::from_json(t.as_bytes(), 0), Ok(l));
        let bad: [&[u8]; 7] = [
            br#"{"kind":"other","version":1,"history":10,"keyframes":6,"anchors":12,"scene":3}"#,
            br#"{"kind":"kinematic","version":2,"history":10,"keyframes":6,"anchors":12,"scene":3}"#,
            br#"{"kind":"kinematic","version":1,"history":9,"keyframes":6,"anchors":12,"scene":3}"#,
            br#"{"kind":"kinematic","version":1,"history":10,"keyframes":6,"anchors":12}"#,
            br#"{"kind":"kinematic","version":1,"history":10,"keyframes":6,"anchors":12,"scene":3,"x":1}"#,
            br#"{"kind":"kinematic","version":1,"history":10,"keyframes":0,"anchors":12,"scene":3}"#,
            br#"{"kind":"kinematic","version":1,"history":10,"keyframes":6,"keyframes":6,"anchors":12,"scene":3}"#,
        ];
        for b in bad {
            assert!(
                Layout::from_json(b, 0).is_err(),
                "{}",
                String::from_utf8_lossy(b)
            );
        }
        assert!(Layout::new(1, MAX_ANCHORS + 1, 0).is_err());
        assert!(Layout::new(1, 1, MAX_SCENE + 1).is_err());
        assert!(Layout::new(0, 1, 0).is_err());
    }

    fn point() -> impl proptest::strategy::Strategy<Value = Point> {
        use proptest::prelude::*;
        let coord = prop_oneof![
            8 => -0.5f32..1.5,
            1 => Just(f32::NAN),
            1 => Just(f32::INFINITY),
            1 => Just(-3.0e38f32),
        ];
        (coord.clone(), coord).prop_map(|(x, y)| Point::new(x, y))
    }

    proptest::proptest! {
        #[test]
        fn predict_never_panics(
            path in proptest::collection::vec((point(), proptest::bool::ANY), 0..40),
            flags_short in proptest::bool::ANY,
            scene in proptest::collection::vec(-1e300f64..1e300, 0..3),
            n_pred in 0usize..300,
        ) {
            let bytes = hand_made();
            let k = Kinematic::from_safetensors(&bytes).unwrap();
            let observed: Vec<Point> = path.iter().map(|p| p.0).collect();
            let mut flags: Vec<bool> = path.iter().map(|p| p.1).collect();
            if flags_short {
                flags.pop();
            }
            let mut out = std::vec![Point::new(-1.0, -1.0); n_pred];
            let valid = !observed.is_empty()
                && flags.len() == observed.len()
                && observed.iter().all(|p| p.is_finite())
                && scene.len() == 1;
            match k.predict(&observed, &flags, &scene, &mut out) {
                Ok(()) => {
                    proptest::prop_assert!(valid);
                    if n_pred > 0 {
                        for g in &out {
                            proptest::prop_assert!((0.0..=1.0).contains(&g.x) && (0.0..=1.0).contains(&g.y));
                        }
                    }
                }
                Err(_) => proptest::prop_assert!(!valid),
            }
        }

        #[test]
        fn corrupted_files_never_panic(
            edits in proptest::collection::vec((0usize..4096, proptest::num::u8::ANY), 1..6),
            cut in 0usize..4096,
        ) {
            let mut bytes = hand_made();
            for (at, v) in edits {
                let n = bytes.len();
                bytes[at % n] = v;
            }
            let n = bytes.len();
            bytes.truncate(n - cut % 16);
            if let Ok(k) = Kinematic::from_safetensors(&bytes) {
                let obs = [Point::new(0.5, 0.5)];
                let mut out = [Point::default(); 5];
                let scene = std::vec![0.0; k.layout().scene()];
                proptest::prop_assert!(k.predict(&obs, &[true], &scene, &mut out).is_ok());
            }
        }
    }
}
