//! Every output of core's native runtime on one golden folder's inputs, and their FNV-1a
//! hash, in `no_std` without allocation. This is the one implementation of the procedure
//! behind `tests/golden/native-hash.txt`: [`crate::native`] calls it on x86-64 and wasm32,
//! the bare-metal harness `tests/cortex-m` on an emulated Cortex-M7, so equal hashes mean
//! the same output bits on every target.
//!
//! The caller hands in one `f32` work buffer of [`work_len`] values (a `Vec` on a host, a
//! static region on a microcontroller); outputs, frame buffers, scratch and stream memory
//! are all carved out of it. The golden files are read with core's strict JSON reader
//! ([`JsonCursor`]): `model.json` for the manifest fields and the safetensors header of
//! `inputs.safetensors` (whose `crops` have rank 5, beyond the weights reader's limit).
//!
//! The rollout's guidance is the one `model.json` names ([`guide`]): an extrapolator, or
//! for `"extrapolator": "kinematic"` (format version 2) the kinematic predictor of the
//! folder's `kinematic.safetensors`, fed the golden inputs' keyframe flags
//! (`is_keyframe`).
//!
//! ```
//! use sutureformer_golden::run::{BUNDLES, committed_hash};
//! assert!(BUNDLES.iter().all(|b| committed_hash(b.name).is_some()));
//! ```

use core::fmt;

use sutureformer_core::extrapolate::Extrapolator;
use sutureformer_core::geometry::{FrameSize, Point};
use sutureformer_core::guide::{Guide, KINEMATIC};
use sutureformer_core::kinematic::Kinematic;
use sutureformer_core::model::{JsonCursor, Model, Runtime, Stream};
use sutureformer_core::observe::GuidanceMode;
use sutureformer_core::rollout::rollout;
use sutureformer_core::split::Setting;
use sutureformer_core::step_input::MAX_STEP_INPUTS;

use crate::fnv1a;

/// The kinematic predictor's weights in a kinematic-guided folder.
pub const KINEMATIC_FILE: &str = "kinematic.safetensors";

/// One golden folder, compiled in.
pub struct Bundle {
    /// The folder's name.
    pub name: &'static str,
    pub(crate) manifest: &'static str,
    pub(crate) weights: &'static [u8],
    /// `kinematic.safetensors`; empty for a folder without one.
    pub(crate) kinematic: &'static [u8],
    pub(crate) inputs: &'static [u8],
    #[cfg_attr(not(feature = "std"), allow(dead_code))]
    pub(crate) outputs: &'static [u8],
}

impl Bundle {
    /// A folder from its files' contents (`outputs` only matters to the parity checks
    /// of [`crate::native`]).
    pub const fn new(
        name: &'static str,
        manifest: &'static str,
        weights: &'static [u8],
        inputs: &'static [u8],
        outputs: &'static [u8],
    ) -> Self {
        Self {
            name,
            manifest,
            weights,
            kinematic: &[],
            inputs,
            outputs,
        }
    }

    /// The folder with its `kinematic.safetensors` (empty: none), which a folder whose
    /// `model.json` names `kinematic` guidance needs.
    pub const fn with_kinematic(self, kinematic: &'static [u8]) -> Self {
        Self { kinematic, ..self }
    }

    /// `weights.safetensors`, the bytes a deployment keeps in flash.
    pub fn weights(&self) -> &'static [u8] {
        self.weights
    }

    /// `kinematic.safetensors` (empty when the folder has none).
    pub fn kinematic(&self) -> &'static [u8] {
        self.kinematic
    }
}

/// Calls macro `$callback!` with the golden folders of `tests/golden/`
/// (models/train/sutureformer_train/golden.py, `GOLDEN`): the one list of them (a new
/// folder is one more entry here and one more line in `tests/golden/native-hash.txt`).
/// Each entry is the folder's name and its guidance: `extrapolator`, or `kinematic` for a
/// folder that also holds [`KINEMATIC_FILE`]. [`BUNDLES`] is built from it, and so is the
/// bare-metal harness's own table, which places the files in a memory region of its
/// choice.
#[macro_export]
macro_rules! golden_folders {
    ($callback:ident) => {
        $callback!(
            "teacher-window" extrapolator,
            "teacher-causal" extrapolator,
            "student-window" extrapolator,
            "student-causal" extrapolator,
            "student-causal-s3" extrapolator,
            "student-window-circle" extrapolator,
            "student-causal-kinematic" kinematic,
            "student-causal-horizon" kinematic,
        )
    };
}

/// `kinematic.safetensors` of a folder whose [`golden_folders!`] entry says `kinematic`.
macro_rules! kinematic_file {
    ($name:literal extrapolator) => {
        &[]
    };
    ($name:literal kinematic) => {
        include_bytes!(concat!("../golden/", $name, "/kinematic.safetensors"))
    };
}

/// Bytes on an 8-byte boundary: safetensors pads its header to 8 bytes, so every `f32`
/// tensor of an aligned file is 4-aligned and the layers read their weights as `f32`
/// words (core's `Tensor::as_f32s`, the path of a bundle loaded into a `Vec`, with its
/// SIMD kernels) on every target, instead of wherever the linker happens to place
/// them.
#[repr(C, align(8))]
pub struct Aligned<const N: usize>(pub [u8; N]);

