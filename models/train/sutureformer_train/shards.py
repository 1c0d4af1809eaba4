"""Memory-mapped reader of `sutureformer prepare` shards (data-format.md §4).

A split folder (``<out>/<setting>-<guidance>/<split>/``) holds ``index.json`` and
``shard-NNNNN.safetensors`` files. Every tensor is mapped read-only with ``numpy.memmap``
straight from the safetensors byte layout (8-byte header length, JSON header, data), so
the crops are paged in only when a batch touches them. Nothing geometric is computed
here: crops, guidance, expert actions, rewards and extrapolations all come from core.

Optional tensors: ``obs_frame_index`` (i64 ``[F]``, position-embedding row of each kept
observed frame; absent in shards written without ``--obs-stride``, meaning
``0..n_obs-1``) and ``guidance_<name>`` (the ``matched`` training guidance of each
extrapolator; when absent, the default extrapolator's ``test_guidance`` stands in for the
extrapolator the metadata names). ``guidance_kinematic`` (``prepare --kinematic``) is the
fitted kinematic predictor's path, out-of-fold for train rows; its shards' metadata then
hold a ``kinematic`` record (the fit: weights file, its SHA-256, folds, λ values) and the
full-train weights file ``kinematic.safetensors`` lies beside ``index.json``
(:data:`KINEMATIC_FILE`, what a kinematic-guided bundle carries).
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: safetensors dtype names → numpy dtypes (little-endian).
DTYPES = {"U8": np.dtype("u1"), "F32": np.dtype("<f4"), "I64": np.dtype("<i8")}

#: Required tensors: name → (dtype, trailing shape after the row count, row table).
REQUIRED = {
    "obs_crops": ("U8", None, "obs"),
    "obs_coords": ("F32", (2,), "obs"),
    "obs_offsets": ("I64", (), None),
    "pred_coords": ("F32", (2,), "pred"),
    "pred_conf": ("F32", (), "pred"),
    "pred_is_kf": ("U8", (), "pred"),
    "pred_offsets": ("I64", (), None),
    "expert_action": ("U8", (), "pred"),
    "expert_mag": ("F32", (), "pred"),
    "reward": ("F32", (), "pred"),
    "done": ("U8", (), "pred"),
    "test_guidance": ("F32", (2,), "pred"),
}
OPTIONAL = {"obs_frame_index": ("I64", (), "obs")}
#: Extrapolator names of method.md §7 as they appear in ``guidance_<name>`` tensors.
GUIDANCE_TENSOR_NAMES = ("hold", "constant_velocity", "quadratic", "circle", "kinematic")
#: The full-train kinematic weights beside a split's index.json (and in a bundle).
KINEMATIC_FILE = "kinematic.safetensors"
META_KEY = "sutureformer"


class ShardError(ValueError):
    """A shard or index that does not follow data-format.md §4 (message names the file)."""


def guidance_tensor(extrapolator: str) -> str:
    """``constant-velocity`` → ``guidance_constant_velocity``."""
    return "guidance_" + extrapolator.replace("-", "_")


def map_safetensors(path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Every tensor of a safetensors file as a read-only memmap, plus ``__metadata__``."""
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
            if len(head) != 8:
                raise ShardError(f"{path}: shorter than a safetensors header")
            (n,) = struct.unpack("<Q", head)
            if n > min(size - 8, 100_000_000):
                raise ShardError(f"{path}: header length {n} exceeds the file")
            header = json.loads(f.read(n))
    except OSError as e:
        raise ShardError(f"{path}: {e}") from e
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ShardError(f"{path}: header is not JSON ({e})") from e
    if not isinstance(header, dict):
        raise ShardError(f"{path}: header is not a JSON object")
    meta = header.pop("__metadata__", None) or {}
    base = 8 + n
    out = {}
    for name, info in header.items():
        try:
            dtype = DTYPES[info["dtype"]]
            shape = tuple(int(s) for s in info["shape"])
            start, end = (int(o) for o in info["data_offsets"])
        except (KeyError, TypeError, ValueError) as e:
            raise ShardError(f"{path}: tensor {name}: unsupported or malformed entry ({e})") from e
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        if end - start != count * dtype.itemsize or start < 0 or base + end > size:
            raise ShardError(f"{path}: tensor {name}: data offsets {start}..{end} do not fit "
                             f"shape {list(shape)} {info['dtype']} in a {size}-byte file")
        if count == 0:
            out[name] = np.zeros(shape, dtype)
        else:
            out[name] = np.memmap(path, dtype=dtype, mode="r", offset=base + start, shape=shape)
    return out, meta


