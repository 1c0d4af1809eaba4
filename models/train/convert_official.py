#!/usr/bin/env python3
"""Convert a checkpoint of the authors' public PyTorch release into a model bundle.

    PY=/root/.cache/sutureformer/venv/bin/python
    $PY models/train/convert_official.py --checkpoint release.pth --out models/release-kf6 \
        --setting kf6 [--guidance-mode window] [--extrapolator quadratic] [--n-heads 8] \
        [--strides 1,2,1,2,1,2]

The key layout expected is the table of sutureformer_train/official.py (`release_layout`,
documented in models/train/README.md): the release's layout as we understand it; adjust
the table if a checkpoint differs. Unknown and missing keys are reported by name. The
head count and the convolution strides are not stored in weights: give them if they are
not the reference's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

from sutureformer_train.bundle import write_bundle  # noqa: E402
from sutureformer_train.config import ModelSpec  # noqa: E402
from sutureformer_train.model import SutureFormer, load_bundle_state  # noqa: E402
from sutureformer_train.official import ConversionError, convert  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", type=Path, required=True, help="the release's .pth/.pt file")
    ap.add_argument("--out", type=Path, required=True, help="bundle folder to write")
    ap.add_argument("--setting", required=True, choices=["kf6", "kf3"])
    ap.add_argument("--guidance-mode", default="window", choices=["window", "causal"])
    ap.add_argument("--extrapolator", default="quadratic")
    ap.add_argument("--n-heads", type=int, default=8)
    ap.add_argument("--strides", default="1,2,1,2,1,2", help="convolution strides, comma-separated")
    ap.add_argument("--name", default="", help="bundle name (default: the checkpoint's stem)")
    args = ap.parse_args(argv)
    try:
        ck = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
        strides = tuple(int(s) for s in args.strides.split(","))
        conv = convert(ck, n_heads=args.n_heads, cnn_strides=strides)
        spec = ModelSpec.for_setting(conv.arch, args.setting, args.guidance_mode,
                                     extrapolator=args.extrapolator)
        model = SutureFormer(conv.arch, spec.delta_max, dropout=0.0)
        load_bundle_state(model, conv.tensors)
        training = {"generator": "models/train/convert_official.py",
                    "source": {"checkpoint": str(args.checkpoint), "mapped_keys": len(conv.mapped),
                               "dropped_keys": conv.dropped, "n_heads": args.n_heads,
                               "cnn_strides": list(strides)}}
        write_bundle(model, spec, args.out, args.name or args.checkpoint.stem, training)
    except (OSError, ValueError, ConversionError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"bundle": str(args.out), "mapped": len(conv.mapped),
                      "dropped": len(conv.dropped), "architecture": conv.arch.to_dict()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
