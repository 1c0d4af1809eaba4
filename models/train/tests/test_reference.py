import numpy as np
import torch

from sutureformer_train.reference import ACTION_VECTORS, guidance_channel, quadratic_guidance, rollout


def q(byte: int) -> np.float32:
    """A quantised guidance value (method.md §4): round(255 c) / 255 in float32."""
    return np.float32(byte) / np.float32(255)


def test_guidance_window_causal_and_border():
    px = np.array([[100, 100], [110, 95], [163, 100], [300, 300]])
    conf = np.array([1.0, 0.5, 0.7, 0.9], np.float32)
    g = guidance_channel(px, conf, 0, "window")
    assert g[64, 64] == 1.0 and g[63, 63] == 1.0 and g[65, 65] == 1.0  # 3x3 max filter
    # 255 * 0.5 = 127.5 -> 128 (half away from zero); 255 * f32(0.7) = 178.5 -> 179.
    assert g[59, 74] == q(128) and g[60, 74] == q(128) and g[62, 74] == 0.0
    assert g[64, 127] == q(179) and g[64, 126] == q(179)  # clipped at border
    assert np.count_nonzero(g) == 9 + 9 + 6  # point 3 is outside the crop
    c = guidance_channel(px, conf, 1, "causal")
    assert np.count_nonzero(c) == 18 and c[64, 64] == q(128) and c[69, 54] == 1.0
    assert np.count_nonzero(guidance_channel(px, conf, 0, "causal")) == 9


def test_guidance_keeps_maximum_on_collision():
    px = np.array([[50, 50], [51, 50], [50, 50]])
    g = guidance_channel(px, np.array([0.6, 0.6, 0.9], np.float32), 0, "window")
    # Same pixel: the maximum; 255 * f32(0.9) = 229.5 -> 230, 255 * f32(0.6) = 153.
    assert g[64, 64] == q(230) and g[64, 65] == q(230)
    assert g[64, 66] == q(153) and g[64, 67] == 0.0


def test_quadratic_branches():
    t = np.arange(12.0)
    obs = np.stack([0.1 + 0.01 * t + 0.001 * t * t, 0.5 - 0.02 * t], axis=1)
    g = quadratic_guidance(obs, 3)
    te = 9 + np.arange(1, 4.0)  # L = 10: local time of obs[2:] is 0..9
    tt = te + 2
    np.testing.assert_allclose(g[:, 0], 0.1 + 0.01 * tt + 0.001 * tt * tt, atol=1e-12)
    np.testing.assert_allclose(g[:, 1], 0.5 - 0.02 * tt, atol=1e-12)
    lin = quadratic_guidance(np.array([[0.2, 0.2], [0.3, 0.25], [0.4, 0.3]]), 2)
    np.testing.assert_allclose(lin, [[0.5, 0.35], [0.6, 0.4]], atol=1e-12)
    np.testing.assert_array_equal(quadratic_guidance(np.array([[0.3, 0.4]]), 2), [[0.3, 0.4]] * 2)
    clamped = quadratic_guidance(np.array([[0.9, 0.1], [0.99, 0.05]]), 2)
    np.testing.assert_allclose(clamped, [[1.0, 0.0], [1.0, 0.0]])


def test_rollout_follows_policy():
    class Right(torch.nn.Module):
        def forward(self, z, pos, goal, sr):
            logits = torch.full((z.shape[0], 9), -1e4)
            logits[:, 2] = 0.0
            return logits, torch.full((z.shape[0], 1), 0.25)

    p, logits, m = rollout(Right(), torch.zeros(1, 4), torch.tensor([[0.1, 0.5]]), torch.zeros(1, 5, 2), 5)
    np.testing.assert_allclose(p[0, :, 0].numpy(), [0.35, 0.6, 0.85, 1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(p[0, :, 1].numpy(), 0.5)
    assert logits.shape == (1, 5, 9) and m.shape == (1, 5, 1)


def test_action_table():
    assert ACTION_VECTORS.shape == (9, 2)
    norms = np.linalg.norm(ACTION_VECTORS, axis=1)
    np.testing.assert_allclose(norms[:8], 1.0, atol=1e-7)
    assert norms[8] == 0 and ACTION_VECTORS[0].tolist() == [0, -1] and ACTION_VECTORS[2].tolist() == [1, 0]
