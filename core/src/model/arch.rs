//! Architecture sizes of the family and the tensor list they imply (WEIGHTS.md).

use core::fmt::{self, Write};

use super::json::Cursor;
use crate::geometry::N_ACTIONS;
use crate::name::Name;
use crate::{Error, Result};

/// The most convolutions an architecture may have.
pub const MAX_CONVS: usize = 12;
/// The most Transformer layers an architecture may have.
pub const MAX_LAYERS: usize = 16;
/// The most hidden layers a policy head may have.
pub const MAX_HIDDEN: usize = 4;
/// The largest value any single size may take.
pub const MAX_DIM: usize = 1 << 16;
/// The most coordinate frequencies (`2^j` stays exact far beyond).
pub const MAX_FREQS: usize = 64;
/// The largest number of tensors any architecture within the limits above has.
pub const MAX_TENSORS: usize = 2 * MAX_CONVS + 9 + 12 * MAX_LAYERS + 16 + 2 * 2 * (MAX_HIDDEN + 1);
/// The highest tensor rank of the family.
pub const MAX_RANK: usize = 4;

/// A short list of sizes with a fixed capacity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims<const N: usize> {
    len: usize,
    items: [usize; N],
}

impl<const N: usize> Dims<N> {
    /// The list `items`; more than `N` entries is an error.
    pub fn new(items: &[usize]) -> Result<Self> {
        if items.len() > N {
            return Err(Error::CapacityExceeded {
                what: "architecture size list",
                capacity: N,
                requested: items.len(),
            });
        }
        let mut d = Self {
            len: items.len(),
            items: [0; N],
        };
        d.items[..items.len()].copy_from_slice(items);
        Ok(d)
    }

    /// The sizes.
    pub fn as_slice(&self) -> &[usize] {
        &self.items[..self.len]
    }

    /// Number of sizes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// The sizes of one member of the family (method.md §5; keys of the `architecture`
/// object in `model.json` and in the weights' `__metadata__`). The fixed choices (3×3
/// convolutions with padding 1, ReLU, erf GELU, post-norm, LayerNorm eps 1e-5, causal +
/// padding mask, 9 actions) are not fields: a file that states other values is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Architecture {
    /// Channels `C0..Cn` of the CNN (`C0` = 4: RGB + guidance).
    pub cnn_channels: Dims<{ MAX_CONVS + 1 }>,
    /// Strides (1 or 2) of the `n` convolutions.
    pub cnn_strides: Dims<MAX_CONVS>,
    /// Width `F` of the per-frame CNN feature.
    pub cnn_feat: usize,
    /// Number `Q` of coordinate frequencies (input width `4Q`).
    pub coord_freqs: usize,
    /// Hidden width of the coordinate encoders.
    pub coord_hidden: usize,
    /// Output width `Oc` of the coordinate encoders.
    pub coord_out: usize,
    /// Transformer width `D` (the length of `z_ctx`).
    pub d_model: usize,
    /// Attention heads `H` (`D` must be a multiple).
    pub n_heads: usize,
    /// Feed-forward width.
    pub d_ff: usize,
    /// Transformer layers `L`.
    pub n_layers: usize,
    /// Rows `M` of the position table: the longest observation.
    pub max_len: usize,
    /// Width `S` of the step-ratio embedding.
    pub step_dim: usize,
    /// Width of the step input the embedding reads ([`crate::step_input`]): 1, the
    /// method's `k / P` (the default, absent from `model.json`), or 3 with the horizon in
    /// the state, `[k / P, (k + 1) / P, P / ν]` (method.md §8.3).
    pub step_inputs: usize,
    /// Hidden widths of the direction head.
    pub dir_hidden: Dims<MAX_HIDDEN>,
    /// Hidden widths of the magnitude head.
    pub mag_hidden: Dims<MAX_HIDDEN>,
}

/// Offsets of the tensor groups in the canonical tensor order (see [`Architecture::tensor`]).
pub(crate) mod slot {
    pub const PROJ: usize = 0;
    pub const COORD_OBS: usize = 2;
    pub const OBS_PROJ: usize = 6;
    pub const POS_TABLE: usize = 8;
    pub const LAYERS: usize = 9;
    pub const PER_LAYER: usize = 12;
    pub const IN_PROJ: usize = 0;
    pub const OUT_PROJ: usize = 2;
    pub const NORM1: usize = 4;
    pub const FF0: usize = 6;
    pub const FF1: usize = 8;
    pub const NORM2: usize = 10;
    pub const FINAL_NORM: usize = 0;
    pub const COORD_POS: usize = 2;
    pub const COORD_GUID: usize = 6;
    pub const COORD_REL: usize = 10;
    pub const STEP: usize = 14;
    pub const HEADS: usize = 16;
}

