import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[3]
GOLDEN = REPO / "tests" / "golden"


@pytest.fixture(scope="session")
def golden_root() -> Path:
    return GOLDEN


import os  # noqa: E402
import subprocess  # noqa: E402


def sutureformer_binary() -> Path:
    """The CLI binary: $SUTUREFORMER_BIN, else $CARGO_TARGET_DIR/debug/sutureformer
    (CARGO_TARGET_DIR defaults to ~/.cache/sutureformer/target, as in scripts/test)."""
    env = os.environ.get("SUTUREFORMER_BIN")
    if env:
        path = Path(env)
    else:
        target = Path(os.environ.get("CARGO_TARGET_DIR", Path.home() / ".cache/sutureformer/target"))
        path = target / "debug" / "sutureformer"
    if not path.is_file():
        pytest.fail(f"the sutureformer binary is needed to build the training test data and "
                    f"{path} does not exist: run `cargo build -p sutureformer` (with the same "
                    "CARGO_TARGET_DIR) or set SUTUREFORMER_BIN", pytrace=False)
    return path


def _run(bin_: Path, args: list[str]) -> None:
    r = subprocess.run([str(bin_), *args], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.fail(f"{bin_} {' '.join(args)} failed:\n{r.stderr}", pytrace=False)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """A 3-patient synthetic dataset (one patient per split, 2 trajectories each)."""
    data = tmp_path_factory.mktemp("tiny") / "data"
    _run(sutureformer_binary(), ["synth", "--out", str(data), "--patients", "3",
                                 "--trajectories-per-patient", "2"])
    return data


def _prepare(data: Path, stride: int, splits: str) -> Path:
    out = data.parent / f"tensors-s{stride}"
    _run(sutureformer_binary(), ["prepare", "--data", str(data), "--setting", "kf6", "--out",
                                 str(out), "--split", splits, "--obs-stride", str(stride)])
    return out


@pytest.fixture(scope="session")
def tiny_tensors(tiny_dataset) -> Path:
    """`prepare` shards (kf6, window, train and val) with observed-frame stride 2."""
    return _prepare(tiny_dataset, 2, "train,val")


@pytest.fixture(scope="session")
def tiny_tensors_dense(tiny_dataset) -> Path:
    """The train split with every observed frame (stride 1)."""
    return _prepare(tiny_dataset, 1, "train")
