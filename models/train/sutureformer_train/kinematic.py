"""The learned kinematic predictor (method.md §7, `kinematic`) in numpy: an independent
implementation of core's ``core/src/kinematic.rs`` for the golden bundles and parity tests.

A linear map, fitted by ridge regression elsewhere (``sutureformer baseline --method
kinematic``), from the observed path — no pixels — to the future path. This module reads
and writes core's weights file and predicts exactly as core does, in float64 with the same
operation order, so that its points (rounded to float32) are core's bits.

Features (all positions normalised, method.md §1). With ``n`` observed points, ``p`` the
last one, ``q_i`` the point ``i`` frames before it (the first observed point when
``i >= n``), ``P`` the frames to predict and ``K`` the layout's keyframe slots, in order
(:meth:`Layout.n_features` values):

- 2: ``p``;
- 2 (H-1): ``q_i - p`` for ``i = 1..H-1``, ``H`` = :data:`HISTORY` = 10;
- 2: ``(q_{H-1} - p) · P / (H-1)``;
- 6 K: per slot ``j``: ``c_j - p``, ``d_j``, ``d_j / P``, ``(c_j - p) · P / d_j`` (0 when
  ``d_j = 0``), where slot ``j`` holds the ``j``-th most recent observed keyframe ``c_j``
  (slot 0 may be ``p`` itself) ``d_j`` frames before ``p``; slots without a keyframe of
  their own repeat the oldest one, or hold the first observed point when no observed
  frame is a keyframe;
- 2: ``P``, ``n``;
- S: the scene values.

Outputs: ``A`` anchors, the displacement from ``p`` at ``(a+1) P / A`` frames after it (``x``
then ``y`` per anchor): ``y_o = bias[o] + Σ_f weight[o, f] · (x_f - mean[f]) / scale[f]``
summed in feature order. Predicted frame ``k`` (``k+1`` frames after ``p``) is the linear
interpolation of the anchors (displacement 0 at ``p``) at anchor position ``(k+1) A / P``,
segment and weight from exact integer division; non-finite displacements count as 0; the
point is rounded to float32 and clamped into ``[0, 1]²``.

Weights file: safetensors, little-endian F32 tensors ``mean [F]``, ``scale [F]`` (positive),
``weight [2A, F]``, ``bias [2A]``; ``__metadata__`` holds ``architecture`` (the layout's
JSON text, :meth:`Layout.architecture`), ``format`` = ``"sutureformer"`` and
``format_version`` = ``"1"``; other keys are kept as they are and otherwise ignored.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import st

#: The `kind` of the layout's architecture text.
KIND = "kinematic"
#: The layout format version.
VERSION = 1
#: Observed points the history features look back over (core's `extrapolate::HISTORY`).
HISTORY = 10
MAX_KEYFRAMES = 16
MAX_ANCHORS = 64
MAX_SCENE = 64
#: Features that do not depend on the layout: `p`, the history, its velocity, `P`, `n`.
FIXED_FEATURES = 2 + 2 * (HISTORY - 1) + 2 + 2
#: Features per keyframe slot.
SLOT_FEATURES = 6
#: The four tensors of a weights file.
TENSORS = ("mean", "scale", "weight", "bias")
#: `__metadata__` values of core's weights files.
FORMAT = "sutureformer"
FORMAT_VERSION = "1"


class KinematicError(ValueError):
    """An invalid layout, weights file or input."""


def _points(observed) -> np.ndarray:
    """Observed points as core's `Point`s: float32 `[n, 2]`, at least one, all finite."""
    obs = np.asarray(observed, dtype=np.float32)
    if obs.ndim != 2 or obs.shape[1] != 2:
        raise KinematicError(f"observed points must have shape [n, 2], not {obs.shape}")
    if obs.shape[0] == 0:
        raise KinematicError("at least one observed point is needed")
    if not np.isfinite(obs).all():
        raise KinematicError("observed points must be finite")
    return obs