/// A file's bytes compiled in on an 8-byte boundary ([`Aligned`]).
macro_rules! aligned_bytes {
    ($path:expr) => {{
        const BYTES: &[u8] = include_bytes!($path);
        const ALIGNED: &Aligned<{ BYTES.len() }> = &Aligned(*include_bytes!($path));
        &ALIGNED.0
    }};
}

macro_rules! bundles {
    ($($name:literal $guide:ident),* $(,)?) => {
        [$(Bundle {
            name: $name,
            manifest: include_str!(concat!("../golden/", $name, "/model.json")),
            weights: aligned_bytes!(concat!("../golden/", $name, "/weights.safetensors")),
            kinematic: kinematic_file!($name $guide),
            inputs: include_bytes!(concat!("../golden/", $name, "/inputs.safetensors")),
            outputs: include_bytes!(concat!("../golden/", $name, "/outputs.safetensors")),
        }),*]
    };
}

macro_rules! count {
    ($($name:literal $guide:ident),* $(,)?) => {
        [$($name),*].len()
    };
}

/// How many golden folders [`golden_folders!`] lists.
pub const FOLDERS: usize = golden_folders!(count);

/// The golden folders, compiled in.
pub const BUNDLES: [Bundle; FOLDERS] = golden_folders!(bundles);

/// `tests/golden/native-hash.txt`: lines `<folder> <16 hex digits>`, `#` comments.
pub const HASHES: &str = include_str!("../golden/native-hash.txt");

/// The committed hash of folder `name` in [`HASHES`].
pub fn committed_hash(name: &str) -> Option<u64> {
    HASHES
        .lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| {
            let mut w = l.split_whitespace();
            match (w.next(), w.next(), w.next()) {
                (Some(n), Some(h), None) if n == name => u64::from_str_radix(h, 16).ok(),
                _ => None,
            }
        })
}

/// Sequences per golden input batch.
pub const B: usize = 2;
/// Frames per golden sequence (padded ones included).
pub const T: usize = 5;
/// Rows of the golden policy batch.
pub const P: usize = 3;
/// The longest rollout the golden inputs may ask for.
pub const MAX_PRED: usize = 64;

/// Why a golden run failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Error {
    /// Core refused a call.
    Core {
        /// The golden folder.
        bundle: &'static str,
        /// The call.
        during: &'static str,
        /// Core's error.
        error: sutureformer_core::Error,
    },
    /// A golden file is malformed.
    Input {
        /// The golden folder.
        bundle: &'static str,
        /// The file.
        file: &'static str,
        /// The tensor or key concerned.
        name: &'static str,
        /// What is wrong.
        what: &'static str,
    },
    /// After pushing a frame, the stream's `z_ctx` or CNN feature differs from `encode` of
    /// the same prefix (or `frame_features`).
    StreamMismatch {
        /// The golden folder.
        bundle: &'static str,
        /// The sample.
        sample: usize,
        /// The frame.
        frame: usize,
    },
    /// The work buffer is shorter than [`work_len`].
    WorkTooSmall {
        /// The golden folder.
        bundle: &'static str,
        /// `f32`s needed.
        needed: usize,
        /// `f32`s given.
        available: usize,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Core {
                bundle,
                during,
                error,
            } => write!(f, "{bundle}: {during}: {error}"),
            Error::Input {
                bundle,
                file,
                name,
                what,
            } => write!(f, "{bundle}/{file}: `{name}`: {what}"),
            Error::StreamMismatch {
                bundle,
                sample,
                frame,
            } => write!(
                f,
                "{bundle} sample {sample} frame {frame}: the stream differs from encode"
            ),
            Error::WorkTooSmall {
                bundle,
                needed,
                available,
            } => write!(
                f,
                "{bundle}: work buffer of {available} f32 values, {needed} needed"
            ),
        }
    }
}

impl core::error::Error for Error {}

/// The result of a golden run.
pub type Result<T> = core::result::Result<T, Error>;

/// Attaches the folder and the call to a core error.
trait Context<T> {
    fn during(self, bundle: &'static str, during: &'static str) -> Result<T>;
}

impl<T> Context<T> for sutureformer_core::Result<T> {
    fn during(self, bundle: &'static str, during: &'static str) -> Result<T> {
        self.map_err(|error| Error::Core {
            bundle,
            during,
            error,
        })
    }
}

/// The guidance source `model.json`'s `extrapolator` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuideName {
    /// One of core's extrapolators.
    Extrapolator(Extrapolator),
    /// The kinematic predictor of the folder's [`KINEMATIC_FILE`] (format version 2).
    Kinematic,
}

impl core::str::FromStr for GuideName {
    type Err = sutureformer_core::Error;

    fn from_str(s: &str) -> sutureformer_core::Result<Self> {
        if s == KINEMATIC {
            Ok(GuideName::Kinematic)
        } else {
            s.parse().map(GuideName::Extrapolator)
        }
    }
}

