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