@dataclass(frozen=True)
class Layout:
    """The shape of a predictor: keyframe slots `K`, anchors `A`, scene values `S`."""

    keyframes: int
    anchors: int
    scene: int = 0

    def __post_init__(self) -> None:
        for what, v, lo, hi in (("keyframes", self.keyframes, 1, MAX_KEYFRAMES),
                                ("anchors", self.anchors, 1, MAX_ANCHORS),
                                ("scene", self.scene, 0, MAX_SCENE)):
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise KinematicError(f"{what} must be an integer in {lo}..={hi}, not {v!r}")

    @property
    def n_features(self) -> int:
        return FIXED_FEATURES + SLOT_FEATURES * self.keyframes + self.scene

    @property
    def n_outputs(self) -> int:
        return 2 * self.anchors

    def architecture(self) -> str:
        """The JSON text of the weights' `architecture` metadata, as core writes it."""
        return (f'{{"kind":"{KIND}","version":{VERSION},"history":{HISTORY},'
                f'"keyframes":{self.keyframes},"anchors":{self.anchors},"scene":{self.scene}}}')

    @classmethod
    def from_architecture(cls, text: str) -> "Layout":
        """The layout of an `architecture` text: exactly the six keys, kind `kinematic`,
        version 1, history 10 (duplicate keys are refused)."""
        def no_duplicates(pairs):
            keys = [k for k, _ in pairs]
            if len(set(keys)) != len(keys):
                raise KinematicError(f"architecture: duplicate key in {text!r}")
            return dict(pairs)

        try:
            d = json.loads(text, object_pairs_hook=no_duplicates)
        except json.JSONDecodeError as e:
            raise KinematicError(f"architecture: {e}") from None
        want = {"kind", "version", "history", "keyframes", "anchors", "scene"}
        if not isinstance(d, dict) or set(d) != want:
            raise KinematicError(f"architecture: needs exactly the keys {sorted(want)}: {text!r}")
        if d["kind"] != KIND:
            raise KinematicError('architecture: kind is not "kinematic"')
        if d["version"] != VERSION or isinstance(d["version"], bool):
            raise KinematicError(f"architecture: unsupported kinematic version (expected {VERSION})")
        if d["history"] != HISTORY or isinstance(d["history"], bool):
            raise KinematicError(f"architecture: history differs from this reader's ({HISTORY})")
        return cls(d["keyframes"], d["anchors"], d["scene"])

    def _scene(self, scene) -> list[float]:
        values = [float(v) for v in scene]
        if len(values) != self.scene:
            raise KinematicError(f"{len(values)} scene values, the layout has {self.scene}")
        if not all(math.isfinite(v) for v in values):
            raise KinematicError("scene values must be finite")
        return values

    def features(self, observed, is_keyframe, n_pred: int, scene=()) -> np.ndarray:
        """The float64 feature vector `[F]` of an observed path (normalised float32 points in
        time order, at least one), its keyframe flags (one per point) and `n_pred >= 1`."""
        obs = _points(observed)
        flags = [bool(k) for k in is_keyframe]
        n = obs.shape[0]
        if len(flags) != n:
            raise KinematicError(f"{len(flags)} keyframe flags for {n} observed points")
        if n_pred < 1:
            raise KinematicError("at least one frame to predict is needed")
        scene = self._scene(scene)
        pts = [(float(x), float(y)) for x, y in obs]
        px, py = pts[n - 1]
        horizon = float(n_pred)

        def at(i: int) -> tuple[float, float]:
            return pts[max(n - 1 - i, 0)]

        out: list[float] = [px, py]
        for i in range(1, HISTORY):
            qx, qy = at(i)
            out += [qx - px, qy - py]
        qx, qy = at(HISTORY - 1)
        per = horizon / float(HISTORY - 1)
        out += [(qx - px) * per, (qy - py) * per]
        keys = [i for i in range(n - 1, -1, -1) if flags[i]]  # most recent first
        idx = keys[0] if keys else 0
        for j in range(self.keyframes):
            if j > 0 and j < len(keys):
                idx = keys[j]
            cx, cy = pts[idx]
            dx, dy = cx - px, cy - py
            d = float(n - 1 - idx)
            out += [dx, dy, d, d / horizon]
            out += [dx * horizon / d, dy * horizon / d] if d > 0.0 else [0.0, 0.0]
        out += [horizon, float(n)]
        out += scene
        assert len(out) == self.n_features
        return np.array(out, dtype=np.float64)

    def anchor_targets(self, last, future) -> np.ndarray:
        """The float64 training targets `[2A]` of a future path (`future[k]` lies `k+1`
        frames after `last`): the displacement from `last` at each anchor, linearly
        interpolated between frames."""
        lx, ly = (float(v) for v in np.asarray(last, np.float32))
        fut = _points(future)
        if not (math.isfinite(lx) and math.isfinite(ly)):
            raise KinematicError("the last observed point must be finite")
        p, a = fut.shape[0], self.anchors
        frames = [(lx, ly)] + [(float(x), float(y)) for x, y in fut]
        out = []
        for j in range(a):
            num = (j + 1) * p
            q, r = min(num // a, p), num % a
            x, y = frames[q]
            if r > 0 and q < p:
                hx, hy = frames[q + 1]
                w = r / a
                x += w * (hx - x)
                y += w * (hy - y)
            out += [x - lx, y - ly]
        return np.array(out, dtype=np.float64)

    def interpolate(self, last, anchors, n_pred: int) -> np.ndarray:
        """`n_pred` float32 points `[P, 2]` from `last` and the `2A` anchor displacements."""
        lx, ly = (float(v) for v in np.asarray(last, np.float32))
        if not (math.isfinite(lx) and math.isfinite(ly)):
            raise KinematicError("the last observed point must be finite")
        y = [float(v) for v in np.asarray(anchors, np.float64).reshape(-1)]
        if len(y) != self.n_outputs:
            raise KinematicError(f"{len(y)} anchor displacements, the layout has {self.n_outputs}")
        a, p = self.anchors, int(n_pred)

        def disp(s: int, axis: int) -> float:
            if s == 0:
                return 0.0
            v = y[2 * (s - 1) + axis]
            return v if math.isfinite(v) else 0.0

        out = np.zeros((max(p, 0), 2), dtype=np.float32)
        for k in range(max(p, 0)):
            num = (k + 1) * a
            s, r = min(num // p, a), num % p
            w = r / p
            for axis, base in ((0, lx), (1, ly)):
                lo = disp(s, axis)
                v = lo if r == 0 or s >= a else lo + w * (disp(s + 1, axis) - lo)
                with np.errstate(over="ignore"):
                    g = np.float32(base + v)
                out[k, axis] = min(max(g, np.float32(0.0)), np.float32(1.0))
        return out


@dataclass
class Kinematic:
    """A fitted predictor: its layout and float32 tensors (see the module documentation)."""

    layout: Layout
    mean: np.ndarray
    scale: np.ndarray
    weight: np.ndarray
    bias: np.ndarray
    #: Extra `__metadata__` entries (the CLI's `fit`, `scene_features`), kept when written.
    metadata: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        nf, no = self.layout.n_features, self.layout.n_outputs
        shapes = {"mean": (nf,), "scale": (nf,), "weight": (no, nf), "bias": (no,)}
        for name, shape in shapes.items():
            v = np.ascontiguousarray(getattr(self, name), dtype=np.float32)
            if v.shape != shape:
                raise KinematicError(f"{name}: shape {v.shape}, the layout needs {shape}")
            if not np.isfinite(v).all():
                raise KinematicError(f"{name}: non-finite value")
            setattr(self, name, v)
        if not (self.scale > 0).all():
            raise KinematicError("scale: every value must be positive")
        reserved = {"architecture", "format", "format_version"} & set(self.metadata)
        if reserved:
            raise KinematicError(f"metadata: {sorted(reserved)} are written from the layout")

    def anchors(self, observed, is_keyframe, n_pred: int, scene=()) -> np.ndarray:
        """The float64 anchor displacements `[2A]`, summed in feature order as core does."""
        x = self.layout.features(observed, is_keyframe, n_pred, scene)
        z = [(float(v) - float(m)) / float(s) for v, m, s in zip(x, self.mean, self.scale)]
        out = []
        for o in range(self.layout.n_outputs):
            acc = float(self.bias[o])
            for w, v in zip(self.weight[o], z):
                acc += float(w) * v
            out.append(acc)
        return np.array(out, dtype=np.float64)

    def predict(self, observed, is_keyframe, n_pred: int, scene=()) -> np.ndarray:
        """One float32 point per predicted frame, `[n_pred, 2]` in `[0, 1]²` (`n_pred = 0`:
        none)."""
        obs = _points(observed)
        if n_pred == 0:
            self.layout.features(obs, is_keyframe, 1, scene)  # the same checks
            return np.zeros((0, 2), np.float32)
        y = self.anchors(obs, is_keyframe, n_pred, scene)
        return self.layout.interpolate(obs[-1], y, n_pred)

    # --- the weights file -------------------------------------------------------------

    def to_bytes(self) -> bytes:
        meta = {"architecture": self.layout.architecture(), "format": FORMAT,
                "format_version": FORMAT_VERSION, **self.metadata}
        tensors = {name: getattr(self, name) for name in TENSORS}
        return st.serialize(tensors, meta)

    def write(self, path: Path) -> None:
        Path(path).write_bytes(self.to_bytes())

    @classmethod
    def from_bytes(cls, data: bytes) -> "Kinematic":
        """Reads a weights file as core does: exactly the four F32 tensors of the layout's
        shapes, covering the data section without overlap; `format`/`format_version`, when
        present, must be core's."""
        if len(data) < 8:
            raise KinematicError("truncated: no 8-byte header length")
        (n,) = struct.unpack("<Q", data[:8])
        if 8 + n > len(data):
            raise KinematicError("header length exceeds the file")
        try:
            header = json.loads(data[8:8 + n].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise KinematicError(f"malformed header: {e}") from None
        body = data[8 + n:]
        meta = dict(header.pop("__metadata__", None) or {})
        if "architecture" not in meta:
            raise KinematicError("no architecture in __metadata__")
        if meta.get("format", FORMAT) != FORMAT:
            raise KinematicError(f'metadata: format is not "{FORMAT}"')
        if meta.get("format_version", FORMAT_VERSION) != FORMAT_VERSION:
            raise KinematicError(f'metadata: unsupported format_version (expected "{FORMAT_VERSION}")')
        layout = Layout.from_architecture(meta.pop("architecture"))
        meta.pop("format", None)
        meta.pop("format_version", None)
        if set(header) != set(TENSORS):
            raise KinematicError(f"tensors {sorted(header)}, expected {list(TENSORS)}")
        nf, no = layout.n_features, layout.n_outputs
        shapes = {"mean": [nf], "scale": [nf], "weight": [no, nf], "bias": [no]}
        arrays, spans = {}, []
        for name in TENSORS:
            e = header[name]
            if e.get("dtype") != "F32":
                raise KinematicError(f"{name}: dtype is not F32")
            if e.get("shape") != shapes[name]:
                raise KinematicError(f"{name}: shape does not match the layout")
            begin, end = e["data_offsets"]
            if not 0 <= begin <= end <= len(body):
                raise KinematicError(f"{name}: data offsets outside the data section")
            if end - begin != 4 * math.prod(shapes[name]):
                raise KinematicError(f"{name}: data size does not match the shape")
            spans.append((begin, end))
            arrays[name] = np.frombuffer(body[begin:end], dtype="<f4").reshape(shapes[name])
        spans.sort()
        if any(a[1] > b[0] for a, b in zip(spans, spans[1:])):
            raise KinematicError("tensors overlap")
        if sum(e - b for b, e in spans) != len(body):
            raise KinematicError("the data section has bytes no tensor uses")
        return cls(layout, metadata=meta, **{k: arrays[k].astype(np.float32) for k in TENSORS})

    @classmethod
    def read(cls, path: Path) -> "Kinematic":
        return cls.from_bytes(Path(path).read_bytes())