@dataclass
class Shard:
    """One mapped shard: its tensors, parsed metadata and offset tables."""

    path: Path
    tensors: dict[str, np.ndarray]
    meta: dict
    obs_offsets: np.ndarray
    pred_offsets: np.ndarray

    @property
    def rows(self) -> int:
        return len(self.obs_offsets) - 1


def load_shard(path: Path) -> Shard:
    """Map and validate one shard (dtypes, shapes, offset tables, metadata)."""
    tensors, raw_meta = map_safetensors(path)
    try:
        meta = json.loads(raw_meta[META_KEY])
    except (KeyError, json.JSONDecodeError, TypeError) as e:
        raise ShardError(f"{path}: __metadata__ lacks a JSON '{META_KEY}' entry ({e})") from e
    for key in ("setting", "guidance", "crop", "frame_width", "frame_height", "trajectories"):
        if key not in meta:
            raise ShardError(f"{path}: metadata lacks '{key}'")
    for name in REQUIRED:
        if name not in tensors:
            raise ShardError(f"{path}: missing tensor {name}")
    obs_off = np.asarray(tensors["obs_offsets"], np.int64)
    pred_off = np.asarray(tensors["pred_offsets"], np.int64)
    n = len(meta["trajectories"])
    counts = {"obs": int(tensors["obs_coords"].shape[0]), "pred": int(tensors["pred_coords"].shape[0])}
    for name, off in (("obs_offsets", obs_off), ("pred_offsets", pred_off)):
        table = "obs" if name.startswith("obs") else "pred"
        if off.shape != (n + 1,) or off[0] != 0 or off[-1] != counts[table] or np.any(np.diff(off) < 1):
            raise ShardError(f"{path}: {name} must rise strictly from 0 to {counts[table]} over "
                             f"{n} rows (every trajectory has observed and predicted frames)")
    crop = int(meta["crop"])
    specs = dict(REQUIRED)
    specs.update(OPTIONAL)
    specs.update({guidance_tensor(g): ("F32", (2,), "pred") for g in GUIDANCE_TENSOR_NAMES})
    for name, arr in tensors.items():
        if name not in specs:
            continue
        dtype, tail, table = specs[name]
        if arr.dtype != DTYPES[dtype]:
            raise ShardError(f"{path}: tensor {name} is {arr.dtype}, expected {dtype}")
        if name == "obs_crops":
            tail = (4, crop, crop)
        if table is not None and arr.shape != (counts[table], *tail):
            raise ShardError(f"{path}: tensor {name} has shape {list(arr.shape)}, expected "
                             f"{[counts[table], *tail]}")
    for name in ("obs_coords", "pred_coords", "test_guidance", "expert_mag", "reward"):
        if not np.isfinite(tensors[name]).all():
            raise ShardError(f"{path}: tensor {name} has non-finite values")
    if (np.asarray(tensors["expert_action"]) >= 9).any():
        raise ShardError(f"{path}: expert_action outside 0..8")
    if "obs_frame_index" in tensors:
        fi = np.asarray(tensors["obs_frame_index"])
        for i in range(n):
            rows = fi[obs_off[i]:obs_off[i + 1]]
            if rows[0] < 0 or np.any(np.diff(rows) < 1):
                raise ShardError(f"{path}: obs_frame_index of row {i} ({meta['trajectories'][i]}) "
                                 "must start at >= 0 and increase")
    return Shard(Path(path), tensors, meta, obs_off, pred_off)


@dataclass(frozen=True)
class Trajectory:
    """Where one trajectory's rows live."""

    shard: int
    row: int
    id: str
    obs: tuple[int, int]
    pred: tuple[int, int]

    @property
    def n_obs(self) -> int:
        return self.obs[1] - self.obs[0]

    @property
    def n_pred(self) -> int:
        return self.pred[1] - self.pred[0]


