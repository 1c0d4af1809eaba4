#!/usr/bin/env python3
"""Distil a frozen teacher into a streaming (causal) student (method.md §9).

    PY=/root/.cache/sutureformer/venv/bin/python
    $PY models/train/distill.py --preset student-kf6 --data TENSORS --out runs/student-kf6
    $PY models/train/distill.py --preset student-kf6 --teacher runs/teacher/bundle ...
    $PY models/train/distill.py --resume --data TENSORS --out runs/student-kf6   # continue
    $PY models/train/distill.py --preset student-kf6 --print-config            # + budget

TENSORS is the `--out` folder of `sutureformer prepare`, run once with the teacher's
guidance mode and stride and once with the student's (`--guidance causal --obs-stride 3`):
the run reads TENSORS/<setting>-<mode>/{train,val} for both. Presets are
models/train/presets/distill/*.toml; `--set key=value` overrides a distillation value,
`--student-set key=value` a value of the student's trainer configuration.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sutureformer_train.distill import (  # noqa: E402
    DistillError, check_budget, distill, load_distill_config)
from sutureformer_train.trainconfig import ConfigError, parse_override  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", help="distillation preset (presets/distill) or a .toml path")
    ap.add_argument("--teacher", help="teacher bundle folder or checkpoint.pt (replaces the preset's)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a distillation value (TOML syntax; repeatable)")
    ap.add_argument("--student-set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a value of the student's configuration (repeatable)")
    ap.add_argument("--data", type=Path, help="prepare's output folder")
    ap.add_argument("--out", type=Path, help="run folder")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out")
    ap.add_argument("--stop-after", type=int, help="stop (with a checkpoint) after N epochs")
    ap.add_argument("--print-config", action="store_true",
                    help="print the resolved configuration and the student's budget figures")
    ap.add_argument("--no-export", action="store_true", help="do not write the bundle at the end")
    args = ap.parse_args(argv)
    try:
        cfg = None
        if args.preset:
            cfg = load_distill_config(args.preset, dict(parse_override(s) for s in args.set),
                                      dict(parse_override(s) for s in args.student_set))
        elif not args.resume or args.set or args.student_set:
            ap.error("--preset is required (--set and --student-set apply to a preset)")
        if args.print_config:
            if cfg is None:
                ap.error("--print-config needs --preset")
            print(json.dumps({"config": cfg.to_dict(), "budget": check_budget(cfg)}, indent=2))
            return 0
        if args.data is None or args.out is None:
            ap.error("--data and --out are required")
        summary = distill(cfg, args.data, args.out, resume=args.resume, stop_after=args.stop_after,
                          export=not args.no_export, teacher_path=args.teacher)
    except (ConfigError, DistillError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
