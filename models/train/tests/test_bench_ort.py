"""`bench_ort.py`, onnxruntime's side of `sutureformer bench`: it encodes exactly the frames
the native runtime keeps (core's `kept_frame`: 0, S, 2S, ... and the last observed) and
runs a golden bundle's graphs."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_ort import kept_frames  # noqa: E402

GOLDEN = Path(__file__).resolve().parents[3] / "tests" / "golden"


def run_bench(bundle: Path) -> dict:
    """`bench_ort.py --model bundle` on 16 frames, twice each; its JSON line."""
    script = Path(__file__).resolve().parents[1] / "bench_ort.py"
    out = subprocess.run(
        [sys.executable, str(script), "--model", str(bundle), "--frames", "16", "--repeats", "2"],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


def kept_by_rule(t: int, s: int) -> int:
    """core::model::kept_frame, counted."""
    return sum(1 for k in range(t) if k % s == 0 or k + 1 == t)


@pytest.mark.parametrize("t", [1, 2, 3, 4, 5, 15, 16, 17, 64])
@pytest.mark.parametrize("s", [1, 2, 3, 7])
def test_kept_frames_follow_the_runtime_rule(t, s):
    assert kept_frames(t, s) == kept_by_rule(t, s)


def test_times_a_golden_bundle():
    bundle = GOLDEN / "student-causal-s3"
    if not (bundle / "model.json").is_file():
        pytest.skip("no student-causal-s3 golden bundle")
    r = run_bench(bundle)
    assert r["frames_encoded"] == 6
    assert r["ms_per_clip"] > 0 and r["ms_per_step"] > 0


def test_times_a_bundle_with_the_horizon_in_the_state():
    """A policy that reads the step input `[k/P, (k+1)/P, P/64]` (step_inputs = 3) is fed
    three values, not one."""
    bundle = GOLDEN / "student-causal-horizon"
    if not (bundle / "model.json").is_file():
        pytest.skip("no student-causal-horizon golden bundle")
    assert json.loads((bundle / "model.json").read_text())["architecture"]["step_inputs"] == 3
    r = run_bench(bundle)
    assert r["ms_per_clip"] > 0 and r["ms_per_step"] > 0
