#!/usr/bin/env python3
"""Export a seeded random-weight bundle of a preset (for benchmarks and smoke tests).

    /root/.cache/sutureformer/venv/bin/python models/train/export_random.py \
        --preset student --mode causal --setting kf6 --out /tmp/bundles/student-causal

The weights are PyTorch's default initialisation under the seed; the bundle is complete
(model.json with hashes, weights.safetensors, encoder.onnx, policy.onnx) but untrained.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sutureformer_train.bundle import write_bundle  # noqa: E402
from sutureformer_train.config import PRESETS, ModelSpec  # noqa: E402
from sutureformer_train.model import SutureFormer  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=sorted(PRESETS), required=True)
    ap.add_argument("--mode", choices=("window", "causal"), default="causal")
    ap.add_argument("--setting", choices=("kf6", "kf3"), default="kf6")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    spec = ModelSpec.for_setting(PRESETS[args.preset], args.setting, args.mode)
    model = SutureFormer(spec.arch, spec.delta_max).eval()
    training = {"preset": f"random-init {args.preset}", "data": f"none: seeded random weights, seed {args.seed}",
                "generator": "models/train/export_random.py"}
    write_bundle(model, spec, args.out, f"random-{args.preset}-{args.mode}", training, {})
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