/// What the runtime needs from `model.json`.
#[derive(Debug, Clone, Copy)]
pub struct Manifest {
    /// `format_version` (1, or 2 for kinematic guidance).
    pub format_version: u32,
    /// `delta_max`.
    pub delta_max: f32,
    /// `guidance_mode`.
    pub mode: GuidanceMode,
    /// `setting` (a kinematic predictor has its observed keyframe count of slots).
    pub setting: Setting,
    /// `extrapolator`: the guidance source.
    pub guide: GuideName,
    /// `crop_size`.
    pub crop: usize,
    /// `obs_stride`.
    pub obs_stride: usize,
}

/// The oldest and newest `format_version` the golden harness reads (as
/// `sutureformer-bundle`: 2 adds kinematic guidance).
pub const FORMAT_VERSIONS: core::ops::RangeInclusive<u32> = 1..=2;

/// Reads the manifest fields of `b`'s `model.json` (top-level keys; each exactly once).
/// Kinematic guidance needs format version 2.
pub fn manifest(b: &Bundle) -> Result<Manifest> {
    let bad = |name, what| Error::Input {
        bundle: b.name,
        file: "model.json",
        name,
        what,
    };
    let json = |error| Error::Core {
        bundle: b.name,
        during: "reading model.json",
        error,
    };
    let (mut delta_max, mut mode, mut extrapolator) = (None, None, None);
    let (mut crop, mut obs_stride) = (None, None);
    let (mut format_version, mut setting) = (None, None);
    let mut c = JsonCursor::new(b.manifest.as_bytes(), 0);
    c.object(|c, key, at| {
        let raw = c.value()?;
        let text = core::str::from_utf8(raw).unwrap_or("");
        let unquoted = text.strip_prefix('"').and_then(|t| t.strip_suffix('"'));
        let duplicate = match key {
            b"delta_max" => delta_max
                .replace(text.parse::<f64>().map(|v| v as f32))
                .is_some(),
            b"guidance_mode" => mode
                .replace(unquoted.map(str::parse::<GuidanceMode>))
                .is_some(),
            b"extrapolator" => extrapolator
                .replace(unquoted.map(str::parse::<GuideName>))
                .is_some(),
            b"setting" => setting
                .replace(unquoted.map(str::parse::<Setting>))
                .is_some(),
            b"format_version" => format_version.replace(text.parse::<u32>()).is_some(),
            b"crop_size" => crop.replace(text.parse::<usize>()).is_some(),
            b"obs_stride" => obs_stride.replace(text.parse::<usize>()).is_some(),
            _ => false,
        };
        if duplicate {
            return Err(sutureformer_core::Error::InvalidWeights {
                what: "model.json: duplicate key",
                name: sutureformer_core::model::Name::from_bytes(key),
                offset: at,
            });
        }
        Ok(())
    })
    .map_err(json)?;
    c.end().map_err(json)?;
    let missing = "missing";
    let m = Manifest {
        format_version: format_version
            .ok_or(bad("format_version", missing))?
            .ok()
            .filter(|v| FORMAT_VERSIONS.contains(v))
            .ok_or(bad("format_version", "not 1 or 2"))?,
        delta_max: delta_max
            .ok_or(bad("delta_max", missing))?
            .map_err(|_| bad("delta_max", "not a number"))?,
        mode: mode
            .ok_or(bad("guidance_mode", missing))?
            .ok_or(bad("guidance_mode", "not a string"))?
            .during(b.name, "model.json guidance_mode")?,
        setting: setting
            .ok_or(bad("setting", missing))?
            .ok_or(bad("setting", "not a string"))?
            .during(b.name, "model.json setting")?,
        guide: extrapolator
            .ok_or(bad("extrapolator", missing))?
            .ok_or(bad("extrapolator", "not a string"))?
            .during(b.name, "model.json extrapolator")?,
        crop: crop
            .ok_or(bad("crop_size", missing))?
            .map_err(|_| bad("crop_size", "not a non-negative integer"))?,
        obs_stride: obs_stride
            .ok_or(bad("obs_stride", missing))?
            .map_err(|_| bad("obs_stride", "not a non-negative integer"))?,
    };
    if m.guide == GuideName::Kinematic && m.format_version < 2 {
        return Err(bad(
            "format_version",
            "kinematic guidance needs format version 2",
        ));
    }
    Ok(m)
}

/// The test-time guidance of `b`: the extrapolator its manifest `m` names, or the
/// kinematic predictor of its `kinematic.safetensors` (borrowed zero-copy), which must be
/// path-only (no scene values) with the setting's observed keyframe count of slots.
pub fn guide(b: &Bundle, m: &Manifest) -> Result<Guide<'static>> {
    let e = match m.guide {
        GuideName::Extrapolator(e) => return Ok(Guide::Extrapolator(e)),
        GuideName::Kinematic => b.kinematic,
    };
    let bad = |what| Error::Input {
        bundle: b.name,
        file: KINEMATIC_FILE,
        name: KINEMATIC_FILE,
        what,
    };
    if e.is_empty() {
        return Err(bad("missing (model.json's extrapolator is kinematic)"));
    }
    let k = Kinematic::from_safetensors(e).during(b.name, "loading kinematic.safetensors")?;
    let layout = k.layout();
    if layout.scene() != 0 {
        return Err(bad(
            "the predictor reads scene values; guidance must come from the path alone",
        ));
    }
    if layout.keyframes() != m.setting.observed_keyframes() {
        return Err(bad(
            "keyframe slots differ from the setting's observed keyframes",
        ));
    }
    Ok(Guide::Kinematic(k))
}

