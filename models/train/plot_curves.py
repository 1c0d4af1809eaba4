"""Training curves of bundled models as PNG plots (the model card's figures).

    PY=/root/.cache/sutureformer/venv/bin/python   # pip install matplotlib (the `plots` extra)
    $PY models/train/plot_curves.py --models models --out models/curves.png

Reads `<models>/<name>/log.csv` (train.py's and distill.py's per-epoch log, copied into
each bundle folder by train-all.sh) for every bundle that has one. Row 1: validation
keyframe ADE per epoch (pixels, the model's own test-time guidance), one panel per setting.
Row 2: the training losses each objective logs (CQL runs: BC cross-entropy, magnitude MSE
x lambda_mag, critic TD error; bc-regress: rollout squared error; students: distillation
KL and magnitude MSE), normalised by their first epoch so that runs share an axis. The file is written to
a temporary name and renamed.
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LOSSES = ("bc_loss", "mag_loss", "critic_td", "regress_loss", "kl", "mag_mse")


def read(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def column(rows: list[dict], key: str) -> tuple[list[int], list[float]]:
    xs, ys = [], []
    for r in rows:
        v = r.get(key, "")
        if v not in ("", None):
            xs.append(int(float(r["epoch"])))
            ys.append(float(v))
    return xs, ys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", type=Path, default=Path("models"))
    ap.add_argument("--out", type=Path, default=Path("models/curves.png"))
    a = ap.parse_args(argv)
    runs = {p.parent.name: read(p) for p in sorted(a.models.glob("*/log.csv"))}
    if not runs:
        raise SystemExit(f"{a.models}: no */log.csv")
    settings = ("kf6", "kf3")
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), dpi=80)
    for col, setting in enumerate(settings):
        ax = axes[0][col]
        for name, rows in runs.items():
            if not name.endswith(setting):
                continue
            xs, ys = column(rows, "val_ade")
            if xs:
                ax.plot(xs, ys, label=name, marker=".")
        ax.set_title(f"{setting}: validation keyframe ADE (px)")
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax = axes[1][col]
        for name, rows in runs.items():
            if not name.endswith(setting):
                continue
            for key in LOSSES:
                xs, ys = column(rows, key)
                if xs and ys[0] != 0:
                    ax.plot(xs, [y / ys[0] for y in ys], label=f"{name} {key}", lw=1)
        ax.set_yscale("log")
        ax.set_title(f"{setting}: training losses / first epoch")
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_name(a.out.name + ".tmp.png")
    fig.savefig(tmp)
    os.replace(tmp, a.out)
    print(f"wrote {a.out} ({len(runs)} runs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