/// A size of the architecture that a tensor dimension takes.
#[derive(Debug, Clone, Copy)]
enum Dim {
    /// `cnn_feat`.
    Feat,
    /// The last CNN channel count.
    LastCh,
    /// `4 coord_freqs`.
    CoordIn,
    /// `coord_hidden`.
    CoordHidden,
    /// `coord_out`.
    CoordOut,
    /// `d_model`.
    D,
    /// `3 d_model`.
    ThreeD,
    /// `d_ff`.
    Ff,
    /// `cnn_feat + coord_out`.
    FeatCoord,
    /// `max_len`.
    MaxLen,
    /// `step_dim`.
    Step,
    /// `step_inputs`.
    StepIn,
}

use Dim::*;

/// A fixed tensor: its name and its shape in architecture sizes.
type Entry = (&'static str, &'static [Dim]);

/// The family's tensor table (WEIGHTS.md), the one place the names and shapes of the
/// fixed tensors are written: [`Architecture::tensor`] and the loader's name lookup both
/// read it. Between the convolutions and the layers, in slot order from [`slot::PROJ`]:
const MID: [Entry; slot::LAYERS] = [
    ("cnn_proj.weight", &[Feat, LastCh]),
    ("cnn_proj.bias", &[Feat]),
    ("coord_obs.l0.weight", &[CoordHidden, CoordIn]),
    ("coord_obs.l0.bias", &[CoordHidden]),
    ("coord_obs.l1.weight", &[CoordOut, CoordHidden]),
    ("coord_obs.l1.bias", &[CoordOut]),
    ("obs_proj.weight", &[D, FeatCoord]),
    ("obs_proj.bias", &[D]),
    ("pos_table", &[MaxLen, D]),
];

/// Each Transformer layer's tensors, `layers.{l}.` + name, in slot order from
/// [`slot::IN_PROJ`].
const LAYER: [Entry; slot::PER_LAYER] = [
    ("attn.in_proj.weight", &[ThreeD, D]),
    ("attn.in_proj.bias", &[ThreeD]),
    ("attn.out_proj.weight", &[D, D]),
    ("attn.out_proj.bias", &[D]),
    ("norm1.weight", &[D]),
    ("norm1.bias", &[D]),
    ("ff.l0.weight", &[Ff, D]),
    ("ff.l0.bias", &[Ff]),
    ("ff.l1.weight", &[D, Ff]),
    ("ff.l1.bias", &[D]),
    ("norm2.weight", &[D]),
    ("norm2.bias", &[D]),
];

/// After the layers, in slot order from [`slot::FINAL_NORM`] (the heads follow).
const TAIL: [Entry; slot::HEADS] = [
    ("final_norm.weight", &[D]),
    ("final_norm.bias", &[D]),
    ("coord_pos.l0.weight", &[CoordHidden, CoordIn]),
    ("coord_pos.l0.bias", &[CoordHidden]),
    ("coord_pos.l1.weight", &[CoordOut, CoordHidden]),
    ("coord_pos.l1.bias", &[CoordOut]),
    ("coord_guid.l0.weight", &[CoordHidden, CoordIn]),
    ("coord_guid.l0.bias", &[CoordHidden]),
    ("coord_guid.l1.weight", &[CoordOut, CoordHidden]),
    ("coord_guid.l1.bias", &[CoordOut]),
    ("coord_rel.l0.weight", &[CoordHidden, CoordIn]),
    ("coord_rel.l0.bias", &[CoordHidden]),
    ("coord_rel.l1.weight", &[CoordOut, CoordHidden]),
    ("coord_rel.l1.bias", &[CoordOut]),
    ("step.weight", &[Step, StepIn]),
    ("step.bias", &[Step]),
];

/// The shape of a tensor (rank at most [`MAX_RANK`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Shape {
    rank: usize,
    dims: [usize; MAX_RANK],
}