/// One tensor of a safetensors file: raw dtype, element count and data.
struct Tensor<'a> {
    dtype: &'a [u8],
    numel: usize,
    data: &'a [u8],
}

/// The highest rank the golden inputs use, with room to spare.
const MAX_RANK: usize = 8;

/// Finds tensor `name` in the safetensors `file` (header syntax checked by core's reader).
#[cfg(test)]
fn find<'a>(file: &'a [u8], name: &str) -> core::result::Result<Tensor<'a>, &'static str> {
    lookup(file, name)?.ok_or("tensor missing")
}

/// Tensor `name` of the safetensors `file`, `None` when the file has no such tensor.
fn lookup<'a>(
    file: &'a [u8],
    name: &str,
) -> core::result::Result<Option<Tensor<'a>>, &'static str> {
    let len = file
        .get(..8)
        .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .ok_or("truncated: no 8-byte header length")?;
    let end = usize::try_from(len)
        .ok()
        .and_then(|n| n.checked_add(8))
        .filter(|&e| e <= file.len())
        .ok_or("header length exceeds the file")?;
    let (header, data) = (&file[8..end], &file[end..]);
    let mut found = None;
    let mut c = JsonCursor::new(header, 8);
    c.object(|c, key, _| {
        if key != name.as_bytes() {
            return c.value().map(|_| ());
        }
        let (mut dtype, mut numel, mut range) = (None, None, None);
        c.object(|c, k, _| {
            match k {
                b"dtype" => dtype = Some(c.string()?),
                b"shape" => {
                    let mut dims = [0usize; MAX_RANK];
                    let n = c.size_array(&mut dims)?;
                    numel = Some(dims[..n].iter().try_fold(1usize, |a, &d| a.checked_mul(d)));
                }
                b"data_offsets" => {
                    let mut o = [0usize; 2];
                    range = Some((c.size_array(&mut o)?, o[0], o[1]));
                }
                _ => {
                    c.value()?;
                }
            }
            Ok(())
        })?;
        found = Some((dtype, numel, range));
        Ok(())
    })
    .map_err(|_| "malformed safetensors header")?;
    c.end().map_err(|_| "malformed safetensors header")?;
    let Some((dtype, numel, range)) = found else {
        return Ok(None);
    };
    let (Some(dtype), Some(numel), Some((2, begin, end))) = (dtype, numel, range) else {
        return Err("entry lacks dtype, shape or two data_offsets");
    };
    let numel = numel.ok_or("shape overflows")?;
    let data = data
        .get(begin..end)
        .ok_or("data offsets outside the file")?;
    Ok(Some(Tensor { dtype, numel, data }))
}

/// The golden inputs of one folder, borrowed from `inputs.safetensors`.
struct Inputs<'a> {
    /// `[B, T, 4, S, S]` bytes.
    crops: &'a [u8],
    /// `[B, T]`, normalised.
    coords: [Point; B * T],
    /// `[B]`, each `1..=T`.
    n_obs: [usize; B],
    /// `[B, T]`, from the optional `is_keyframe` (u8 0/1); all false without it.
    is_keyframe: [bool; B * T],
    /// Whether the inputs hold `is_keyframe` (kinematic guidance reads it).
    has_keyframes: bool,
    frame: FrameSize,
    n_pred: usize,
    /// `[P, D]` little-endian `f32`.
    policy_z: &'a [u8],
    policy_pos: [Point; P],
    policy_goal: [Point; P],
    /// `[P, S]` step inputs (`S` = the model's `step_inputs`), each row's first `S` used.
    policy_ratio: [[f32; MAX_STEP_INPUTS]; P],
}

