"""The CQL pieces against values computed by hand (method.md §8)."""

import math

import numpy as np
import pytest
import torch

from sutureformer_train import cql
from sutureformer_train.metrics import discrete_frechet, mean_scores, trajectory_scores


def test_nstep_returns_by_hand():
    # Trajectory A: 5 steps, terminal at the end. B: 2 steps. C: terminal in the middle.
    # D: no terminal flag at all (cut off): nothing to bootstrap from after its end.
    reward = np.array([1, 2, 3, 4, 5, 10, 20, 1, 1, 1, 7, 1, 1], np.float32)  # C = 7..9, D = 10..12
    done = np.array([0, 0, 0, 0, 1, 0, 1, 0, 1, 0, 0, 0, 0], np.uint8)
    offsets = np.array([0, 5, 7, 10, 13])
    R, d, nxt, disc = cql.nstep_returns(reward, done, offsets, 0.5, 3)
    want_R = [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3 + 0.25 * 4, 3 + 0.5 * 4 + 0.25 * 5, 4 + 0.5 * 5, 5,
              10 + 0.5 * 20, 20,
              1 + 0.5 * 1, 1, 1,
              7 + 0.5 * 1 + 0.25 * 1, 1 + 0.5, 1]
    np.testing.assert_allclose(R, want_R, rtol=1e-7)
    np.testing.assert_array_equal(d, [0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(nxt, [3, 4, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1])
    np.testing.assert_allclose(disc, [0.125, 0.125, 0.125, 0.25, 0.5, 0.25, 0.5, 0.25, 0.5, 0.5,
                                      0.125, 0.25, 0.5])
    # n = 1 is the one-step TD target.
    R1, d1, nxt1, disc1 = cql.nstep_returns(reward, done, offsets, 0.9, 1)
    np.testing.assert_array_equal(R1, reward)
    np.testing.assert_array_equal(nxt1[:4], [1, 2, 3, 4])
    np.testing.assert_allclose(disc1, 0.9)


def test_soft_value_and_target_by_hand():
    logits = torch.tensor([[0.0, math.log(3.0)]])  # π = (1/4, 3/4)
    q1, q2 = torch.tensor([[1.0, 2.0]]), torch.tensor([[3.0, 0.0]])  # min = (1, 0)
    alpha = 0.5
    want = 0.25 * (1 - alpha * math.log(0.25)) + 0.75 * (0 - alpha * math.log(0.75))
    v = cql.soft_value(logits, q1, q2, alpha)
    assert v.shape == (1,) and abs(float(v) - want) < 1e-6
    y = cql.critic_target(torch.tensor([1.0, 1.0]), torch.tensor([0.125, 0.125]),
                          torch.tensor([0.0, 1.0]), torch.tensor([2.0, 2.0]))
    np.testing.assert_allclose(y.numpy(), [1.25, 1.0])


def test_critic_loss_and_cql_penalty_by_hand():
    q = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    action = torch.tensor([2, 0])
    y = torch.tensor([2.0, -1.0])
    loss, td, pen = cql.critic_loss(q, action, y, 0.5)
    lse0 = math.log(math.e + math.e ** 2 + math.e ** 3)
    want_td = ((3 - 2) ** 2 + (0 + 1) ** 2) / 2
    want_pen = ((lse0 - 3) + (math.log(3.0) - 0)) / 2
    assert abs(float(td) - want_td) < 1e-6 and abs(float(pen) - want_pen) < 1e-6
    assert abs(float(loss) - (want_td + 0.5 * want_pen)) < 1e-6
    # The penalty is >= 0 and pushes Q(s, a*) up relative to the other actions.
    q.requires_grad_(True)
    cql.critic_loss(q, action, torch.tensor([3.0, 0.0]), 1.0)[0].backward()
    assert q.grad[0, 2] < 0 and q.grad[0, 0] > 0 and q.grad[0, 1] > 0


def test_actor_loss_and_polyak_by_hand():
    logits = torch.zeros(1, 2, requires_grad=True)
    q_min = torch.tensor([[1.0, 3.0]])
    loss = cql.actor_loss(logits, q_min, 0.2)
    assert abs(loss.item() - (-0.2 * math.log(2) - 2)) < 1e-6
    loss.backward()
    assert logits.grad[0, 1] < 0 < logits.grad[0, 0]  # mass moves to the higher Q
    online, target = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    with torch.no_grad():
        online.weight.fill_(1.0), online.bias.fill_(1.0), target.weight.zero_(), target.bias.zero_()
    cql.polyak(target, online, 0.25)
    assert torch.all(target.weight == 0.25) and torch.all(target.bias == 0.25)


def test_frechet_ade_fde_by_hand():
    a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert discrete_frechet(a, a + [0.0, 1.0]) == 1.0
    b = np.array([[0.0, 0.0], [1.0, 3.0], [2.0, 0.0]])
    assert abs(discrete_frechet(a[[0, 2]], b) - math.sqrt(10.0)) < 1e-12
    # Coupling, not nearest points: the order matters.
    assert discrete_frechet(a, a[::-1]) == 2.0
    s = trajectory_scores(a + [3.0, 4.0], a, np.array([1, 0, 1]))
    assert s == {"ade": 5.0, "fde": 5.0, "fd": 5.0}
    dense = trajectory_scores(a + [[0, 0], [0, 2], [0, 1]], a, np.array([1, 0, 1]), "dense")
    assert dense["ade"] == 1.0 and dense["fde"] == 1.0 and dense["fd"] == 2.0
    one = trajectory_scores(a, a + 1.0, np.array([0, 0, 1]))
    assert one["fd"] is None and one["ade"] == math.sqrt(2)
    m = mean_scores([s, one, None])
    assert m["ade"] == (5 + math.sqrt(2)) / 2 and m["fd"] == 5.0 and m["n"] == 2 and m["skipped"] == 1
    with pytest.raises(ValueError):
        trajectory_scores(a, a, np.ones(3), "sparse")
