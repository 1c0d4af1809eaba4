import numpy as np
import pytest
import torch

from sutureformer_train import STUDENT, TEACHER, Architecture, SutureFormer, fold_batchnorm
from sutureformer_train.golden import GOLDEN_ARCHS, golden_model
from sutureformer_train.model import CoordEncoder, attention_bias, last_valid
from sutureformer_train.reference import guidance_channel

TINY = GOLDEN_ARCHS["student"]


def batch(b, t, n_valid, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(b, t, 4, 128, 128, generator=g)
    coords = torch.rand(b, t, 2, generator=g)
    mask = torch.zeros(b, t)
    for i, n in enumerate(n_valid):
        mask[i, :n] = 1
    return images, coords, mask


def test_reference_sizes():
    assert TEACHER.d_state == 480 and TEACHER.cnn_out_size() == 16
    assert STUDENT.d_state == 240 and STUDENT.cnn_out_size() == 8
    m = SutureFormer(TEACHER, 0.05)
    n = lambda mod: sum(p.numel() for p in mod.parameters())  # noqa: E731
    assert n(m.encoder) == 2_659_520 and n(m.policy) == 276_874


@pytest.mark.parametrize("arch", [TEACHER, STUDENT], ids=["teacher", "student"])
def test_shapes(arch):
    m = SutureFormer(arch, 0.07).eval()
    images, coords, mask = batch(2, 3, [3, 2])
    with torch.no_grad():
        z = m.encoder(images, coords, mask)
        logits, mag = m.policy(z, torch.rand(2, 2), torch.rand(2, 2), torch.rand(2, 1))
        state = m.policy.state(z, torch.rand(2, 2), torch.rand(2, 2), torch.rand(2, 1))
        q = m.critic1(state)
    assert z.shape == (2, arch.d_model)
    assert logits.shape == (2, 9) and mag.shape == (2, 1) and q.shape == (2, 9)
    assert state.shape == (2, arch.d_state)
    assert bool(((mag > 0) & (mag < 0.07)).all())


def test_coordinate_encoding_order():
    enc = CoordEncoder(16, 8, 4)
    c = torch.tensor([[0.3, 0.7]])
    f = enc.features(c)[0].double().numpy()
    j = 2.0 ** np.arange(16)
    x, y = np.float32(0.3) * j, np.float32(0.7) * j
    want = np.concatenate([np.sin(x), np.cos(x), np.sin(y), np.cos(y)])
    np.testing.assert_allclose(f, want, atol=2e-6)


def test_bn_folding_equivalence():
    m = golden_model("teacher")  # random BatchNorm statistics and affine parameters
    images, coords, mask = batch(2, 3, [3, 1])
    with torch.no_grad():
        before = m.encoder.frame_outputs(images, coords, mask)
        fold_batchnorm(m)
        after = m.encoder.frame_outputs(images, coords, mask)
    assert all(c.bn is None and c.bias is not None for c in m.encoder.cnn)
    torch.testing.assert_close(after, before, rtol=1e-5, atol=1e-5)


def test_padding_does_not_matter():
    m = golden_model("student")
    images, coords, mask = batch(2, 4, [4, 2])
    images2, coords2 = images.clone(), coords.clone()
    images2[1, 2:] = 7.0
    coords2[1, 2:] = -3.0
    with torch.no_grad():
        torch.testing.assert_close(m.encoder(images, coords, mask), m.encoder(images2, coords2, mask),
                                   rtol=0, atol=0)


def test_training_mode_packs_valid_frames():
    """BatchNorm batch statistics see only valid frames (method.md §8)."""
    torch.manual_seed(0)
    a = SutureFormer(TINY, 0.05).train()
    b = SutureFormer(TINY, 0.05).train()
    b.load_state_dict(a.state_dict())
    images, coords, mask = batch(2, 3, [3, 1])
    images2 = images.clone()
    images2[1, 1:] = 100.0
    torch.manual_seed(5)  # same dropout masks in both calls
    za = a.encoder(images, coords, mask)
    torch.manual_seed(5)
    zb = b.encoder(images2, coords, mask)
    torch.testing.assert_close(za, zb)
    for ca, cb in zip(a.encoder.cnn, b.encoder.cnn):
        torch.testing.assert_close(ca.bn.running_mean, cb.bn.running_mean)
        torch.testing.assert_close(ca.bn.running_var, cb.bn.running_var)
    # Padded frames get no gradient: the CNN never saw them.
    images.requires_grad_(True)
    torch.manual_seed(5)
    w = torch.randn(TINY.d_model, generator=torch.Generator().manual_seed(9))
    (a.encoder(images, coords, mask) * w).sum().backward()  # plain sum() is flat after LayerNorm
    assert images.grad[1, 1:].abs().max() == 0
    assert images.grad[0].abs().amax(dim=(1, 2, 3)).min() > 0 and images.grad[1, 0].abs().max() > 0
    first = a.encoder.cnn[0].weight.grad
    assert first is not None and torch.isfinite(first).all() and first.abs().max() > 0


def test_dropout_training_only():
    """Dropout 0.1 acts in training mode only; eval mode is deterministic and dropout-free."""
    torch.manual_seed(0)
    m = SutureFormer(TINY, 0.05)
    layer = m.encoder.layers[0]
    assert layer.dropout == 0.1 and layer.attn.dropout == 0.1 and layer.ff.dropout == 0.1
    images, coords, mask = batch(2, 3, [3, 2])
    m.train()
    torch.manual_seed(1)
    z1 = m.encoder(images, coords, mask)
    torch.manual_seed(2)
    z2 = m.encoder(images, coords, mask)
    assert not torch.allclose(z1, z2)  # different dropout masks
    m.eval()
    with torch.no_grad():
        torch.manual_seed(1)
        e1 = m.encoder(images, coords, mask)
        torch.manual_seed(2)
        e2 = m.encoder(images, coords, mask)
        no_drop = SutureFormer(TINY, 0.05, dropout=0.0).eval()
        no_drop.load_state_dict(m.state_dict())
        e3 = no_drop.encoder(images, coords, mask)
    torch.testing.assert_close(e1, e2, rtol=0, atol=0)
    torch.testing.assert_close(e1, e3, rtol=0, atol=0)


def test_release_initialisation():
    """The trainer's Transformer init: layers are copies of one layer whose attention has a
    Xavier-uniform in-projection and zero biases; construction itself is unchanged."""
    torch.manual_seed(0)
    a = SutureFormer(TINY, 0.05)
    torch.manual_seed(0)
    b = SutureFormer(TINY, 0.05)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)  # construction draws the same numbers
    before = {k: v.clone() for k, v in a.encoder.state_dict().items()}
    a.encoder.init_layers_like_release()
    layers = a.encoder.layers
    d = TINY.d_model
    bound = (6.0 / (d + 3 * d)) ** 0.5  # Xavier-uniform for the packed [3d, d] matrix
    w = layers[0].attn.in_proj.weight
    assert w.abs().max() <= bound and w.abs().max() > 0.9 * bound
    assert not torch.equal(w, before["layers.0.attn.in_proj.weight"])
    assert layers[0].attn.in_proj.bias.abs().max() == 0 and layers[0].attn.out_proj.bias.abs().max() == 0
    ref = layers[0].state_dict()
    for layer in layers[1:]:
        for k, v in layer.state_dict().items():
            assert torch.equal(v, ref[k]), k
    assert len(layers) == TINY.n_layers >= 2
    # Parameters outside the Transformer layers are untouched.
    for k, v in a.encoder.state_dict().items():
        if not k.startswith("layers."):
            assert torch.equal(v, before[k]), k


