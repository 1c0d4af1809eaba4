"""onnxruntime's side of `sutureformer bench`: times a bundle's `encoder.onnx` and
`policy.onnx` with onnxruntime on one thread, on the frames the native runtime encodes —
the kept frames of a strided bundle (frames 0, S, 2S, ... and the last of T, as
`core::model::kept_frame` keeps them), all valid — and prints one JSON object.

    ~/.cache/sutureformer/venv/bin/python models/train/bench_ort.py --model models/student-kf6 --frames 16

`sutureformer bench` runs this itself when the venv exists (see `--ort-python`). Medians
of `--repeats` runs after 0.2 s of warm-up, like the native figures.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort


def kept_frames(t: int, stride: int) -> int:
    """Frames a stride-`stride` bundle encodes of `t`: 0, S, 2S, ... and the last."""
    kept = len(range(0, t, stride))
    return kept + (0 if (t - 1) % stride == 0 else 1)


def median_ms(repeats: int, f) -> float:
    start = time.perf_counter()
    while time.perf_counter() - start < 0.2:
        f()
    times = []
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        f()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def session(path: Path) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def step_ratio(pol: ort.InferenceSession) -> np.ndarray:
    """The step input of `bench`'s timed step (step 1 of 2) at the width `policy.onnx`
    reads: 1 `[k/P]`, or 3 `[k/P, (k+1)/P, P/64]` for a bundle with the horizon in the
    state (`architecture.step_inputs`, `sutureformer_train.model.step_input`)."""
    shape = next(i.shape for i in pol.get_inputs() if i.name == "step_ratio")
    width = shape[-1] if isinstance(shape[-1], int) else 1
    k, p = 1.0, 2.0
    values = {1: [k / p], 3: [k / p, (k + 1.0) / p, p / 64.0]}
    if width not in values:
        raise SystemExit(f"policy.onnx: step_ratio of width {width}, not 1 or 3")
    return np.array([values[width]], dtype=np.float32)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, required=True, help="bundle folder")
    ap.add_argument("--frames", type=int, default=16, help="observed frames T of a clip")
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args(argv)
    manifest = json.loads((args.model / "model.json").read_text())
    crop = int(manifest["crop_size"])
    stride = int(manifest.get("obs_stride", 1))
    d_model = int(manifest["architecture"]["d_model"])
    n = kept_frames(max(args.frames, 1), stride)
    rng = np.random.default_rng(20261221)
    images = rng.random((1, n, 4, crop, crop), dtype=np.float32)
    coords = np.stack([0.3 + 0.002 * np.arange(n), 0.4 + 0.001 * np.arange(n)], axis=-1)
    coords = coords.astype(np.float32)[None]
    mask = np.ones((1, n), dtype=np.float32)
    enc = session(args.model / "encoder.onnx")
    feed = {"images": images, "coords": coords, "mask": mask}  # the ONNX contract's names
    clip = median_ms(args.repeats, lambda: enc.run(None, feed))
    pol = session(args.model / "policy.onnx")
    z = enc.run(None, feed)[0].astype(np.float32).reshape(1, d_model)
    pfeed = {
        "z_ctx": z,
        "pos": np.array([[0.4, 0.5]], dtype=np.float32),
        "goal": np.array([[0.45, 0.52]], dtype=np.float32),
        "step_ratio": step_ratio(pol),
    }
    step = median_ms(args.repeats, lambda: pol.run(None, pfeed))
    print(
        json.dumps(
            {
                "onnxruntime": ort.__version__,
                "frames_encoded": n,
                "ms_per_clip": clip,
                "ms_per_step": step,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