impl Shape {
    /// A shape from its dimensions; rank above [`MAX_RANK`] is an error.
    pub fn new(dims: &[usize]) -> Result<Self> {
        if dims.len() > MAX_RANK {
            return Err(Error::CapacityExceeded {
                what: "tensor rank",
                capacity: MAX_RANK,
                requested: dims.len(),
            });
        }
        let mut s = Self {
            rank: dims.len(),
            dims: [0; MAX_RANK],
        };
        s.dims[..dims.len()].copy_from_slice(dims);
        Ok(s)
    }

    fn of(dims: &[usize]) -> Self {
        let mut s = Self {
            rank: dims.len(),
            dims: [0; MAX_RANK],
        };
        s.dims[..dims.len()].copy_from_slice(dims);
        s
    }

    /// The dimensions.
    pub fn as_slice(&self) -> &[usize] {
        &self.dims[..self.rank]
    }

    /// Number of elements (saturating).
    pub fn numel(&self) -> usize {
        self.as_slice()
            .iter()
            .fold(1usize, |a, &d| a.saturating_mul(d))
    }
}

/// One tensor an architecture needs: its name in `weights.safetensors` and its shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TensorSpec {
    /// The tensor's name (WEIGHTS.md).
    pub name: Name,
    /// Its shape.
    pub shape: Shape,
}

impl Architecture {
    /// The reference teacher of method.md §5 (2,935,946 parameters).
    pub fn teacher() -> Self {
        // The lists fit their capacities, so `new` cannot fail here.
        let dims = |s: &[usize]| Dims::new(s).unwrap_or(Dims::<MAX_HIDDEN>::EMPTY);
        Self {
            cnn_channels: Dims::<{ MAX_CONVS + 1 }>::new(&[4, 32, 32, 64, 64, 128, 128])
                .unwrap_or(Dims::<{ MAX_CONVS + 1 }>::EMPTY),
            cnn_strides: Dims::<MAX_CONVS>::new(&[1, 2, 1, 2, 1, 2])
                .unwrap_or(Dims::<MAX_CONVS>::EMPTY),
            cnn_feat: 256,
            coord_freqs: 16,
            coord_hidden: 128,
            coord_out: 64,
            d_model: 256,
            n_heads: 8,
            d_ff: 512,
            n_layers: 4,
            max_len: 512,
            step_dim: 32,
            step_inputs: 1,
            dir_hidden: dims(&[256, 128]),
            mag_hidden: dims(&[128, 64]),
        }
    }

    /// Number of convolutions.
    pub fn n_convs(&self) -> usize {
        self.cnn_strides.len()
    }

    /// Width of one attention head, `D / H`.
    pub fn d_head(&self) -> usize {
        self.d_model / self.n_heads.max(1)
    }

    /// Input width of a coordinate encoder, `4Q`.
    pub fn coord_in(&self) -> usize {
        4 * self.coord_freqs
    }

    /// Width of the policy state, `D + 3 Oc + S`.
    pub fn d_state(&self) -> usize {
        self.d_model + 3 * self.coord_out + self.step_dim
    }

