"""Evaluation metrics of method.md §10 for validation: ADE, FDE and discrete Fréchet
distance in pixels of each clip's own frame size, keyframe or dense protocol."""

from __future__ import annotations

import math

import numpy as np


def discrete_frechet(a: np.ndarray, b: np.ndarray) -> float:
    """Discrete Fréchet distance (Eiter–Mannila coupling) between polylines [n,2], [m,2]."""
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        raise ValueError("empty polyline")
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    ca = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            if i == 0 and j == 0:
                prev = 0.0
            elif i == 0:
                prev = ca[0, j - 1]
            elif j == 0:
                prev = ca[i - 1, 0]
            else:
                prev = min(ca[i - 1, j], ca[i - 1, j - 1], ca[i, j - 1])
            ca[i, j] = max(prev, d[i, j])
    return float(ca[n - 1, m - 1])


def trajectory_scores(pred_px: np.ndarray, gt_px: np.ndarray, is_kf: np.ndarray,
                      protocol: str = "keyframe") -> dict | None:
    """ADE/FDE/FD of one trajectory over its scored frames (keyframes, or all frames for
    ``dense``); FD only with >= 2 scored points. None when no frame is scored."""
    if protocol not in ("keyframe", "dense"):
        raise ValueError(f"protocol must be keyframe or dense, not {protocol!r}")
    sel = np.asarray(is_kf, bool) if protocol == "keyframe" else np.ones(len(gt_px), bool)
    p, g = np.asarray(pred_px, np.float64)[sel], np.asarray(gt_px, np.float64)[sel]
    if len(g) == 0:
        return None
    dist = np.linalg.norm(p - g, axis=-1)
    return {"ade": float(dist.mean()), "fde": float(dist[-1]),
            "fd": discrete_frechet(p, g) if len(g) >= 2 else None}


def mean_scores(scores: list[dict | None]) -> dict:
    """Unweighted means over trajectories; FD over those that have it (as the release)."""
    kept = [s for s in scores if s is not None]
    fds = [s["fd"] for s in kept if s["fd"] is not None]
    nan = math.nan
    return {
        "ade": float(np.mean([s["ade"] for s in kept])) if kept else nan,
        "fde": float(np.mean([s["fde"] for s in kept])) if kept else nan,
        "fd": float(np.mean(fds)) if fds else nan,
        "n": len(kept),
        "skipped": len(scores) - len(kept),
    }
