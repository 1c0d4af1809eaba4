"""Trainer speed: observed frames per second of full training steps (method.md §8.2 update
order, augmentations, packing) for a preset on a prepared split.

    PY=/root/.cache/sutureformer/venv/bin/python
    $B prepare --data data --setting kf6 --out tensors-s1 --split val     # stride 1
    $PY models/train/bench_train.py --preset reference-kf6 --data tensors-s1 --split val \\
        --threads 2 --steps 20                                            # fp32
    $PY models/train/bench_train.py ... --bf16                            # CPU autocast

A step is one batch (`batch_size` trajectories, the preset's 8 for reference-kf6) from
the epoch's bucketed order, timed with its assembly (shard reads, augmentations); the
first `--warmup` steps are not timed. "Observed frames"
are the frames the CNN encodes (after the observation stride and temporal dropout), the
unit the public release's speed is quoted in. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sutureformer_train.batches import buckets_batches, make_batch, open_split, prepare_split  # noqa: E402
from sutureformer_train.trainconfig import load_config, parse_override  # noqa: E402
from sutureformer_train.trainer import Learner  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="reference-kf6")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--data", type=Path, required=True, help="prepare's output folder")
    ap.add_argument("--split", default="train")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--bf16", action="store_true", help="torch.autocast(cpu, bfloat16)")
    a = ap.parse_args(argv)
    overrides = dict(parse_override(s) for s in a.set)
    overrides.setdefault("device", "cpu")
    overrides["threads"] = a.threads
    cfg = load_config(a.preset, [], overrides)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(a.threads)
    data = prepare_split(open_split(a.data, cfg, a.split), cfg)
    learner = Learner(cfg, torch.device("cpu"))
    rng = np.random.default_rng(cfg.seed)
    lengths = np.array([t.n_obs + t.n_pred for t in data.data.trajectories])
    batches = buckets_batches(lengths, cfg.buckets, cfg.batch_size, rng)
    need = a.warmup + a.steps
    batches = (batches * (need // max(1, len(batches)) + 1))[:need]
    guidance = "oracle" if cfg.guidance_kind == "oracle" else cfg.matched_extrapolator
    frames = transitions = 0
    seconds = 0.0
    for i, rows in enumerate(batches):
        t0 = time.perf_counter()  # batch assembly (shard reads, augmentations) included
        batch = make_batch(data, rows, cfg, rng, 0.0, guidance)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=a.bf16):
            learner.step(batch, rng)
        dt = time.perf_counter() - t0
        if i >= a.warmup:
            seconds += dt
            frames += int(batch.frames.shape[0])
            transitions += int(batch.row.shape[0])
    print(json.dumps({
        "preset": cfg.preset, "threads": a.threads, "batch_size": cfg.batch_size,
        "precision": "bf16-autocast" if a.bf16 else "fp32", "obs_stride": cfg.obs_stride,
        "steps": a.steps, "seconds": round(seconds, 3),
        "observed_frames": frames, "observed_frames_per_second": round(frames / seconds, 2),
        "transitions_per_second": round(transitions / seconds, 1),
        "torch": torch.__version__,
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