fn f32_at(data: &[u8], i: usize) -> f32 {
    let b = &data[4 * i..4 * i + 4];
    f32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

fn i64_at(data: &[u8], i: usize) -> i64 {
    let b = &data[8 * i..8 * i + 8];
    i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
}

fn inputs<'a>(b: &'a Bundle, crop: usize, d: usize, step_inputs: usize) -> Result<Inputs<'a>> {
    let bad = |name, what| Error::Input {
        bundle: b.name,
        file: "inputs.safetensors",
        name,
        what,
    };
    // Tensor `name` if the file has it: dtype and element count checked, then its data.
    let get_opt = |name: &'static str, dtype: &[u8], len: usize| -> Result<Option<&'a [u8]>> {
        let Some(t) = lookup(b.inputs, name).map_err(|what| bad(name, what))? else {
            return Ok(None);
        };
        let size = match dtype {
            b"U8" => 1,
            b"F32" => 4,
            _ => 8,
        };
        if t.dtype != dtype || t.numel != len || t.data.len() != len * size {
            return Err(bad(name, "unexpected dtype or element count"));
        }
        Ok(Some(t.data))
    };
    let get = |name: &'static str, dtype: &[u8], len: usize| -> Result<&'a [u8]> {
        get_opt(name, dtype, len)?.ok_or(bad(name, "tensor missing"))
    };
    let points = |name, out: &mut [Point]| -> Result<()> {
        let data = get(name, b"F32", 2 * out.len())?;
        for (i, p) in out.iter_mut().enumerate() {
            *p = Point::new(f32_at(data, 2 * i), f32_at(data, 2 * i + 1));
        }
        Ok(())
    };
    let fs = get("frame_size", b"I64", 2)?;
    let size = |i| u32::try_from(i64_at(fs, i)).map_err(|_| bad("frame_size", "not a u32"));
    let frame = FrameSize::new(size(0)?, size(1)?).during(b.name, "inputs frame_size")?;
    let n_obs_data = get("n_obs", b"I64", B)?;
    let mut n_obs = [0usize; B];
    for (s, n) in n_obs.iter_mut().enumerate() {
        *n = usize::try_from(i64_at(n_obs_data, s))
            .ok()
            .filter(|n| (1..=T).contains(n))
            .ok_or(bad("n_obs", "not in 1..=T"))?;
    }
    let n_pred = usize::try_from(i64_at(get("n_pred", b"I64", 1)?, 0))
        .ok()
        .filter(|&n| n <= MAX_PRED)
        .ok_or(bad("n_pred", "not in 0..=MAX_PRED"))?;
    let flags = get_opt("is_keyframe", b"U8", B * T)?;
    let mut is_keyframe = [false; B * T];
    if let Some(flags) = flags {
        for (k, &v) in is_keyframe.iter_mut().zip(flags) {
            *k = match v {
                0 => false,
                1 => true,
                _ => return Err(bad("is_keyframe", "not 0 or 1")),
            };
        }
    }
    let mut inp = Inputs {
        crops: get("crops", b"U8", B * T * 4 * crop * crop)?,
        coords: [Point::default(); B * T],
        n_obs,
        is_keyframe,
        has_keyframes: flags.is_some(),
        frame,
        n_pred,
        policy_z: get("policy_z_ctx", b"F32", P * d)?,
        policy_pos: [Point::default(); P],
        policy_goal: [Point::default(); P],
        policy_ratio: [[0.0; MAX_STEP_INPUTS]; P],
    };
    points("coords", &mut inp.coords)?;
    points("policy_pos", &mut inp.policy_pos)?;
    points("policy_goal", &mut inp.policy_goal)?;
    let width = step_inputs.min(MAX_STEP_INPUTS);
    let ratio = get("policy_step_ratio", b"F32", P * width)?;
    for (i, r) in inp.policy_ratio.iter_mut().enumerate() {
        for (j, v) in r[..width].iter_mut().enumerate() {
            *v = f32_at(ratio, i * width + j);
        }
    }
    Ok(inp)
}

/// Every native output on one folder's golden inputs, laid out like PyTorch's, borrowed
/// from the work buffer.
#[derive(Debug)]
pub struct Outputs<'w> {
    /// `[B, T, F]`: every frame, padded ones included.
    pub cnn_features: &'w [f32],
    /// `[B, T, D]`, valid frames only (padded rows stay 0).
    pub z_frames: &'w [f32],
    /// `[B, D]`.
    pub z_ctx: &'w [f32],
    /// `[P, 9]`: the policy batch.
    pub logits: &'w [f32],
    /// `[P]`.
    pub magnitude: &'w [f32],
    /// `[B, n_pred, 2]`.
    pub rollout_guidance: &'w [f32],
    /// `[B, n_pred, 2]`.
    pub rollout_positions: &'w [f32],
}

impl Outputs<'_> {
    /// The outputs in hash order.
    pub fn parts(&self) -> [&[f32]; 7] {
        [
            self.cnn_features,
            self.z_frames,
            self.z_ctx,
            self.logits,
            self.magnitude,
            self.rollout_guidance,
            self.rollout_positions,
        ]
    }

    /// [`hash`] of [`parts`](Self::parts).
    pub fn hash(&self) -> u64 {
        hash(self.parts())
    }
}

/// FNV-1a 64 over the bit patterns (little-endian) of every value of `parts`, in order:
/// the hash of `tests/golden/native-hash.txt`.
pub fn hash(parts: [&[f32]; 7]) -> u64 {
    fnv1a(
        parts
            .into_iter()
            .flatten()
            .flat_map(|v| v.to_bits().to_le_bytes()),
    )
}

/// Counts (of a caller's clock: instructions, cycles, nothing) spent in each part of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Timings {
    /// Every streamed push, `[B, T]` (0 for padded frames).
    pub push: [u64; B * T],
    /// [`Model::encode`] of each sample's whole observation (its valid frames).
    pub encode: [u64; B],
    /// The rollout of each sample (`n_pred` policy steps and the guidance).
    pub rollout: [u64; B],
    /// The policy batch (`P` steps).
    pub policy_batch: u64,
}

/// The sizes of one folder's run, in `f32` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sizes {
    /// One frame, `4 S²`.
    pub frame: usize,
    /// [`Model::scratch_len`]`(T)`.
    pub scratch: usize,
    /// [`Model::stream_len`]`(T)`.
    pub stream: usize,
    /// The outputs.
    pub outputs: usize,
    /// One `D`-vector (a prefix's `z_ctx`, a policy input).
    pub vectors: usize,
    /// All of it: [`work_len`].
    pub total: usize,
}

