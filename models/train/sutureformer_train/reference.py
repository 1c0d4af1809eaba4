"""Reference computations used for golden vectors and validation rollouts.

Training data come from core's ``prepare`` (data-format.md §4); these Python versions
exist so that golden bundles carry complete, independently computed expectations:
the guidance channel (method.md §4), the quadratic extrapolator (§7) and the rollout (§6).
"""

from __future__ import annotations

import numpy as np
import torch

from .config import CROP_SIZE

#: Unit action vectors (x, y), y down, in the order of method.md §5; a = f32(1/sqrt 2).
_A = np.float32(1.0 / np.sqrt(2.0))
ACTION_VECTORS = np.array(
    [[0, -1], [_A, -_A], [1, 0], [_A, _A], [0, 1], [-_A, _A], [-1, 0], [-_A, -_A], [0, 0]],
    dtype=np.float32,
)


def guidance_channel(px: np.ndarray, conf: np.ndarray, t: int, mode: str) -> np.ndarray:
    """Guidance channel of observed frame `t` (method.md §4).

    px: [n_obs, 2] integer tip pixels (x, y) of the observation; conf: [n_obs] confidences.
    Mode ``window`` draws every observed point, ``causal`` only points j <= t. Each point
    goes to local (row, col) = (y_j - y_t + 64, x_j - x_t + 64) when inside the crop
    (maximum on collisions), then a 3x3 maximum filter clipped at the crop border.
    """
    if mode not in ("window", "causal"):
        raise ValueError(mode)
    n = len(px) if mode == "window" else t + 1
    half = CROP_SIZE // 2
    g = np.zeros((CROP_SIZE, CROP_SIZE), np.float32)
    for j in range(n):
        r = int(px[j, 1]) - int(px[t, 1]) + half
        c = int(px[j, 0]) - int(px[t, 0]) + half
        if 0 <= r < CROP_SIZE and 0 <= c < CROP_SIZE:
            g[r, c] = max(g[r, c], np.float32(conf[j]))
    padded = np.full((CROP_SIZE + 2, CROP_SIZE + 2), -np.inf, np.float32)
    padded[1:-1, 1:-1] = g
    out = np.full_like(g, -np.inf)
    for dr in range(3):
        for dc in range(3):
            out = np.maximum(out, padded[dr : dr + CROP_SIZE, dc : dc + CROP_SIZE])
    return out


def quadratic_guidance(obs: np.ndarray, n_pred: int) -> np.ndarray:
    """Quadratic extrapolator (method.md §7), computed in float64.

    obs: [n, 2] normalised observed coordinates. The last L = min(10, n) points get local
    time 0..L-1. L >= 5: least-squares a t^2 + b t + c per axis (numpy lstsq on the
    Vandermonde matrix [t^2, t, 1]) evaluated at t = L-1+(k+1); 2 <= L <= 4: last point +
    (k+1) (last - first)/(L-1); L < 2: the last point. Clamped to [0, 1]. Returns [n_pred, 2].
    """
    obs = np.asarray(obs, np.float64)
    n = len(obs)
    if n == 0:
        raise ValueError("no observed points")
    L = min(10, n)
    pts = obs[-L:]
    k1 = np.arange(1, n_pred + 1, dtype=np.float64)
    if L >= 5:
        t = np.arange(L, dtype=np.float64)
        A = np.stack([t * t, t, np.ones_like(t)], axis=1)
        coef, *_ = np.linalg.lstsq(A, pts, rcond=None)  # [3, 2]
        te = (L - 1) + k1
        g = np.stack([te * te, te, np.ones_like(te)], axis=1) @ coef
    elif L >= 2:
        v = (pts[-1] - pts[0]) / (L - 1)
        g = pts[-1][None, :] + k1[:, None] * v[None, :]
    else:
        g = np.repeat(pts[-1][None, :], n_pred, axis=0)
    return np.clip(g, 0.0, 1.0)


@torch.no_grad()
def rollout(policy, z_ctx: torch.Tensor, p0: torch.Tensor, guidance: torch.Tensor, n_pred: int):
    """Deterministic rollout (method.md §6) in float32.

    z_ctx [B,D], p0 [B,2] (last observed coordinate), guidance [B,P,2]. For k = 0..P-1:
    step_ratio = f32(k) / f32(n_pred); (logits, m) = policy(z_ctx, p_k, g_k, step_ratio);
    pi = softmax(logits); d = pi @ ACTION_VECTORS; p_{k+1} = clamp(p_k + m d, 0, 1).
    Returns positions p_1..p_P [B,P,2], logits [B,P,9], magnitudes [B,P,1].
    """
    b, p_len, _ = guidance.shape
    u = torch.from_numpy(ACTION_VECTORS)
    p = p0.to(torch.float32)
    positions, all_logits, mags = [], [], []
    for k in range(p_len):
        sr = torch.full((b, 1), k, dtype=torch.float32) / torch.tensor(float(n_pred), dtype=torch.float32)
        logits, m = policy(z_ctx, p, guidance[:, k], sr)
        d = torch.softmax(logits, dim=-1) @ u
        p = torch.clamp(p + m * d, 0.0, 1.0)
        positions.append(p)
        all_logits.append(logits)
        mags.append(m)
    return torch.stack(positions, 1), torch.stack(all_logits, 1), torch.stack(mags, 1)
