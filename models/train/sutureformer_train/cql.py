"""The losses of offline discrete CQL (method.md §8), as pure functions of tensors.

Rewards, expert actions and magnitudes come from the shards (core computes them); this
module only combines them: n-step returns, the soft value target, the critic loss with
the CQL penalty, the entropy-regularised actor loss, and Polyak averaging.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def nstep_returns(reward: np.ndarray, done: np.ndarray, offsets: np.ndarray, gamma: float,
                  n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """n-step returns of concatenated trajectories (method.md §8).

    reward, done: [M] per transition; offsets: [N+1], trajectory i owns transitions
    ``offsets[i]..offsets[i+1]``. For transition k: ``R = Σ_{j<J} γ^j r_{k+j}`` where the
    window stops after a terminal step, after n steps, or at the trajectory's end. Returns
    ``(R, done_n, next_index, discount)``: ``done_n`` is 1 when the window hit a terminal
    (or ran out of the trajectory, which has no state to bootstrap from), ``next_index``
    the transition whose state bootstraps (-1 when done), ``discount = γ^J``. Computed in
    float64 and returned as float32.
    """
    m = len(reward)
    R = np.zeros(m, np.float64)
    done_n = np.zeros(m, np.float32)
    nxt = np.full(m, -1, np.int64)
    disc = np.zeros(m, np.float64)
    for i in range(len(offsets) - 1):
        a, b = int(offsets[i]), int(offsets[i + 1])
        for k in range(a, b):
            acc, g, j, terminal = 0.0, 1.0, 0, False
            while j < n and k + j < b:
                acc += g * float(reward[k + j])
                g *= gamma
                terminal = bool(done[k + j])
                j += 1
                if terminal:
                    break
            R[k], disc[k] = acc, g
            if terminal or k + j >= b:
                done_n[k] = 1.0
            else:
                nxt[k] = k + j
    return R.astype(np.float32), done_n, nxt, disc.astype(np.float32)


def soft_value(logits: torch.Tensor, q1: torch.Tensor, q2: torch.Tensor, alpha: float) -> torch.Tensor:
    """V(s) = Σ_a π(a|s) [min(Q1, Q2)(s, a) - α log π(a|s)], π = softmax(logits). [M]."""
    logp = F.log_softmax(logits, dim=-1)
    return (logp.exp() * (torch.minimum(q1, q2) - alpha * logp)).sum(dim=-1)


def critic_target(R: torch.Tensor, discount: torch.Tensor, done: torch.Tensor,
                  v_next: torch.Tensor) -> torch.Tensor:
    """y = R + γ^J (1 - done) V(s')."""
    return R + discount * (1.0 - done) * v_next


def _mean(x: torch.Tensor, count: float | None) -> torch.Tensor:
    """x.mean(), or x.sum() / count: the mean over a global batch of which x is one part."""
    return x.mean() if count is None else x.sum() / count


def critic_loss(q: torch.Tensor, action: torch.Tensor, y: torch.Tensor, alpha_cql: float,
                count: float | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One critic's loss: ``mean (Q(s,a*) - y)² + α_CQL mean (logsumexp_a Q(s,a) - Q(s,a*))``.
    Returns (loss, TD part, CQL penalty without the α_CQL factor). With ``count`` the means
    divide sums by it (one process's share of a global batch of ``count`` transitions)."""
    q_a = q.gather(1, action[:, None]).squeeze(1)
    td = _mean((q_a - y) ** 2, count)
    penalty = _mean(torch.logsumexp(q, dim=-1) - q_a, count)
    return td + alpha_cql * penalty, td, penalty


def actor_loss(logits: torch.Tensor, q_min: torch.Tensor, alpha: float,
               count: float | None = None) -> torch.Tensor:
    """``mean Σ_a π(a|s)(α log π(a|s) - min(Q1,Q2)(s,a))``; q_min must come detached."""
    logp = F.log_softmax(logits, dim=-1)
    return _mean((logp.exp() * (alpha * logp - q_min)).sum(dim=-1), count)


@torch.no_grad()
def polyak(target: torch.nn.Module, online: torch.nn.Module, tau: float) -> None:
    """target ← (1 - τ) target + τ online, parameters and buffers alike."""
    for t, o in zip(target.state_dict().values(), online.state_dict().values()):
        if t.dtype.is_floating_point:
            t.mul_(1.0 - tau).add_(o, alpha=tau)
        else:
            t.copy_(o)