fn output_len(d: usize, f: usize, n_pred: usize) -> [usize; 7] {
    [
        B * T * f,
        B * T * d,
        B * d,
        P * 9,
        P,
        B * n_pred * 2,
        B * n_pred * 2,
    ]
}

/// The native model of a golden folder, configured from its manifest as a bundle loader
/// does (`δ_max`, crop, guidance mode, observation stride).
pub fn model(b: &Bundle) -> Result<(Manifest, Model<'static>)> {
    let m = manifest(b)?;
    let model = Model::from_safetensors(b.weights, m.delta_max)
        .and_then(|model| model.with_crop(m.crop))
        .and_then(|model| model.with_guidance(m.mode))
        .and_then(|model| model.with_obs_stride(m.obs_stride))
        .during(b.name, "loading weights.safetensors")?;
    Ok((m, model))
}

/// The buffer sizes of a run on `b`.
pub fn sizes(b: &Bundle) -> Result<Sizes> {
    let (m, model) = model(b)?;
    let inp = inputs(b, m.crop, model.d_model(), model.architecture().step_inputs)?;
    Ok(sizes_of(&model, inp.n_pred))
}

fn sizes_of(model: &Model<'_>, n_pred: usize) -> Sizes {
    let (d, f) = (model.d_model(), model.architecture().cnn_feat);
    let outputs = output_len(d, f, n_pred).iter().sum::<usize>();
    let (frame, scratch, stream) = (model.frame_len(), model.scratch_len(T), model.stream_len(T));
    let vectors = d;
    let total = [outputs, vectors, T.saturating_mul(frame), scratch, stream]
        .iter()
        .fold(0usize, |a, &n| a.saturating_add(n));
    Sizes {
        frame,
        scratch,
        stream,
        outputs,
        vectors,
        total,
    }
}

/// The `f32` count of the work buffer that [`run`] needs for `b`.
pub fn work_len(b: &Bundle) -> Result<usize> {
    Ok(sizes(b)?.total)
}

/// Splits `n` values off the front of `buf` (the length was checked against [`work_len`]).
fn take<'w>(buf: &mut &'w mut [f32], n: usize) -> &'w mut [f32] {
    let (head, tail) = core::mem::take(buf).split_at_mut(n);
    *buf = tail;
    head
}

