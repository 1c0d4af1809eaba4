"""A deterministic safetensors writer.

``safetensors.torch.save_file`` serialises ``__metadata__`` from a hash map, so its key
order (and the file bytes) change between runs. This writer fixes every byte:

- header: ``__metadata__`` first (keys sorted), then the tensors, as compact JSON;
- tensors ordered by element size (largest first), then by name, laid out back to back
  in that order, so every tensor is aligned to its element size within the file;
- the header is padded with spaces to a multiple of 8 bytes (allowed by the format).

Files are read back with the regular ``safetensors`` package.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

_DTYPES = {
    np.dtype("float32"): "F32",
    np.dtype("float64"): "F64",
    np.dtype("int64"): "I64",
    np.dtype("int32"): "I32",
    np.dtype("uint8"): "U8",
}


def to_numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.ascontiguousarray(x)


def serialize(tensors: dict, metadata: dict[str, str] | None = None) -> bytes:
    arrays = {k: to_numpy(v) for k, v in tensors.items()}
    order = sorted(arrays, key=lambda k: (-arrays[k].dtype.itemsize, k))
    header: dict = {}
    if metadata:
        header["__metadata__"] = {k: str(metadata[k]) for k in sorted(metadata)}
    offset = 0
    blobs = []
    for k in order:
        a = arrays[k]
        if a.dtype not in _DTYPES:
            raise TypeError(f"{k}: unsupported dtype {a.dtype}")
        raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes(order="C")
        header[k] = {"dtype": _DTYPES[a.dtype], "shape": list(a.shape),
                     "data_offsets": [offset, offset + len(raw)]}
        offset += len(raw)
        blobs.append(raw)
    h = json.dumps(header, separators=(",", ":"), ensure_ascii=True).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + b"".join(blobs)


def write(path: Path, tensors: dict, metadata: dict[str, str] | None = None) -> None:
    Path(path).write_bytes(serialize(tensors, metadata))