class SplitData:
    """All shards of one split folder, as one list of trajectories."""

    def __init__(self, folder: Path) -> None:
        folder = Path(folder)
        index_path = folder / "index.json"
        try:
            index = json.loads(index_path.read_text())
            names = list(index["shards"])
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            raise ShardError(f"{index_path}: cannot read the shard list ({e})") from e
        if not names:
            raise ShardError(f"{index_path}: no shards (an empty split cannot be trained on)")
        self.folder = folder
        self.index = index
        self.shards = [load_shard(folder / name) for name in names]
        first = self.shards[0].meta
        for s in self.shards[1:]:
            for key in ("setting", "guidance", "crop", "dataset", "extrapolator", "kinematic"):
                if s.meta.get(key) != first.get(key):
                    raise ShardError(f"{s.path}: metadata '{key}' = {s.meta.get(key)!r} differs "
                                     f"from {self.shards[0].path} ({first.get(key)!r})")
            if self.obs_stride_of(s) != self.obs_stride_of(self.shards[0]):
                raise ShardError(f"{s.path}: obs_stride differs from {self.shards[0].path}")
        self.meta = first
        self.trajectories: list[Trajectory] = []
        for k, s in enumerate(self.shards):
            for i, tid in enumerate(s.meta["trajectories"]):
                self.trajectories.append(Trajectory(
                    k, i, str(tid),
                    (int(s.obs_offsets[i]), int(s.obs_offsets[i + 1])),
                    (int(s.pred_offsets[i]), int(s.pred_offsets[i + 1])),
                ))

    @staticmethod
    def obs_stride_of(shard: Shard) -> int:
        return int(shard.meta.get("obs_stride", 1))

    @property
    def obs_stride(self) -> int:
        return self.obs_stride_of(self.shards[0])

    @property
    def setting(self) -> str:
        return str(self.meta["setting"])

    @property
    def guidance_mode(self) -> str:
        return str(self.meta["guidance"])

    @property
    def crop(self) -> int:
        return int(self.meta["crop"])

    def __len__(self) -> int:
        return len(self.trajectories)

    def frame_scale(self, i: int) -> np.ndarray:
        """(W-1, H-1) of trajectory i's clip: normalised → pixels (method.md §1)."""
        m = self.shards[self.trajectories[i].shard].meta
        return np.array([int(m["frame_width"]) - 1, int(m["frame_height"]) - 1], np.float64)

    def obs(self, i: int, name: str) -> np.ndarray:
        t = self.trajectories[i]
        return self.shards[t.shard].tensors[name][t.obs[0]:t.obs[1]]

    def pred(self, i: int, name: str) -> np.ndarray:
        t = self.trajectories[i]
        return self.shards[t.shard].tensors[name][t.pred[0]:t.pred[1]]

    def frame_index(self, i: int) -> np.ndarray:
        """Position-embedding rows of trajectory i's kept observed frames."""
        t = self.trajectories[i]
        tensors = self.shards[t.shard].tensors
        if "obs_frame_index" in tensors:
            return np.array(tensors["obs_frame_index"][t.obs[0]:t.obs[1]])
        return np.arange(t.n_obs, dtype=np.int64)

    def has_guidance(self, extrapolator: str) -> bool:
        name = guidance_tensor(extrapolator)
        if all(name in s.tensors for s in self.shards):
            return True
        return extrapolator == self.meta.get("extrapolator")

    def guidance(self, i: int, extrapolator: str) -> np.ndarray:
        """The extrapolator's guidance g_0..g_{P-1} of trajectory i ([n_pred, 2])."""
        t = self.trajectories[i]
        tensors = self.shards[t.shard].tensors
        name = guidance_tensor(extrapolator)
        if name in tensors:
            return np.asarray(tensors[name][t.pred[0]:t.pred[1]])
        if extrapolator == self.meta.get("extrapolator"):
            return np.asarray(tensors["test_guidance"][t.pred[0]:t.pred[1]])
        raise ShardError(f"{self.shards[t.shard].path}: no {name} tensor (and test_guidance is "
                         f"{self.meta.get('extrapolator')!r}); re-run prepare with a version "
                         "that writes guidance_<name> (data-format.md §4)")

    @property
    def kinematic_record(self) -> dict | None:
        """The shards' ``kinematic`` metadata record (how ``guidance_kinematic`` was made),
        or None when the shards carry no kinematic guidance."""
        rec = self.meta.get("kinematic")
        return rec if isinstance(rec, dict) else None

    def kinematic_weights(self) -> Path:
        """The split's ``kinematic.safetensors`` (the full-train fit); checked against the
        SHA-256 the shards' kinematic record names, when it names one."""
        path = self.folder / KINEMATIC_FILE
        if not path.is_file():
            raise ShardError(f"{path}: missing (kinematic guidance needs the fitted weights "
                             "beside the shards: sutureformer prepare --kinematic)")
        want = (self.kinematic_record or {}).get("weights_sha256")
        if want is not None:
            got = hashlib.sha256(path.read_bytes()).hexdigest()
            if got != want:
                raise ShardError(f"{path}: SHA-256 {got} differs from the shards' kinematic "
                                 f"record ({want})")
        return path

    def summary(self) -> dict:
        out = {
            "folder": str(self.folder),
            "dataset": self.meta.get("dataset"),
            "setting": self.setting,
            "guidance": self.guidance_mode,
            "crop": self.crop,
            "obs_stride": self.obs_stride,
            "trajectories": len(self),
            "observed_frames": sum(t.n_obs for t in self.trajectories),
            "predicted_frames": sum(t.n_pred for t in self.trajectories),
            "shards": len(self.shards),
        }
        if self.kinematic_record is not None:  # absent otherwise: summaries stay as they were
            out["kinematic"] = self.kinematic_record
        return out