/// Runs the native runtime on one folder: per-frame features, the per-frame outputs (the
/// `z_ctx` of the observation ending at each frame: `encode` of that prefix, and for
/// `causal` models the stream after that push, checked bit-equal), the policy batch and
/// the rollout, guided by [`guide`] (kinematic guidance with the inputs' keyframe flags).
///
/// `clock` is read around the streamed pushes, each `encode`, the policy batch and each
/// rollout (pass `|| 0` when nothing is measured).
pub fn run<'w>(
    b: &Bundle,
    work: &'w mut [f32],
    clock: &mut dyn FnMut() -> u64,
) -> Result<(Outputs<'w>, Timings)> {
    let (m, model) = model(b)?;
    let guide = guide(b, &m)?;
    let (d, f) = (model.d_model(), model.architecture().cnn_feat);
    let fl = model.frame_len();
    let step_inputs = model.architecture().step_inputs;
    let inp = inputs(b, m.crop, d, step_inputs)?;
    if matches!(guide, Guide::Kinematic(_)) && !inp.has_keyframes {
        return Err(Error::Input {
            bundle: b.name,
            file: "inputs.safetensors",
            name: "is_keyframe",
            what: "missing (kinematic guidance reads the observed frames' keyframe flags)",
        });
    }
    let needed = sizes_of(&model, inp.n_pred).total;
    if work.len() < needed {
        return Err(Error::WorkTooSmall {
            bundle: b.name,
            needed,
            available: work.len(),
        });
    }
    let mut rest = work;
    let [l0, l1, l2, l3, l4, l5, l6] = output_len(d, f, inp.n_pred);
    let cnn_features = take(&mut rest, l0);
    let z_frames = take(&mut rest, l1);
    let z_ctx = take(&mut rest, l2);
    let logits = take(&mut rest, l3);
    let magnitude = take(&mut rest, l4);
    let rollout_guidance = take(&mut rest, l5);
    let rollout_positions = take(&mut rest, l6);
    let z = take(&mut rest, d);
    let images = take(&mut rest, T * fl);
    let scratch = take(&mut rest, model.scratch_len(T));
    let memory = take(&mut rest, model.stream_len(T));
    for v in [
        &mut *cnn_features,
        &mut *z_frames,
        &mut *z_ctx,
        &mut *logits,
        &mut *magnitude,
        &mut *rollout_guidance,
        &mut *rollout_positions,
    ] {
        v.fill(0.0);
    }
    let mut timings = Timings::default();
    let causal = m.mode == GuidanceMode::Causal;
    let same = |a: &[f32], b: &[f32]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    };
    for s in 0..B {
        let n = inp.n_obs[s];
        for (x, &v) in images.iter_mut().zip(&inp.crops[s * T * fl..][..T * fl]) {
            *x = f32::from(v) / 255.0;
        }
        let coords = &inp.coords[s * T..][..n];
        for t in 0..T {
            let dst = &mut cnn_features[(s * T + t) * f..][..f];
            model
                .frame_features(&images[t * fl..][..fl], scratch, dst)
                .during(b.name, "frame_features")?;
        }
        let mut stream = if causal {
            Some(Stream::new(&model, T, memory).during(b.name, "opening the stream")?)
        } else {
            None
        };
        for t in 0..n {
            // The z_ctx of the observation ending at frame t: `encode` of the prefix ...
            let start = clock();
            model
                .encode(&images[..(t + 1) * fl], &coords[..=t], scratch, &mut *z)
                .during(b.name, "encode")?;
            timings.encode[s] = clock().wrapping_sub(start);
            // ... and, for causal models, the stream after pushing frame t: the same bits.
            if let Some(stream) = stream.as_mut() {
                let start = clock();
                stream
                    .push(&images[t * fl..][..fl], coords[t])
                    .during(b.name, "streamed push")?;
                timings.push[s * T + t] = clock().wrapping_sub(start);
                let mismatch = Error::StreamMismatch {
                    bundle: b.name,
                    sample: s,
                    frame: t,
                };
                let feature = &cnn_features[(s * T + t) * f..][..f];
                if !stream.z_ctx().is_some_and(|zs| same(zs, z))
                    || !stream.features(t).is_some_and(|fs| same(fs, feature))
                {
                    return Err(mismatch);
                }
            }
            z_frames[(s * T + t) * d..][..d].copy_from_slice(z);
        }
        z_ctx[s * d..][..d].copy_from_slice(z);
    }
    let start = clock();
    for i in 0..P {
        for (k, v) in z.iter_mut().enumerate() {
            *v = f32_at(inp.policy_z, i * d + k);
        }
        let r = model
            .step(
                &*z,
                inp.policy_pos[i],
                inp.policy_goal[i],
                &inp.policy_ratio[i][..step_inputs],
                scratch,
            )
            .during(b.name, "policy step")?;
        logits[i * 9..][..9].copy_from_slice(&r.logits);
        magnitude[i] = r.magnitude;
    }
    timings.policy_batch = clock().wrapping_sub(start);
    let mut rt = Runtime::new(&model, scratch);
    let np = inp.n_pred;
    let mut goals = [Point::default(); MAX_PRED];
    let mut positions = [Point::default(); MAX_PRED];
    for s in 0..B {
        let observed = &inp.coords[s * T..][..inp.n_obs[s]];
        let start = clock();
        rollout(
            &mut rt,
            &z_ctx[s * d..][..d],
            observed,
            // Keyframe flags are read by kinematic guidance only.
            &inp.is_keyframe[s * T..][..observed.len()],
            inp.frame,
            &guide,
            &mut goals[..np],
            &mut positions[..np],
        )
        .during(b.name, "rollout")?;
        timings.rollout[s] = clock().wrapping_sub(start);
        for (k, (g, p)) in goals[..np].iter().zip(&positions[..np]).enumerate() {
            rollout_guidance[(s * np + k) * 2..][..2].copy_from_slice(&[g.x, g.y]);
            rollout_positions[(s * np + k) * 2..][..2].copy_from_slice(&[p.x, p.y]);
        }
    }
    let outputs = Outputs {
        cnn_features,
        z_frames,
        z_ctx,
        logits,
        magnitude,
        rollout_guidance,
        rollout_positions,
    };
    Ok((outputs, timings))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_manifest(manifest: &'static str) -> Bundle {
        Bundle::new("t", manifest, &[], &[], &[])
    }

    #[test]
    fn manifest_fields_are_read_exactly_once() {
        let good = r#"{"x": {"y": [1, null]}, "format_version": 1, "delta_max": 0.07,
            "guidance_mode": "causal", "setting": "kf3", "extrapolator": "circle",
            "crop_size": 64, "obs_stride": 3}"#;
        let m = manifest(&with_manifest(good)).unwrap();
        assert_eq!(m.delta_max, 0.07f32);
        assert_eq!(m.mode, GuidanceMode::Causal);
        assert_eq!(m.guide, GuideName::Extrapolator(Extrapolator::Circle));
        assert_eq!((m.format_version, m.setting), (1, Setting::Kf3));
        assert_eq!((m.crop, m.obs_stride), (64, 3));
        const REST: &str = r#""format_version": 2, "setting": "kf6", "crop_size": 64"#;
        let kinematic = std::format!(
            r#"{{"delta_max": 0.05, "guidance_mode": "causal", "extrapolator": "kinematic", "obs_stride": 1, {REST}}}"#
        );
        let m = manifest(&with_manifest(kinematic.clone().leak())).unwrap();
        assert_eq!((m.guide, m.format_version), (GuideName::Kinematic, 2));
        let bad = [
            // a key twice, a key missing, wrong types, a bad name, trailing text
            r#"{"delta_max": 0.07, "delta_max": 0.05, "guidance_mode": "causal", "extrapolator": "circle", "obs_stride": 3, "#,
            r#"{"guidance_mode": "causal", "extrapolator": "circle", "obs_stride": 3, "#,
            r#"{"delta_max": "0.07", "guidance_mode": "causal", "extrapolator": "circle", "obs_stride": 3, "#,
            r#"{"delta_max": 0.07, "guidance_mode": 1, "extrapolator": "circle", "obs_stride": 3, "#,
            r#"{"delta_max": 0.07, "guidance_mode": "causal", "extrapolator": "spiral", "obs_stride": 3, "#,
            r#"{"delta_max": 0.07, "guidance_mode": "causal", "extrapolator": "circle", "obs_stride": 3.5, "#,
            // kinematic guidance in a version 1 manifest, an unknown version
            r#"{"delta_max": 0.07, "guidance_mode": "causal", "extrapolator": "kinematic", "obs_stride": 3, "format_version": 1, "#,
            r#"{"delta_max": 0.07, "guidance_mode": "causal", "extrapolator": "circle", "obs_stride": 3, "format_version": 3, "#,
        ];
        for text in bad {
            let text = std::format!("{text}{REST}}}");
            assert!(
                manifest(&with_manifest(text.clone().leak())).is_err(),
                "{text}"
            );
        }
        let trailing = std::format!("{} x", &kinematic);
        assert!(manifest(&with_manifest(trailing.leak())).is_err());
    }

    #[test]
    fn kinematic_guidance_comes_from_the_folder_and_fits_its_setting() {
        let b = BUNDLES
            .iter()
            .find(|b| b.name == "student-causal-kinematic")
            .unwrap();
        let m = manifest(b).unwrap();
        assert_eq!((m.guide, m.setting), (GuideName::Kinematic, Setting::Kf6));
        assert!(matches!(guide(b, &m), Ok(Guide::Kinematic(k)) if k.layout().keyframes() == 6));
        // Its file missing, or a kf3 setting (3 slots) for its 6 slots.
        let none = Bundle::new(b.name, b.manifest, b.weights, b.inputs, &[]);
        let e = guide(&none, &m).unwrap_err();
        assert!(
            matches!(
                e,
                Error::Input {
                    file: KINEMATIC_FILE,
                    ..
                }
            ),
            "{e}"
        );
        let kf3 = Manifest {
            setting: Setting::Kf3,
            ..m
        };
        assert!(guide(b, &kf3).is_err());
        // Garbage weights are core's error, named.
        let junk =
            Bundle::new(b.name, b.manifest, b.weights, b.inputs, &[]).with_kinematic(b"junk");
        assert!(matches!(guide(&junk, &m), Err(Error::Core { .. })));
        // The inputs without keyframe flags are refused.
        let other = BUNDLES.iter().find(|b| b.name == "student-causal").unwrap();
        let no_flags = Bundle::new(b.name, b.manifest, b.weights, other.inputs, &[])
            .with_kinematic(b.kinematic);
        let mut work = std::vec![0.0f32; work_len(&no_flags).unwrap()];
        let e = run(&no_flags, &mut work, &mut || 0).unwrap_err();
        assert!(
            matches!(
                e,
                Error::Input {
                    name: "is_keyframe",
                    ..
                }
            ),
            "{e}"
        );
    }

    /// A safetensors file of one header and `data`.
    fn file(header: &str, data: &[u8]) -> std::vec::Vec<u8> {
        let mut f = (header.len() as u64).to_le_bytes().to_vec();
        f.extend_from_slice(header.as_bytes());
        f.extend_from_slice(data);
        f
    }

    #[test]
    fn tensors_are_found_and_checked() {
        let f = file(
            r#"{"__metadata__": {"k": "v"}, "a": {"dtype": "U8", "shape": [1, 2, 1, 1, 1], "data_offsets": [0, 2]}, "b": {"dtype": "F32", "shape": [1], "data_offsets": [2, 6]}}"#,
            &[7, 8, 0, 0, 128, 63],
        );
        let a = find(&f, "a").unwrap();
        assert_eq!((a.dtype, a.numel, a.data), (&b"U8"[..], 2, &[7u8, 8][..]));
        let b = find(&f, "b").unwrap();
        assert_eq!(f32_at(b.data, 0), 1.0);
        assert_eq!(find(&f, "c").err(), Some("tensor missing"));
        assert!(find(&f[..7], "a").is_err());
        assert!(find(&f[..20], "a").is_err());
        let outside = file(
            r#"{"a": {"dtype": "U8", "shape": [4], "data_offsets": [0, 4]}}"#,
            &[1, 2],
        );
        assert_eq!(
            find(&outside, "a").err(),
            Some("data offsets outside the file")
        );
        let overflow = file(
            r#"{"a": {"dtype": "U8", "shape": [65536, 65536, 65536, 65536, 65536], "data_offsets": [0, 0]}}"#,
            &[],
        );
        assert_eq!(find(&overflow, "a").err(), Some("shape overflows"));
        let partial = file(r#"{"a": {"dtype": "U8", "shape": [0]}}"#, &[]);
        assert!(find(&partial, "a").is_err());
    }

    #[test]
    fn work_buffers_too_small_are_errors() {
        let b = &BUNDLES[3];
        let n = work_len(b).unwrap();
        let mut work = std::vec![0.0f32; n - 1];
        assert!(matches!(
            run(b, &mut work, &mut || 0),
            Err(Error::WorkTooSmall { .. })
        ));
    }
}