    /// Checks every size: all in `1..=MAX_DIM`, `C0 = 4`, one more channel count than
    /// strides, strides 1 or 2, `D` a multiple of `H`, at most [`MAX_LAYERS`] layers and
    /// [`MAX_FREQS`] frequencies.
    pub fn validate(&self) -> Result<()> {
        let n = self.n_convs();
        if n == 0 {
            return Err(Error::TooFew {
                what: "convolutions",
                needed: 1,
                found: 0,
            });
        }
        if self.cnn_channels.len() != n + 1 {
            return Err(Error::LengthMismatch {
                what: "cnn_channels vs cnn_strides + 1",
                expected: n + 1,
                found: self.cnn_channels.len(),
            });
        }
        let sizes = [
            ("cnn_feat", self.cnn_feat),
            ("coord_freqs", self.coord_freqs),
            ("coord_hidden", self.coord_hidden),
            ("coord_out", self.coord_out),
            ("d_model", self.d_model),
            ("n_heads", self.n_heads),
            ("d_ff", self.d_ff),
            ("n_layers", self.n_layers),
            ("max_len", self.max_len),
            ("step_dim", self.step_dim),
        ];
        for (what, v) in sizes {
            if v == 0 || v > MAX_DIM {
                return Err(Error::OutOfRange {
                    what,
                    index: 0,
                    value: v as f64,
                });
            }
        }
        let lists: [(&'static str, &[usize]); 3] = [
            ("cnn_channels", self.cnn_channels.as_slice()),
            ("dir_hidden", self.dir_hidden.as_slice()),
            ("mag_hidden", self.mag_hidden.as_slice()),
        ];
        for (what, list) in lists {
            if let Some(index) = list.iter().position(|&v| v == 0 || v > MAX_DIM) {
                return Err(Error::OutOfRange {
                    what,
                    index,
                    value: list[index] as f64,
                });
            }
        }
        if self.cnn_channels.as_slice()[0] != 4 {
            return Err(Error::OutOfRange {
                what: "cnn_channels (C0 must be 4: RGB + guidance)",
                index: 0,
                value: self.cnn_channels.as_slice()[0] as f64,
            });
        }
        if let Some(index) = self
            .cnn_strides
            .as_slice()
            .iter()
            .position(|&s| s != 1 && s != 2)
        {
            return Err(Error::OutOfRange {
                what: "cnn_strides (1 or 2)",
                index,
                value: self.cnn_strides.as_slice()[index] as f64,
            });
        }
        if !self.d_model.is_multiple_of(self.n_heads) {
            return Err(Error::OutOfRange {
                what: "n_heads (must divide d_model)",
                index: 0,
                value: self.n_heads as f64,
            });
        }
        if self.n_layers > MAX_LAYERS {
            return Err(Error::CapacityExceeded {
                what: "Transformer layers",
                capacity: MAX_LAYERS,
                requested: self.n_layers,
            });
        }
        if !crate::step_input::STEP_INPUT_WIDTHS.contains(&self.step_inputs) {
            return Err(Error::OutOfRange {
                what: "step_inputs (1 or 3)",
                index: 0,
                value: self.step_inputs as f64,
            });
        }
        if self.coord_freqs > MAX_FREQS {
            return Err(Error::CapacityExceeded {
                what: "coordinate frequencies",
                capacity: MAX_FREQS,
                requested: self.coord_freqs,
            });
        }
        Ok(())
    }

    /// Slot of the first convolution weight of layer `i` (bias at `+ 1`).
    pub(crate) fn conv_slot(&self, i: usize) -> usize {
        2 * i
    }

    /// Start of the slots after the convolutions.
    pub(crate) fn after_convs(&self) -> usize {
        2 * self.n_convs()
    }

    /// Slot of the first tensor of Transformer layer `l`.
    pub(crate) fn layer_slot(&self, l: usize) -> usize {
        self.after_convs() + slot::LAYERS + slot::PER_LAYER * l
    }

    /// Start of the slots after the Transformer layers.
    pub(crate) fn after_layers(&self) -> usize {
        self.layer_slot(self.n_layers)
    }

    /// Slot of the first direction-head tensor.
    pub(crate) fn dir_slot(&self) -> usize {
        self.after_layers() + slot::HEADS
    }

    /// Slot of the first magnitude-head tensor.
    pub(crate) fn mag_slot(&self) -> usize {
        self.dir_slot() + 2 * (self.dir_hidden.len() + 1)
    }

    /// How many tensors the architecture has.
    pub fn tensor_count(&self) -> usize {
        self.mag_slot() + 2 * (self.mag_hidden.len() + 1)
    }

    /// Widths of a head's layers: `[d_state, hidden.., n_out]`.
    fn head_dims(&self, hidden: &[usize], n_out: usize, out: &mut [usize; MAX_HIDDEN + 2]) {
        out[0] = self.d_state();
        out[1..=hidden.len()].copy_from_slice(hidden);
        out[hidden.len() + 1] = n_out;
    }

    /// The value of a table dimension.
    fn dim(&self, d: Dim) -> usize {
        match d {
            Feat => self.cnn_feat,
            LastCh => self.cnn_channels.as_slice().last().copied().unwrap_or(0),
            CoordIn => self.coord_in(),
            CoordHidden => self.coord_hidden,
            CoordOut => self.coord_out,
            D => self.d_model,
            ThreeD => 3 * self.d_model,
            Ff => self.d_ff,
            FeatCoord => self.cnn_feat + self.coord_out,
            MaxLen => self.max_len,
            Step => self.step_dim,
            StepIn => self.step_inputs,
        }
    }

    /// The spec of a table entry, its name after `prefix`.
    fn entry(&self, prefix: fmt::Arguments<'_>, (name, dims): Entry) -> TensorSpec {
        let mut n = Name::EMPTY;
        // Writing to a Name never fails (it truncates).
        let _ = write!(n, "{prefix}{name}");
        let mut shape = [0usize; MAX_RANK];
        for (s, &d) in shape.iter_mut().zip(dims) {
            *s = self.dim(d);
        }
        TensorSpec {
            name: n,
            shape: Shape::of(&shape[..dims.len()]),
        }
    }

    /// Tensor `index` of the canonical order: convolutions, `cnn_proj`, `coord_obs`,
    /// `obs_proj`, `pos_table`, the Transformer layers, `final_norm`, `coord_pos`,
    /// `coord_guid`, `coord_rel`, `step`, `dir_head`, `mag_head` (weight before bias);
    /// `None` past [`tensor_count`](Self::tensor_count).
    pub fn tensor(&self, index: usize) -> Option<TensorSpec> {
        let ch = self.cnn_channels.as_slice();
        let wb = |k: usize| {
            if k.is_multiple_of(2) {
                "weight"
            } else {
                "bias"
            }
        };
        let mut name = Name::EMPTY;
        if index < self.after_convs() {
            let i = index / 2;
            let _ = write!(name, "cnn.{i}.{}", wb(index));
            let shape = if index.is_multiple_of(2) {
                Shape::of(&[ch[i + 1], ch[i], 3, 3])
            } else {
                Shape::of(&[ch[i + 1]])
            };
            Some(TensorSpec { name, shape })
        } else if index < self.layer_slot(0) {
            Some(self.entry(format_args!(""), MID[index - self.after_convs()]))
        } else if index < self.after_layers() {
            let k = index - self.layer_slot(0);
            let l = k / slot::PER_LAYER;
            Some(self.entry(format_args!("layers.{l}."), LAYER[k % slot::PER_LAYER]))
        } else if index < self.dir_slot() {
            Some(self.entry(format_args!(""), TAIL[index - self.after_layers()]))
        } else if index < self.tensor_count() {
            let mut dims = [0; MAX_HIDDEN + 2];
            let (head, k) = if index < self.mag_slot() {
                self.head_dims(self.dir_hidden.as_slice(), N_ACTIONS, &mut dims);
                ("dir_head", index - self.dir_slot())
            } else {
                self.head_dims(self.mag_hidden.as_slice(), 1, &mut dims);
                ("mag_head", index - self.mag_slot())
            };
            let i = k / 2;
            let _ = write!(name, "{head}.l{i}.{}", wb(k));
            let shape = if k.is_multiple_of(2) {
                Shape::of(&[dims[i + 1], dims[i]])
            } else {
                Shape::of(&[dims[i + 1]])
            };
            Some(TensorSpec { name, shape })
        } else {
            None
        }
    }

    /// The slot a tensor name would have, if it has the form of one of the family's
    /// names (checked exactly afterwards against [`tensor`](Self::tensor)).
    pub(crate) fn slot_of(&self, name: &[u8]) -> Option<usize> {
        let text = core::str::from_utf8(name).ok()?;
        let find = |table: &[Entry], s: &str| table.iter().position(|(n, _)| *n == s);
        if let Some(k) = find(&MID, text) {
            return Some(self.after_convs() + k);
        }
        if let Some(k) = find(&TAIL, text) {
            return Some(self.after_layers() + k);
        }
        let (head, rest) = text.split_once('.')?;
        let wb = |s: &str| match s {
            "weight" => Some(0),
            "bias" => Some(1),
            _ => None,
        };
        fn index(s: &str) -> Option<(usize, &str)> {
            let (i, r) = s.split_once('.')?;
            Some((i.parse().ok()?, r))
        }
        match head {
            "cnn" => {
                let (i, r) = index(rest)?;
                (i < self.n_convs()).then_some(())?;
                Some(self.conv_slot(i) + wb(r)?)
            }
            "layers" => {
                let (l, r) = index(rest)?;
                (l < self.n_layers).then_some(())?;
                Some(self.layer_slot(l) + find(&LAYER, r)?)
            }
            "dir_head" | "mag_head" => {
                let (l, r) = rest.split_once('.')?;
                let i: usize = l.strip_prefix('l')?.parse().ok()?;
                let (base, n) = if head == "dir_head" {
                    (self.dir_slot(), self.dir_hidden.len())
                } else {
                    (self.mag_slot(), self.mag_hidden.len())
                };
                (i <= n).then_some(())?;
                Some(base + 2 * i + wb(r)?)
            }
            _ => None,
        }
    }

    /// Parses the `architecture` JSON object (the unescaped text of the metadata value;
    /// `base` is its offset in the file, for errors). Sizes are required (but
    /// `step_inputs`, 1 when absent: the bundles made before it have none); the fixed
    /// choices and the derived sizes, when present, must have the family's values;
    /// `critic_hidden` (training only) is ignored; any other key is an error.
    pub fn from_json(text: &[u8], base: usize) -> Result<Self> {
        let mut c = Cursor::new(text, base);
        let mut ints: [Option<usize>; INT_KEYS.len()] = [None; INT_KEYS.len()];
        let mut lists: [Option<([usize; MAX_CONVS + 1], usize)>; LIST_KEYS.len()] =
            [None; LIST_KEYS.len()];
        let mut derived: [Option<usize>; DERIVED_KEYS.len()] = [None; DERIVED_KEYS.len()];
        let mut optional: [Option<usize>; OPTIONAL_KEYS.len()] = [None; OPTIONAL_KEYS.len()];
        let mut seen_other = 0u32;
        c.object(|c, key, at| {
            let bad = |what| Error::InvalidWeights {
                what,
                name: Name::from_bytes(key),
                offset: at,
            };
            if let Some(i) = INT_KEYS.iter().position(|k| k.as_bytes() == key) {
                if ints[i].is_some() {
                    return Err(bad("architecture: duplicate key"));
                }
                ints[i] = Some(c.size()?);
            } else if let Some(i) = LIST_KEYS.iter().position(|k| k.as_bytes() == key) {
                if lists[i].is_some() {
                    return Err(bad("architecture: duplicate key"));
                }
                let mut items = [0usize; MAX_CONVS + 1];
                let n = c.size_array(&mut items)?;
                lists[i] = Some((items, n));
            } else if let Some(i) = OPTIONAL_KEYS.iter().position(|k| k.as_bytes() == key) {
                if optional[i].is_some() {
                    return Err(bad("architecture: duplicate key"));
                }
                optional[i] = Some(c.size()?);
            } else if let Some(i) = DERIVED_KEYS.iter().position(|k| k.as_bytes() == key) {
                if derived[i].is_some() {
                    return Err(bad("architecture: duplicate key"));
                }
                derived[i] = Some(c.size()?);
            } else if let Some(i) = FIXED_KEYS.iter().position(|(k, _)| k.as_bytes() == key) {
                if seen_other & (1 << i) != 0 {
                    return Err(bad("architecture: duplicate key"));
                }
                seen_other |= 1 << i;
                let ok = match FIXED_KEYS[i].1 {
                    Fixed::Int(v) => c.size()? == v,
                    Fixed::Str(s) => c.string()? == s.as_bytes(),
                    Fixed::Eps => (c.number()? - 1e-5).abs() < 1e-12,
                    Fixed::AnyInt => {
                        c.size()?;
                        true
                    }
                };
                if !ok {
                    return Err(bad(
                        "architecture: a fixed choice of the family has another value",
                    ));
                }
            } else {
                return Err(bad("architecture: unknown key"));
            }
            Ok(())
        })?;
        c.end()?;
        let missing = |key: &str| Error::InvalidWeights {
            what: "architecture: missing key",
            name: Name::from(key),
            offset: base,
        };
        let mut v = [0usize; INT_KEYS.len()];
        for (i, x) in ints.iter().enumerate() {
            v[i] = x.ok_or_else(|| missing(INT_KEYS[i]))?;
        }
        let list = |i: usize| -> Result<&[usize]> {
            let (items, n) = lists[i].as_ref().ok_or_else(|| missing(LIST_KEYS[i]))?;
            Ok(&items[..*n])
        };
        let arch = Architecture {
            cnn_channels: Dims::new(list(0)?)?,
            cnn_strides: Dims::new(list(1)?)?,
            dir_hidden: Dims::new(list(2)?)?,
            mag_hidden: Dims::new(list(3)?)?,
            cnn_feat: v[0],
            coord_freqs: v[1],
            coord_hidden: v[2],
            coord_out: v[3],
            d_model: v[4],
            n_heads: v[5],
            d_ff: v[6],
            n_layers: v[7],
            max_len: v[8],
            step_dim: v[9],
            step_inputs: optional[0].unwrap_or(1),
        };
        arch.validate()?;
        let want = [arch.d_head(), arch.coord_in(), arch.d_state()];
        for (i, (got, want)) in derived.iter().zip(want).enumerate() {
            if got.is_some_and(|g| g != want) {
                return Err(Error::InvalidWeights {
                    what: "architecture: derived size disagrees with the sizes",
                    name: Name::from(DERIVED_KEYS[i]),
                    offset: base,
                });
            }
        }
        Ok(arch)
    }
}

impl<const N: usize> Dims<N> {
    /// The empty list.
    pub const EMPTY: Self = Self {
        len: 0,
        items: [0; N],
    };
}

const INT_KEYS: [&str; 10] = [
    "cnn_feat",
    "coord_freqs",
    "coord_hidden",
    "coord_out",
    "d_model",
    "n_heads",
    "d_ff",
    "n_layers",
    "max_len",
    "step_dim",
];
/// Size keys that may be absent, with the value they then take in [`Architecture`].
const OPTIONAL_KEYS: [&str; 1] = ["step_inputs"];
const LIST_KEYS: [&str; 4] = ["cnn_channels", "cnn_strides", "dir_hidden", "mag_hidden"];
const DERIVED_KEYS: [&str; 3] = ["d_head", "coord_in", "d_state"];

#[derive(Clone, Copy)]
enum Fixed {
    Int(usize),
    Str(&'static str),
    Eps,
    AnyInt,
}

const FIXED_KEYS: [(&str, Fixed); 9] = [
    ("n_actions", Fixed::Int(N_ACTIONS)),
    ("conv_kernel", Fixed::Int(3)),
    ("conv_padding", Fixed::Int(1)),
    ("norm_eps", Fixed::Eps),
    ("activation_cnn", Fixed::Str("relu")),
    ("activation_ff", Fixed::Str("gelu_erf")),
    ("transformer_norm", Fixed::Str("post")),
    ("attention_mask", Fixed::Str("causal+padding")),
    ("critic_hidden", Fixed::AnyInt),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn teacher_has_the_documented_tensors() {
        let a = Architecture::teacher();
        a.validate().unwrap();
        assert_eq!(a.tensor_count(), 97);
        let mut total = 0;
        for k in 0..a.tensor_count() {
            let s = a.tensor(k).unwrap();
            assert_eq!(a.slot_of(s.name.as_str().as_bytes()), Some(k), "{}", s.name);
            total += s.shape.numel();
        }
        assert_eq!(total, 2_935_946);
        assert!(a.tensor(97).is_none());
        assert_eq!(a.tensor(0).unwrap().name.as_str(), "cnn.0.weight");
        assert_eq!(
            a.tensor(a.mag_slot() + 5).unwrap().name.as_str(),
            "mag_head.l2.bias"
        );
        for bad in [
            "cnn.6.weight",
            "layers.4.norm1.bias",
            "dir_head.l3.weight",
            "x",
            "pos_table.x",
        ] {
            assert_eq!(a.slot_of(bad.as_bytes()), None, "{bad}");
        }
    }

    #[test]
    fn slot_constants_name_the_table_entries() {
        let at = |t: &[Entry], k: usize| t[k].0;
        assert_eq!(at(&MID, slot::PROJ), "cnn_proj.weight");
        assert_eq!(at(&MID, slot::COORD_OBS), "coord_obs.l0.weight");
        assert_eq!(at(&MID, slot::OBS_PROJ), "obs_proj.weight");
        assert_eq!(at(&MID, slot::POS_TABLE), "pos_table");
        assert_eq!(at(&LAYER, slot::IN_PROJ), "attn.in_proj.weight");
        assert_eq!(at(&LAYER, slot::OUT_PROJ), "attn.out_proj.weight");
        assert_eq!(at(&LAYER, slot::NORM1), "norm1.weight");
        assert_eq!(at(&LAYER, slot::FF0), "ff.l0.weight");
        assert_eq!(at(&LAYER, slot::FF1), "ff.l1.weight");
        assert_eq!(at(&LAYER, slot::NORM2), "norm2.weight");
        assert_eq!(at(&TAIL, slot::FINAL_NORM), "final_norm.weight");
        assert_eq!(at(&TAIL, slot::COORD_POS), "coord_pos.l0.weight");
        assert_eq!(at(&TAIL, slot::COORD_GUID), "coord_guid.l0.weight");
        assert_eq!(at(&TAIL, slot::COORD_REL), "coord_rel.l0.weight");
        assert_eq!(at(&TAIL, slot::STEP), "step.weight");
        // Hand-checked shapes of the reference teacher (method.md §5).
        let a = Architecture::teacher();
        let spec = |name: &str| {
            let k = a.slot_of(name.as_bytes()).unwrap();
            a.tensor(k).unwrap().shape.as_slice().to_vec()
        };
        assert_eq!(spec("obs_proj.weight"), [256, 320]);
        assert_eq!(spec("layers.3.attn.in_proj.weight"), [768, 256]);
        assert_eq!(spec("layers.0.ff.l1.weight"), [256, 512]);
        assert_eq!(spec("coord_rel.l0.weight"), [128, 64]);
        assert_eq!(spec("step.weight"), [32, 1]);
        assert_eq!(spec("pos_table"), [512, 256]);
        assert_eq!(spec("cnn_proj.weight"), [256, 128]);
    }

    #[test]
    fn architecture_json_is_strict() {
        let good = br#"{"cnn_channels":[4,8],"cnn_strides":[2],"cnn_feat":8,"coord_freqs":16,"coord_hidden":8,"coord_out":4,"d_model":8,"n_heads":2,"d_ff":16,"n_layers":1,"max_len":32,"step_dim":4,"dir_hidden":[8],"mag_hidden":[],"norm_eps":1e-05,"d_state":24,"activation_ff":"gelu_erf"}"#;
        let a = Architecture::from_json(good, 0).unwrap();
        assert_eq!(a.d_state(), 24);
        assert_eq!(a.tensor_count(), 2 + 9 + 12 + 16 + 4 + 2);
        let cases: [&[u8]; 6] = [
            br#"{"cnn_channels":[4,8]}"#,
            br#"{"cnn_channels":[4,8],"cnn_channels":[4,8]}"#,
            br#"{"what":1}"#,
            br#"{"activation_ff":"tanh"}"#,
            br#"{"cnn_channels":[4,8],"#,
            b"",
        ];
        for c in cases {
            assert!(Architecture::from_json(c, 0).is_err());
        }
        let text = core::str::from_utf8(good).unwrap();
        let mut buf = [0u8; 512];
        for (from, to) in [
            ("\"d_state\":24", "\"d_state\":25"),
            ("\"n_heads\":2", "\"n_heads\":3"),
            ("\"cnn_channels\":[4,8]", "\"cnn_channels\":[3,8]"),
            ("1e-05", "1e-06"),
        ] {
            let (a, b) = text.split_once(from).unwrap();
            let n = a.len() + to.len() + b.len();
            buf[..a.len()].copy_from_slice(a.as_bytes());
            buf[a.len()..a.len() + to.len()].copy_from_slice(to.as_bytes());
            buf[a.len() + to.len()..n].copy_from_slice(b.as_bytes());
            assert!(Architecture::from_json(&buf[..n], 0).is_err(), "{to}");
        }
        // The step input's width: 1 when absent, 3 with the horizon, nothing else; the
        // step embedding's weight is [step_dim, step_inputs].
        assert_eq!(a.step_inputs, 1);
        let with = |v: &str| {
            let (a, b) = text.split_once("\"step_dim\":4").unwrap();
            let mut out = [0u8; 512];
            let mut n = 0;
            for part in [a, "\"step_dim\":4,\"step_inputs\":", v, b] {
                out[n..n + part.len()].copy_from_slice(part.as_bytes());
                n += part.len();
            }
            (out, n)
        };
        let parse = |v: &str| {
            let (out, n) = with(v);
            Architecture::from_json(&out[..n], 0)
        };
        let h = parse("3").unwrap();
        assert_eq!(h.step_inputs, 3);
        let k = h.slot_of(b"step.weight").unwrap();
        assert_eq!(h.tensor(k).unwrap().shape.as_slice(), [4, 3]);
        assert_eq!(parse("1").unwrap(), a);
        for bad in ["0", "2", "4"] {
            assert!(parse(bad).is_err(), "{bad}");
        }
        assert!(parse("3,\"step_inputs\":3").is_err());
    }
}
