"""The shipped models' committed PyTorch references (tests/shipped/<bundle>/) are what
this package computes today: make_shipped_golden.py re-run on the committed inputs gives
the committed outputs (to 1e-5), for the committed weights. The Rust side
(cli/tests/shipped.rs) checks native and tract against the same outputs step by step."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.numpy import load_file

REPO = Path(__file__).resolve().parents[3]
SHIPPED = sorted(p for p in (REPO / "tests" / "shipped").iterdir() if p.is_dir())


def _script():
    spec = importlib.util.spec_from_file_location(
        "make_shipped_golden", REPO / "models" / "train" / "make_shipped_golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_there_is_a_shipped_reference():
    assert SHIPPED, "tests/shipped/ holds no bundle folder"


@pytest.mark.parametrize("golden", SHIPPED, ids=[p.name for p in SHIPPED])
def test_committed_outputs_are_recomputed(golden):
    out, sha = _script().outputs(REPO / "models" / golden.name, load_file(str(golden / "inputs.safetensors")))
    with safe_open(str(golden / "outputs.safetensors"), "np") as f:
        assert f.metadata()["weights_sha256"] == sha, "outputs were made for other weights"
    committed = load_file(str(golden / "outputs.safetensors"))
    assert set(committed) == set(out)
    for k, v in out.items():
        assert committed[k].shape == v.shape, k
        assert np.abs(committed[k] - v).max() <= 1e-5, k
