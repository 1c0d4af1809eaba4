#!/usr/bin/env python3
"""Write the golden bundles under tests/golden/ (see tests/golden/README.md).

    /root/.cache/sutureformer/venv/bin/python models/train/make_golden.py           # regenerate
    /root/.cache/sutureformer/venv/bin/python models/train/make_golden.py --check   # compare bytes

Each run also checks the exported ONNX graphs against PyTorch with onnxruntime (and tract
when its Python package is installed) and fails above 1e-4 relative error.
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sutureformer_train.golden import GOLDEN, folder_sizes, write_golden  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
TOLERANCE = 1e-4


def generate(out_root: Path) -> list[str]:
    failures = []
    for folder in GOLDEN:
        result = write_golden(out_root, folder)
        for backend, outs in result.items():
            line = " ".join(
                f"{k}: abs {v['max_abs']:.2e} rel {v['max_rel']:.2e}" for k, v in outs.items()
            )
            print(f"{folder:22} {backend:11} {line}")
            failures += [f"{folder} {backend} {k}" for k, v in outs.items()
                         if v["max_rel"] > TOLERANCE]
    return failures


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=REPO / "tests" / "golden")
    ap.add_argument("--check", action="store_true",
                    help="regenerate into a temporary folder and compare bytes with --out")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if not args.check:
        failures = generate(args.out)
        for name, size in folder_sizes(args.out).items():
            print(f"{name}: {size / 1e6:.2f} MB")
        if failures:
            print("parity above tolerance:", *failures, sep="\n  ")
        return 1 if failures else 0
    with tempfile.TemporaryDirectory() as tmp:
        failures = generate(Path(tmp))
        for folder in sorted(p for p in Path(tmp).iterdir() if p.is_dir()):
            for f in sorted(folder.iterdir()):
                ref = args.out / folder.name / f.name
                if not ref.exists() or not filecmp.cmp(f, ref, shallow=False):
                    failures.append(f"{folder.name}/{f.name} differs from {ref}")
    print("\n".join(failures) if failures else "golden files reproduce byte for byte")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
