"""PyTorch recipe of SutureFormer: the network family, bundle export and golden vectors."""

from .config import (
    DELTA_MAX,
    FORMAT_VERSION,
    PRESETS,
    STUDENT,
    TEACHER,
    Architecture,
    ModelSpec,
)
from .model import SutureFormer, bundle_state, fold_batchnorm, load_bundle_state

__all__ = [
    "DELTA_MAX",
    "FORMAT_VERSION",
    "PRESETS",
    "STUDENT",
    "TEACHER",
    "Architecture",
    "ModelSpec",
    "SutureFormer",
    "bundle_state",
    "fold_batchnorm",
    "load_bundle_state",
]
