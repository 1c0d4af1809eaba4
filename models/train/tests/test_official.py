"""The release-checkpoint converter: the release's structure is built here from PyTorch's
own modules (Conv3d (1,3,3) + BatchNorm3d, nn.TransformerEncoder of
nn.TransformerEncoderLayer, heads as nn.Sequential), converted, and compared with our
model; PyTorch's built-in attention (with a causal and a padding mask) equals ours."""

import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from sutureformer_train.config import TEACHER, Architecture
from sutureformer_train.model import SutureFormer, load_bundle_state
from sutureformer_train.official import ConversionError, convert, layout_markdown

HERE = Path(__file__).resolve().parents[1]


class CoordMLP(nn.Module):
    """sin/cos(2^j c) features [sin_x, cos_x, sin_y, cos_y] → net (Linear, ReLU, Linear)."""

    def __init__(self, freqs, hidden, out):
        super().__init__()
        self.register_buffer("f", 2.0 ** torch.arange(freqs, dtype=torch.float32), persistent=False)
        self.net = nn.Sequential(nn.Linear(4 * freqs, hidden), nn.ReLU(), nn.Linear(hidden, out))

    def forward(self, c):
        x, y = c[..., :1] * self.f, c[..., 1:] * self.f
        return self.net(torch.cat([x.sin(), x.cos(), y.sin(), y.cos()], -1))


def mlp(dims, last=None):
    mods = []
    for i in range(len(dims) - 1):
        mods.append(nn.Linear(dims[i], dims[i + 1]))
        if i + 2 < len(dims):
            mods.append(nn.ReLU())
    if last is not None:
        mods.append(last)
    return nn.Sequential(*mods)


class Release(nn.Module):
    """The public release's structure as we understand it (parameter names included)."""

    def __init__(self, a: Architecture, delta_max: float):
        super().__init__()
        mods = []
        for i, s in enumerate(a.cnn_strides):
            mods += [nn.Conv3d(a.cnn_channels[i], a.cnn_channels[i + 1], (1, 3, 3), stride=(1, s, s),
                               padding=(0, 1, 1)), nn.BatchNorm3d(a.cnn_channels[i + 1]), nn.ReLU()]
        self.cnn = nn.Sequential(*mods)
        self.cnn_fc = nn.Linear(a.cnn_channels[-1], a.cnn_feat)
        mk = lambda: CoordMLP(a.coord_freqs, a.coord_hidden, a.coord_out)  # noqa: E731
        self.obs_coord_encoder, self.pos_encoder, self.goal_encoder, self.rel_encoder = mk(), mk(), mk(), mk()
        self.input_proj = nn.Linear(a.cnn_feat + a.coord_out, a.d_model)
        self.pos_embedding = nn.Embedding(a.max_len, a.d_model)
        layer = nn.TransformerEncoderLayer(a.d_model, a.n_heads, a.d_ff, dropout=0.1, activation="gelu",
                                           batch_first=True, norm_first=False, layer_norm_eps=1e-5)
        self.transformer = nn.TransformerEncoder(layer, a.n_layers, norm=nn.LayerNorm(a.d_model),
                                                 enable_nested_tensor=False)
        self.step_encoder = nn.Linear(1, a.step_dim)
        self.direction_head = mlp([a.d_state, *a.dir_hidden, 9])
        self.magnitude_head = mlp([a.d_state, *a.mag_hidden, 1], nn.Sigmoid())
        self.q1 = mlp([a.d_state, a.critic_hidden, 9])
        self.q2 = mlp([a.d_state, a.critic_hidden, 9])
        self.delta_max = delta_max

    def encode(self, images, coords, mask):
        b, t = mask.shape
        f = self.cnn(images.permute(0, 2, 1, 3, 4))          # [B, C, T, h, w]
        f = self.cnn_fc(f.mean(dim=(3, 4)).transpose(1, 2))   # [B, T, F]
        h = self.input_proj(torch.cat([f, self.obs_coord_encoder(coords)], -1))
        h = h + self.pos_embedding(torch.arange(t))
        causal = torch.ones(t, t, dtype=torch.bool).triu(1)  # True: may not attend
        h = self.transformer(h, mask=causal, src_key_padding_mask=mask == 0)
        last = (mask * torch.arange(t)).argmax(dim=1)
        return h[torch.arange(b), last]

    def policy(self, z, pos, goal, ratio):
        s = torch.cat([z, self.pos_encoder(pos), self.goal_encoder(goal), self.rel_encoder(goal - pos),
                       torch.relu(self.step_encoder(ratio))], -1)
        return self.direction_head(s), self.magnitude_head(s) * self.delta_max


