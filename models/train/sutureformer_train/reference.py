"""Reference computations used for golden vectors and validation rollouts.

Training data come from core's ``prepare`` (data-format.md §4); these Python versions
exist so that golden bundles carry complete, independently computed expectations:
the guidance channel (method.md §4), the quadratic extrapolator (§7) and the rollout (§6).
:func:`expert_action` (core's `geometry::discretize`, §8) relabels the rollout states of
the trainer's `rollout_share` variant (§8.1).
"""

from __future__ import annotations

import numpy as np
import torch

from .config import CROP_SIZE
from .model import step_input, step_inputs_of

#: Unit action vectors (x, y), y down, in the order of method.md §5; a = f32(1/sqrt 2).
_A = np.float32(1.0 / np.sqrt(2.0))
ACTION_VECTORS = np.array(
    [[0, -1], [_A, -_A], [1, 0], [_A, _A], [0, 1], [-_A, _A], [-1, 0], [-_A, -_A], [0, 0]],
    dtype=np.float32,
)


#: Displacements shorter than this (normalised units) are idle (method.md §8, core's
#: ``geometry::IDLE_THRESHOLD``).
IDLE_THRESHOLD = 1e-6
IDLE = 8


def expert_action(delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Expert transition of displacements ``delta`` [..., 2] (method.md §8), in f32 as core's
    ``geometry::discretize``: the magnitude ``|Δ| = sqrt(dx² + dy²)``; the action idle if
    ``|Δ| < 1e-6``, else the compass action with the largest cosine similarity
    ``(Δ · u_a) / (|Δ| |u_a|)`` (ties: the lowest index). Returns (action int64 [...],
    magnitude f32 [..., 1]); the magnitude is not clipped."""
    d = delta.to(torch.float32)
    u = torch.from_numpy(ACTION_VECTORS[:IDLE]).to(d.device)
    u_norm = torch.sqrt(u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1])
    mag = torch.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    dot = d[..., 0:1] * u[:, 0] + d[..., 1:2] * u[:, 1]  # [..., 8]
    cos = dot / (mag[..., None] * u_norm)
    best = torch.argmax(torch.nan_to_num(cos, nan=-2.0), dim=-1)  # first maximum on ties
    action = torch.where(mag < IDLE_THRESHOLD, torch.full_like(best, IDLE), best)
    return action, mag[..., None]


def guidance_bytes(px: np.ndarray, conf: np.ndarray, t: int, mode: str) -> np.ndarray:
    """Guidance channel of observed frame `t` (method.md §4) as the training tensors store
    it: uint8 round(255 c), rounded half away from zero like core (255 c in float32).

    px: [n_obs, 2] integer tip pixels (x, y) of the observation; conf: [n_obs] confidences.
    Mode ``window`` draws every observed point, ``causal`` only points j <= t. Each point
    goes to local (row, col) = (y_j - y_t + 64, x_j - x_t + 64) when inside the crop
    (maximum on collisions), then a 3x3 maximum filter clipped at the crop border.
    """
    if mode not in ("window", "causal"):
        raise ValueError(mode)
    n = len(px) if mode == "window" else t + 1
    half = CROP_SIZE // 2
    q = np.floor((np.asarray(conf, np.float32) * np.float32(255.0)).astype(np.float64) + 0.5)
    g = np.zeros((CROP_SIZE, CROP_SIZE), np.uint8)
    for j in range(n):
        r = int(px[j, 1]) - int(px[t, 1]) + half
        c = int(px[j, 0]) - int(px[t, 0]) + half
        if 0 <= r < CROP_SIZE and 0 <= c < CROP_SIZE:
            g[r, c] = max(g[r, c], np.uint8(q[j]))
    padded = np.zeros((CROP_SIZE + 2, CROP_SIZE + 2), np.uint8)
    padded[1:-1, 1:-1] = g
    out = np.zeros_like(g)
    for dr in range(3):
        for dc in range(3):
            out = np.maximum(out, padded[dr : dr + CROP_SIZE, dc : dc + CROP_SIZE])
    return out


def guidance_channel(px: np.ndarray, conf: np.ndarray, t: int, mode: str) -> np.ndarray:
    """The float32 guidance channel a model sees: :func:`guidance_bytes` / 255, at training
    and at inference alike (method.md §4)."""
    return guidance_bytes(px, conf, t, mode).astype(np.float32) / np.float32(255.0)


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


def kept_frames(n_obs: int, stride: int) -> list[int]:
    """Observed frames that enter the encoder under observation stride `stride`
    (data-format.md §4): 0, S, 2S, … and always the last."""
    return [t for t in range(n_obs) if t % stride == 0 or t == n_obs - 1]


def circle_guidance(obs: np.ndarray, n_pred: int, frame_size: tuple[int, int]) -> np.ndarray:
    """Circle extrapolator (method.md §7, core's `extrapolate::circle`), in float64 pixels.

    The last L = min(10, n) points, in pixels (x (W-1), y (H-1)). Falls back to the
    quadratic when L < 3, when the points lie within max(1 px, 2 % of their extent) of the
    line from the first point to the farthest one, or when the fit has no positive radius.
    Otherwise: least-squares x² + y² + D x + E y + F = 0 on the centred points, centre
    (-D/2, -E/2), and the tip continues from the last point's angle at the mean wrapped
    angular step, one step per frame. Normalised back and clamped to [0, 1].
    """
    obs32 = np.asarray(obs, np.float32)
    pts = obs32[-min(10, len(obs32)):]
    sx, sy = frame_size[0] - 1, frame_size[1] - 1
    px = pts.astype(np.float64) * np.array([sx, sy], np.float64)
    if len(px) < 3:
        return quadratic_guidance(obs32, n_pred)
    d = np.hypot(*(px - px[0]).T)
    far = int(np.argmax(d))
    extent = d[far]
    if not extent > 1e-9:
        return quadratic_guidance(obs32, n_pred)
    u = (px[far] - px[0]) / extent
    dev = np.abs((px[:, 0] - px[0, 0]) * u[1] - (px[:, 1] - px[0, 1]) * u[0]).max()
    if dev < max(1.0, 0.02 * extent):
        return quadratic_guidance(obs32, n_pred)
    m = px.mean(axis=0)
    c = px - m
    A = np.stack([c[:, 0], c[:, 1], np.ones(len(c))], axis=1)
    coef, *_ = np.linalg.lstsq(A, -(c * c).sum(axis=1), rcond=None)
    cx, cy = -coef[0] / 2, -coef[1] / 2
    r2 = cx * cx + cy * cy - coef[2]
    if not (np.isfinite(r2) and r2 > 0):
        return quadratic_guidance(obs32, n_pred)
    r = np.sqrt(r2)
    ang = np.arctan2(c[:, 1] - cy, c[:, 0] - cx)
    steps = np.diff(ang)
    steps = np.where(steps > np.pi, steps - 2 * np.pi, steps)
    steps = np.where(steps <= -np.pi, steps + 2 * np.pi, steps)
    omega = steps.mean()
    th = ang[-1] + omega * np.arange(1, n_pred + 1)
    g = np.stack([(m[0] + cx + r * np.cos(th)) / sx, (m[1] + cy + r * np.sin(th)) / sy], axis=1)
    return np.clip(g.astype(np.float32), 0.0, 1.0)


@torch.no_grad()
def rollout(policy, z_ctx: torch.Tensor, p0: torch.Tensor, guidance: torch.Tensor, n_pred: int):
    """Deterministic rollout (method.md §6) in float32.

    z_ctx [B,D], p0 [B,2] (last observed coordinate), guidance [B,P,2]. For k = 0..P-1:
    step = model.step_input(k, n_pred, step_inputs_of(policy)) (width 1: f32(k) / f32(n_pred));
    (logits, m) = policy(z_ctx, p_k, g_k, step);
    pi = softmax(logits); d = pi @ ACTION_VECTORS; p_{k+1} = clamp(p_k + m d, 0, 1).
    Returns positions p_1..p_P [B,P,2], logits [B,P,9], magnitudes [B,P,1].
    """
    b, p_len, _ = guidance.shape
    u = torch.from_numpy(ACTION_VECTORS)
    p = p0.to(torch.float32)
    positions, all_logits, mags = [], [], []
    for k in range(p_len):
        sr = step_input(torch.full((b,), k), n_pred, step_inputs_of(policy))
        logits, m = policy(z_ctx, p, guidance[:, k], sr)
        d = torch.softmax(logits, dim=-1) @ u
        p = torch.clamp(p + m * d, 0.0, 1.0)
        positions.append(p)
        all_logits.append(logits)
        mags.append(m)
    return torch.stack(positions, 1), torch.stack(all_logits, 1), torch.stack(mags, 1)
