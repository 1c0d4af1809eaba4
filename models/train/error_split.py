#!/usr/bin/env python3
"""Along-track / cross-track split of a bundle's keyframe errors (the model card's table).

    ~/.cache/sutureformer/venv/bin/python models/train/error_split.py \
        --bundle models/teacher-kf6 --data TENSORS --split test [--guidance kinematic]

For every predicted keyframe of every trajectory of the split's shards, the error vector
``e = prediction − truth`` (pixels) is split along the true path's local direction ``t``
(the unit tangent of the true path at that frame: central difference of the neighbouring
true points, one-sided at the ends) into ``along = e·t`` (positive: ahead of the tip,
negative: behind it) and ``cross = |e − along t|``. Reported: the mean of ``|along|``, of
``along`` (its sign says whether the model runs ahead or lags) and of ``cross``, and the
same for the bundle's guidance path itself (the kinematic predictor's, when the bundle is
kinematic-guided). ``by_keyframe`` repeats the mean distance and the mean along-track
error for the j-th predicted keyframe of every trajectory (j = 0 the first): where along
the horizon the model beats its guidance and where it does not. The rollout is the
trainer's validation rollout (method.md §6), which equals the Rust runtimes' to 1e-6 px
(models/README.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sutureformer_train.batches import encode, make_batch, prepare_split  # noqa: E402
from sutureformer_train.bundle import verify_manifest  # noqa: E402
from sutureformer_train.config import Architecture  # noqa: E402
from sutureformer_train.model import SutureFormer, load_bundle_state  # noqa: E402
from sutureformer_train.shards import SplitData  # noqa: E402
from sutureformer_train.trainconfig import config_from_dict  # noqa: E402
from sutureformer_train.validation import rollout_ragged  # noqa: E402


def tangents(gt: np.ndarray) -> np.ndarray:
    """Unit tangents of a polyline [n,2] (central differences, one-sided at the ends)."""
    if len(gt) < 2:
        return np.zeros_like(gt)
    d = np.empty_like(gt)
    d[1:-1] = gt[2:] - gt[:-2]
    d[0], d[-1] = gt[1] - gt[0], gt[-1] - gt[-2]
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.where(n > 0, d / np.maximum(n, 1e-12), 0.0)


def split_errors(pred: np.ndarray, gt: np.ndarray, is_kf: np.ndarray) -> np.ndarray:
    """[k,2] rows (along, cross) at the keyframes."""
    t = tangents(gt)
    e = pred - gt
    along = (e * t).sum(-1)
    cross = np.linalg.norm(e - along[:, None] * t, axis=-1)
    sel = np.asarray(is_kf, bool)
    return np.stack([along[sel], cross[sel]], -1)


def by_keyframe(rows: list[np.ndarray]) -> list[dict]:
    """Per keyframe position j (the j-th predicted keyframe of each trajectory): the
    trajectories that have one, their mean distance and mean along-track error."""
    out = []
    for j in range(max((len(r) for r in rows), default=0)):
        a = np.stack([r[j] for r in rows if len(r) > j])
        out.append({"keyframe": j, "trajectories": len(a),
                    "mean_distance": float(np.hypot(a[:, 0], a[:, 1]).mean()),
                    "mean_along": float(a[:, 0].mean())})
    return out


def summary(rows: list[np.ndarray]) -> dict:
    a = np.concatenate(rows) if rows else np.zeros((0, 2))
    return {"keyframes": len(a), "mean_abs_along": float(np.abs(a[:, 0]).mean()),
            "mean_along": float(a[:, 0].mean()), "mean_cross": float(a[:, 1].mean()),
            "mean_distance": float(np.hypot(a[:, 0], a[:, 1]).mean())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bundle", type=Path, required=True)
    ap.add_argument("--data", type=Path, required=True, help="prepare's output folder")
    ap.add_argument("--split", default="test")
    args = ap.parse_args()
    torch.set_num_threads(1)
    man = verify_manifest(args.bundle)
    arch = Architecture.from_dict(man["architecture"])
    model = SutureFormer(arch, float(man["delta_max"]), dropout=0.0)
    load_bundle_state(model, {k: torch.from_numpy(v) for k, v in
                              load_file(str(args.bundle / "weights.safetensors")).items()})
    model.eval()
    cfg = config_from_dict(man["training"]["config"])
    data = SplitData(args.data / f"{man['setting']}-{man['guidance_mode']}" / args.split)
    p = prepare_split(data, cfg)
    guide = man["extrapolator"]
    model_rows, guide_rows = [], []
    with torch.no_grad():
        for start in range(0, len(data), 16):
            rows = np.arange(start, min(len(data), start + 16))
            batch = make_batch(p, rows, cfg, None, 0.0, guide)
            z = encode(model, batch)
            n_pred = torch.tensor([data.trajectories[i].n_pred for i in rows])
            g = torch.zeros(len(rows), int(n_pred.max()), 2)
            p0 = torch.zeros(len(rows), 2)
            for b, i in enumerate(rows):
                g[b, : n_pred[b]] = torch.from_numpy(np.array(data.guidance(int(i), guide)))
                p0[b] = torch.from_numpy(np.array(data.obs(int(i), "obs_coords")[-1]))
            pos = rollout_ragged(model.policy, z, p0, g, n_pred).numpy()
            for b, i in enumerate(rows):
                n = int(n_pred[b])
                scale = data.frame_scale(int(i))
                gt = np.asarray(data.pred(int(i), "pred_coords"), np.float64) * scale
                kf = np.asarray(data.pred(int(i), "pred_is_kf"))
                model_rows.append(split_errors(pos[b, :n].astype(np.float64) * scale, gt, kf))
                guide_rows.append(split_errors(g[b, :n].numpy().astype(np.float64) * scale, gt, kf))
    print(json.dumps({"bundle": str(args.bundle), "split": args.split, "guidance": guide,
                      "model": summary(model_rows), "guidance_path": summary(guide_rows),
                      "by_keyframe": {"model": by_keyframe(model_rows),
                                      "guidance_path": by_keyframe(guide_rows)}}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
