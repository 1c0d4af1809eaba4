"""Validation rollouts (method.md §6) scored with the §10 metrics, in pixels."""

from __future__ import annotations

import numpy as np
import torch

from .batches import Prepared, encode, make_batch
from .metrics import mean_scores, trajectory_scores
from .model import SutureFormer, step_input, step_inputs_of
from .reference import ACTION_VECTORS
from .trainconfig import TrainConfig


@torch.no_grad()
def rollout_ragged(policy, z_ctx: torch.Tensor, p0: torch.Tensor, guidance: torch.Tensor,
                   n_pred: torch.Tensor) -> torch.Tensor:
    """method.md §6 for a batch of different lengths: row b runs n_pred[b] steps with the
    step input ``step_input(k, n_pred[b])`` (width 1: f32(k)/f32(n_pred[b]), as
    reference.rollout); later steps are ignored."""
    u = torch.from_numpy(ACTION_VECTORS).to(z_ctx.device)
    b, p_len, _ = guidance.shape
    p = p0.float()
    width = step_inputs_of(policy)
    out = []
    for k in range(p_len):
        sr = step_input(k, n_pred, width)
        logits, m = policy(z_ctx, p, guidance[:, k], sr)
        step = torch.clamp(p + m * (torch.softmax(logits, dim=-1) @ u), 0.0, 1.0)
        p = torch.where((k < n_pred)[:, None], step, p)
        out.append(p)
    return torch.stack(out, 1)


@torch.no_grad()
def validate(model: SutureFormer, p: Prepared, cfg: TrainConfig, device, batch_size: int = 16,
             protocol: str = "keyframe") -> dict:
    """Rollouts with the model's test-time guidance; ADE/FDE/FD in pixels (§10)."""
    model.eval()
    scores = []
    d = p.data
    for start in range(0, len(d), batch_size):
        rows = np.arange(start, min(len(d), start + batch_size))
        batch = make_batch(p, rows, cfg, None, 0.0, cfg.extrapolator).to(device)
        z = encode(model, batch)
        n_pred = torch.tensor([d.trajectories[i].n_pred for i in rows], device=device)
        g = torch.zeros(len(rows), int(n_pred.max()), 2, device=device)
        p0 = torch.zeros(len(rows), 2, device=device)
        for b, i in enumerate(rows):
            g[b, : n_pred[b]] = torch.from_numpy(np.array(d.guidance(int(i), cfg.extrapolator)))
            p0[b] = torch.from_numpy(np.array(d.obs(int(i), "obs_coords")[-1]))
        pos = rollout_ragged(model.policy, z, p0, g, n_pred).cpu().numpy()
        for b, i in enumerate(rows):
            n = int(n_pred[b])
            scale = d.frame_scale(int(i))
            gt = np.asarray(d.pred(int(i), "pred_coords"), np.float64) * scale
            pred = pos[b, :n].astype(np.float64) * scale
            scores.append(trajectory_scores(pred, gt, np.asarray(d.pred(int(i), "pred_is_kf")), protocol))
    return mean_scores(scores)
