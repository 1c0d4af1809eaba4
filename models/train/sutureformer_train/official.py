"""Mapping a checkpoint of the authors' public PyTorch release onto our bundle tensors.

The release, as we understand it, is built from PyTorch's own modules: a per-frame CNN of
``nn.Conv3d`` with kernel ``(1, 3, 3)`` + ``nn.BatchNorm3d`` + ReLU in one
``nn.Sequential``, a Linear after the global pool, four coordinate MLPs, an input
projection, an ``nn.Embedding`` position table, an ``nn.TransformerEncoder`` of post-norm
GELU ``nn.TransformerEncoderLayer`` (batch_first) with a final LayerNorm, a Linear step
feature and the heads as ``nn.Sequential`` of Linear/ReLU. We have not seen the authors'
key names: :func:`release_layout` is **the release's layout as we understand it; adjust
the table if a checkpoint differs**. Every key of a checkpoint must be in the table
(mapped or deliberately dropped, like the critics and BatchNorm's ``num_batches_tracked``);
:func:`convert` reports unknown and missing keys by name.

Transforms: Conv3d ``[O, I, 1, 3, 3]`` → our 3×3 ``[O, I, 3, 3]`` (squeeze of the time
axis) with its BatchNorm3d folded in (f64); ``in_proj_weight``/``in_proj_bias`` are our
packed ``[q; k; v]`` in-projection as they are; ``nn.Embedding.weight`` is our position
table; everything else is copied.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import torch

from .config import NORM_EPS, TEACHER, Architecture


class ConversionError(ValueError):
    """A checkpoint that does not fit the layout (the message names the keys)."""


@dataclass(frozen=True)
class Entry:
    """One row of the layout: a release key, our tensor name (None: dropped), transform."""

    release: str
    ours: str | None
    kind: str = "copy"  # copy | conv (with its BatchNorm) | bn (folded into conv) | drop


#: Release keys that are recognised and deliberately not converted (training-only parts).
DROPPED_PATTERNS = (
    r"q1\..*", r"q2\..*", r"target_q1\..*", r"target_q2\..*",  # twin critics and targets
    r"cnn\.\d+\.num_batches_tracked",
)

#: The release's coordinate MLPs → ours (each ``net.0`` Linear, ReLU, ``net.2`` Linear).
COORD_ENCODERS = {"obs_coord_encoder": "coord_obs", "pos_encoder": "coord_pos",
                  "goal_encoder": "coord_guid", "rel_encoder": "coord_rel"}


def release_layout(n_convs: int, n_layers: int, n_dir: int = 3, n_mag: int = 3) -> list[Entry]:
    """The table: every release key we expect and our tensor it becomes."""
    t: list[Entry] = []
    for i in range(n_convs):
        c, b = 3 * i, 3 * i + 1  # Sequential(Conv3d, BatchNorm3d, ReLU) per layer
        t.append(Entry(f"cnn.{c}.weight", f"cnn.{i}.weight", "conv"))
        t.append(Entry(f"cnn.{c}.bias", f"cnn.{i}.bias", "conv"))  # optional (bias=False)
        for p in ("weight", "bias", "running_mean", "running_var"):
            t.append(Entry(f"cnn.{b}.{p}", f"cnn.{i}.bias", "bn"))
    t += [Entry(f"cnn_fc.{p}", f"cnn_proj.{p}") for p in ("weight", "bias")]
    for rel, ours in COORD_ENCODERS.items():
        for j, k in ((0, 0), (2, 1)):
            t += [Entry(f"{rel}.net.{j}.{p}", f"{ours}.l{k}.{p}") for p in ("weight", "bias")]
    t += [Entry(f"input_proj.{p}", f"obs_proj.{p}") for p in ("weight", "bias")]
    t.append(Entry("pos_embedding.weight", "pos_table"))
    for l in range(n_layers):  # noqa: E741
        r, o = f"transformer.layers.{l}", f"layers.{l}"
        t += [Entry(f"{r}.self_attn.in_proj_weight", f"{o}.attn.in_proj.weight"),
              Entry(f"{r}.self_attn.in_proj_bias", f"{o}.attn.in_proj.bias")]
        for rk, ok in (("self_attn.out_proj", "attn.out_proj"), ("linear1", "ff.l0"),
                       ("linear2", "ff.l1"), ("norm1", "norm1"), ("norm2", "norm2")):
            t += [Entry(f"{r}.{rk}.{p}", f"{o}.{ok}.{p}") for p in ("weight", "bias")]
    t += [Entry(f"transformer.norm.{p}", f"final_norm.{p}") for p in ("weight", "bias")]
    t += [Entry(f"step_encoder.{p}", f"step.{p}") for p in ("weight", "bias")]
    for rel, ours, n in (("direction_head", "dir_head", n_dir), ("magnitude_head", "mag_head", n_mag)):
        for k in range(n):  # Sequential(Linear, ReLU, Linear, ReLU, Linear[, Sigmoid])
            t += [Entry(f"{rel}.{2 * k}.{p}", f"{ours}.l{k}.{p}") for p in ("weight", "bias")]
    return t


def unwrap(checkpoint) -> dict[str, torch.Tensor]:
    """The state dict of a checkpoint: the dict itself or its ``state_dict`` /
    ``model_state_dict`` / ``model`` entry, with a DDP ``module.`` prefix removed."""
    sd = checkpoint
    for key in ("state_dict", "model_state_dict", "model"):
        if isinstance(sd, dict) and isinstance(sd.get(key), dict):
            sd = sd[key]
            break
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise ConversionError("the checkpoint holds no state dict of tensors")
    return {k.removeprefix("module."): v for k, v in sd.items()}


def _count(sd: dict, pattern: str) -> int:
    rx = re.compile(pattern)
    return len({m.group(1) for k in sd if (m := rx.fullmatch(k))})


def infer_architecture(sd: dict[str, torch.Tensor], n_heads: int = TEACHER.n_heads,
                       cnn_strides: tuple[int, ...] = TEACHER.cnn_strides) -> Architecture:
    """Sizes from the tensor shapes; the head count and the strides are not in the weights
    (defaults: the reference's 8 heads and strides 1,2,1,2,1,2)."""
    try:
        n_convs = _count(sd, r"cnn\.(\d+)\.running_mean")
        convs = [sd[f"cnn.{3 * i}.weight"] for i in range(n_convs)]
        channels = (int(convs[0].shape[1]), *(int(w.shape[0]) for w in convs))
        n_layers = _count(sd, r"transformer\.layers\.(\d+)\.linear1\.weight")
        d_model = int(sd["input_proj.weight"].shape[0])
        dirs = [sd[f"direction_head.{2 * k}.weight"] for k in range(_count(sd, r"direction_head\.(\d+)\.weight"))]
        mags = [sd[f"magnitude_head.{2 * k}.weight"] for k in range(_count(sd, r"magnitude_head\.(\d+)\.weight"))]
        coord = sd["obs_coord_encoder.net.0.weight"]
        arch = dict(
            cnn_channels=channels, cnn_strides=tuple(cnn_strides),
            cnn_feat=int(sd["cnn_fc.weight"].shape[0]), coord_freqs=int(coord.shape[1]) // 4,
            coord_hidden=int(coord.shape[0]),
            coord_out=int(sd["obs_coord_encoder.net.2.weight"].shape[0]), d_model=d_model,
            n_heads=n_heads, d_ff=int(sd["transformer.layers.0.linear1.weight"].shape[0]),
            n_layers=n_layers, max_len=int(sd["pos_embedding.weight"].shape[0]),
            step_dim=int(sd["step_encoder.weight"].shape[0]),
            dir_hidden=tuple(int(w.shape[0]) for w in dirs[:-1]),
            mag_hidden=tuple(int(w.shape[0]) for w in mags[:-1]),
        )
    except (KeyError, IndexError) as e:
        raise ConversionError(f"cannot infer the architecture: no tensor {e}") from e
    return Architecture(**arch)


@dataclass
class Conversion:
    """Our runtime tensors (BatchNorm folded, names of WEIGHTS.md), the architecture and
    what happened to every release key."""

    tensors: dict[str, torch.Tensor]
    arch: Architecture
    mapped: list[str]
    dropped: list[str]


def convert(checkpoint, n_heads: int = TEACHER.n_heads,
            cnn_strides: tuple[int, ...] = TEACHER.cnn_strides,
            bn_eps: float = NORM_EPS) -> Conversion:
    """Map a release checkpoint to our runtime tensors. Raises :class:`ConversionError`
    naming every unknown key (in the checkpoint, not in the table), every missing key (in
    the table, not in the checkpoint) and every shape that differs from ours."""
    from .model import SutureFormer, bundle_state, fold_batchnorm

    sd = unwrap(checkpoint)
    arch = infer_architecture(sd, n_heads, cnn_strides)
    table = release_layout(len(arch.cnn_strides), arch.n_layers, len(arch.dir_hidden) + 1, len(arch.mag_hidden) + 1)
    known = {e.release: e for e in table}
    dropped = sorted(k for k in sd if any(re.fullmatch(p, k) for p in DROPPED_PATTERNS))
    unknown = sorted(k for k in sd if k not in known and k not in dropped)
    optional = {e.release for e in table if e.kind == "conv" and e.release.endswith(".bias")}
    missing = sorted(k for k in known if k not in sd and k not in optional)
    if unknown or missing:
        raise ConversionError(
            "the checkpoint does not match the release layout (sutureformer_train/official.py "
            f"release_layout; adjust the table if the checkpoint differs): unknown keys {unknown}, "
            f"missing keys {missing}")
    out: dict[str, torch.Tensor] = {}
    for i in range(len(arch.cnn_strides)):
        c, b = 3 * i, 3 * i + 1
        w = sd[f"cnn.{c}.weight"].double()
        if w.ndim != 5 or tuple(w.shape[2:]) != (1, 3, 3):
            raise ConversionError(f"cnn.{c}.weight: shape {tuple(w.shape)}, expected a Conv3d "
                                  "kernel [O, I, 1, 3, 3]")
        bias = sd.get(f"cnn.{c}.bias")
        bias = torch.zeros(w.shape[0], dtype=torch.float64) if bias is None else bias.double()
        scale = sd[f"cnn.{b}.weight"].double() / torch.sqrt(sd[f"cnn.{b}.running_var"].double() + bn_eps)
        out[f"cnn.{i}.weight"] = (w[:, :, 0] * scale[:, None, None, None]).float()
        out[f"cnn.{i}.bias"] = ((bias - sd[f"cnn.{b}.running_mean"].double()) * scale
                                + sd[f"cnn.{b}.bias"].double()).float()
    for e in table:
        if e.kind == "copy":
            out[e.ours] = sd[e.release].detach().to(torch.float32).contiguous()
    ours = bundle_state(fold_batchnorm(SutureFormer(arch, 0.05, dropout=0.0)))
    bad = sorted(f"{k}: {tuple(out[k].shape)} vs ours {tuple(v.shape)}"
                 for k, v in ours.items() if k in out and out[k].shape != v.shape)
    if set(out) != set(ours) or bad:
        raise ConversionError(f"shapes differ from our architecture: {bad}; tensors without a "
                              f"source {sorted(set(ours) - set(out))}")
    mapped = sorted(k for k in sd if k not in dropped)
    return Conversion({k: out[k].contiguous() for k in ours}, arch, mapped, dropped)


def layout_markdown() -> str:
    """The table for one layer of each kind, as README.md shows it."""
    rows = ["| release key | our tensor | transform |", "|---|---|---|"]
    for e in release_layout(1, 1, 1, 1):
        rows.append(f"| `{e.release}` | `{e.ours}` | {e.kind} |")
    return "\n".join(rows)


__all__ = ["ConversionError", "Conversion", "Entry", "DROPPED_PATTERNS", "convert",
           "infer_architecture", "layout_markdown", "release_layout", "unwrap"]
