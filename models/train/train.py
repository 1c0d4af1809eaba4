#!/usr/bin/env python3
"""Train a SutureFormer with offline discrete CQL (method.md §8) on `prepare` shards.

    PY=/root/.cache/sutureformer/venv/bin/python
    $PY models/train/train.py --preset ours-kf6 --data TENSORS --out runs/ours-kf6
    $PY models/train/train.py --preset ours-kf6 --ablation no-cql --data TENSORS --out runs/no-cql
    $PY models/train/train.py --resume --data TENSORS --out runs/ours-kf6      # continue
    $PY models/train/train.py --preset paper --print-config                   # resolved values
    $PY -m torch.distributed.run --standalone --nproc_per_node=2 models/train/train.py ...  # DDP

TENSORS is the `--out` folder of `sutureformer prepare` (the run reads
TENSORS/<setting>-<guidance>/{train,val}). Presets are models/train/presets/*.toml,
ablations models/train/presets/ablations/*.toml; `--set key=value` overrides one value.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sutureformer_train.trainconfig import ConfigError, load_config, parse_override  # noqa: E402
from sutureformer_train.trainer import TrainError, train  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", help="preset name (models/train/presets) or a .toml path")
    ap.add_argument("--ablation", action="append", default=[], help="one-value overlay (repeatable)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override one configuration value (TOML syntax; repeatable)")
    ap.add_argument("--data", type=Path, help="prepare's output folder")
    ap.add_argument("--out", type=Path, help="run folder")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out")
    ap.add_argument("--stop-after", type=int, help="stop (with a checkpoint) after N epochs")
    ap.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    ap.add_argument("--no-export", action="store_true", help="do not write the bundle at the end")
    args = ap.parse_args(argv)
    try:
        cfg = None
        if args.preset:
            cfg = load_config(args.preset, args.ablation, dict(parse_override(s) for s in args.set))
        elif not args.resume or args.ablation or args.set:
            ap.error("--preset is required (ablations and --set apply to a preset)")
        if args.print_config:
            if cfg is None:
                ap.error("--print-config needs --preset")
            print(json.dumps(cfg.to_dict(), indent=2))
            return 0
        if args.data is None or args.out is None:
            ap.error("--data and --out are required")
        summary = train(cfg, args.data, args.out, resume=args.resume, stop_after=args.stop_after,
                        export=not args.no_export)
    except (ConfigError, TrainError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        import torch.distributed as dist

        if dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