def test_frame_index_selects_position_rows():
    """frame_index picks position-embedding rows; arange equals the default."""
    m = golden_model("student")
    images, coords, mask = batch(2, 3, [3, 2])
    ar = torch.arange(3).expand(2, 3).contiguous()
    strided = torch.tensor([[0, 3, 5], [0, 3, 0]])
    with torch.no_grad():
        z0 = m.encoder(images, coords, mask)
        torch.testing.assert_close(m.encoder(images, coords, mask, ar), z0, rtol=0, atol=0)
        zs = m.encoder(images, coords, mask, strided)
        # The same computation with the table rows moved to positions 0..2 by hand.
        table = m.encoder.pos_table.data.clone()
        m.encoder.pos_table.data[:3] = table[[0, 3, 5]]
        z_row0 = m.encoder(images[:1], coords[:1], mask[:1])
        m.encoder.pos_table.data.copy_(table)
    torch.testing.assert_close(zs[:1], z_row0, rtol=1e-6, atol=1e-6)
    assert not torch.allclose(zs, z0)
    with pytest.raises(ValueError, match="position table"):
        m.encoder(images, coords, mask, torch.full((2, 3), TINY.max_len))
    with pytest.raises(ValueError, match="int64"):
        m.encoder(images, coords, mask, ar.to(torch.int32))


def test_attention_bias_and_last_valid():
    mask = torch.tensor([[1.0, 1, 1], [1, 1, 0]])
    bias = attention_bias(mask)
    allowed = bias == 0
    assert allowed[0].tolist() == [[True, False, False], [True, True, False], [True, True, True]]
    assert allowed[1].tolist() == [[True, False, False], [True, True, False], [True, True, False]]
    h = torch.arange(2 * 3 * 2, dtype=torch.float32).reshape(2, 3, 2)
    assert last_valid(h, mask).tolist() == [[4.0, 5.0], [8.0, 9.0]]


def test_causal_mode_appending_frames_keeps_earlier_outputs():
    """In causal guidance mode, frame t's input and output never change as frames arrive."""
    m = golden_model("teacher")
    rng = np.random.default_rng(3)
    n = 6
    px = np.cumsum(rng.integers(-9, 10, size=(n, 2)), axis=0) + 150
    conf = rng.uniform(0.45, 1.0, n).astype(np.float32)
    rgb = torch.rand(n, 3, 128, 128, generator=torch.Generator().manual_seed(1))
    coords = torch.tensor(px / np.array([319.0, 239.0]), dtype=torch.float32)

    def obs(k, mode):
        guid = np.stack([guidance_channel(px[:k], conf[:k], t, mode) for t in range(k)])
        images = torch.cat([rgb[:k], torch.from_numpy(guid)[:, None]], dim=1)[None]
        return images, coords[None, :k], torch.ones(1, k)

    with torch.no_grad():
        fold_batchnorm(m)
        full = m.encoder.frame_outputs(*obs(n, "causal"))[0]
        for k in range(1, n + 1):
            images, c, mask = obs(k, "causal")
            torch.testing.assert_close(images[0], obs(n, "causal")[0][0, :k], rtol=0, atol=0)
            torch.testing.assert_close(m.encoder(images, c, mask)[0], full[k - 1], rtol=1e-5, atol=1e-5)
        # In window mode the guidance of earlier frames depends on later points.
        assert not torch.equal(obs(3, "window")[0][0], obs(n, "window")[0][0, :3])


def test_too_many_frames_is_an_error():
    arch = Architecture(**{**TINY.__dict__, "max_len": 4})
    m = SutureFormer(arch, 0.05).eval()
    with pytest.raises(ValueError, match="position table"):
        m.encoder(*batch(1, 5, [5]))
    with pytest.raises(ValueError):
        m.encoder(torch.zeros(1, 2, 3, 128, 128), torch.zeros(1, 2, 2), torch.ones(1, 2))