def release_model(arch, seed=0):
    torch.manual_seed(seed)
    m = Release(arch, 0.05)
    with torch.no_grad():  # BatchNorm statistics and affine terms away from their defaults
        for mod in m.cnn:
            if isinstance(mod, nn.BatchNorm3d):
                mod.running_mean.uniform_(-0.2, 0.2)
                mod.running_var.uniform_(0.5, 2.0)
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.1, 0.1)
    return m.eval()


def test_converted_release_equals_pytorch_builtin_modules():
    arch = TEACHER
    ref = release_model(arch)
    sd = {"model_state_dict": {"module." + k: v for k, v in ref.state_dict().items()}}
    conv = convert(sd)
    assert conv.arch == arch  # every size from the shapes (heads and strides: reference)
    assert any(k.startswith("q1.") for k in conv.dropped)
    ours = load_bundle_state(SutureFormer(conv.arch, 0.05, dropout=0.0), conv.tensors).eval()
    g = torch.Generator().manual_seed(1)
    images = torch.rand(2, 5, 4, 128, 128, generator=g)
    coords = torch.rand(2, 5, 2, generator=g)
    mask = torch.ones(2, 5)
    mask[1, 3:] = 0.0  # padding on the second clip
    pos, goal, ratio = torch.rand(2, 2, generator=g), torch.rand(2, 2, generator=g), torch.rand(2, 1, generator=g)
    with torch.no_grad():
        z_ref = ref.encode(images, coords, mask)
        z = ours.encoder(images, coords, mask)
        l_ref, m_ref = ref.policy(z_ref, pos, goal, ratio)
        logits, mag = ours.policy(z, pos, goal, ratio)
    assert float((z - z_ref).abs().max()) <= 1e-5
    assert float((logits - l_ref).abs().max()) <= 1e-5
    assert float((mag - m_ref).abs().max()) <= 1e-5
    assert float(z_ref.abs().max()) > 0.1 and not math.isnan(float(z.sum()))


def test_unknown_and_missing_keys_are_named():
    arch = Architecture(cnn_channels=(4, 4, 8), cnn_strides=(2, 2), cnn_feat=8, coord_hidden=8,
                        coord_out=4, d_model=8, n_heads=2, d_ff=16, n_layers=1, max_len=16,
                        step_dim=4, dir_hidden=(8,), mag_hidden=(8,), critic_hidden=8)
    sd = release_model(arch).state_dict()
    convert(sd, n_heads=2, cnn_strides=(2, 2))
    extra = {**sd, "backbone.extra.weight": torch.zeros(1)}
    with pytest.raises(ConversionError, match=r"unknown keys \['backbone.extra.weight'\]"):
        convert(extra, n_heads=2, cnn_strides=(2, 2))
    short = {k: v for k, v in sd.items() if k != "transformer.layers.0.norm2.bias"}
    with pytest.raises(ConversionError, match=r"missing keys \['transformer.layers.0.norm2.bias'\]"):
        convert(short, n_heads=2, cnn_strides=(2, 2))
    assert "`transformer.layers.0.self_attn.in_proj_weight`" in layout_markdown()


def test_cli_writes_a_bundle(tmp_path):
    arch = Architecture(cnn_channels=(4, 4, 8), cnn_strides=(2, 2), cnn_feat=8, coord_hidden=8,
                        coord_out=4, d_model=8, n_heads=2, d_ff=16, n_layers=1, max_len=16,
                        step_dim=4, dir_hidden=(8,), mag_hidden=(8,), critic_hidden=8)
    path = tmp_path / "release.pth"
    torch.save({"state_dict": release_model(arch).state_dict()}, path)
    r = subprocess.run([sys.executable, str(HERE / "convert_official.py"), "--checkpoint", str(path),
                        "--out", str(tmp_path / "b"), "--setting", "kf6", "--n-heads", "2",
                        "--strides", "2,2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from sutureformer_train.bundle import verify_manifest
    man = verify_manifest(tmp_path / "b")
    assert man["architecture"]["d_model"] == 8 and man["training"]["generator"].endswith("convert_official.py")
    bad = tmp_path / "bad.pth"
    torch.save({"x.weight": torch.zeros(1)}, bad)
    r = subprocess.run([sys.executable, str(HERE / "convert_official.py"), "--checkpoint", str(bad),
                        "--out", str(tmp_path / "c"), "--setting", "kf6"], capture_output=True, text=True)
    assert r.returncode == 2 and "error:" in r.stderr
