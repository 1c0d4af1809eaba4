"""The SutureFormer network family (method.md §5), written to export cleanly.

Module attribute names are chosen so that, after :func:`fold_batchnorm`, the union of
``ObservationEncoder.state_dict()`` and ``Policy.state_dict()`` *is* the tensor naming of
``weights.safetensors`` documented in ``models/train/WEIGHTS.md``.

Export-oriented choices (see toolchain.md):
- the CNN sees frames as ``[B*T, 4, H, W]``; in training mode only the valid frames are
  packed through it, so BatchNorm statistics never include padding (method.md §8);
- attention is plain matmul/softmax with an additive causal+padding bias (no fused
  ``nn.MultiheadAttention`` paths);
- the last valid token is taken with an explicit one-hot weighted sum over time;
- exact (erf) GELU, post-norm layers, LayerNorm/BatchNorm eps 1e-5;
- dropout (training mode only) is skipped entirely in eval mode, so exports and the
  runtimes never contain it; the release's Transformer initialisation is a separate call
  (:meth:`ObservationEncoder.init_layers_like_release`) made by the trainer.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import CROP_SIZE, HORIZON_SCALE, N_ACTIONS, NORM_EPS, STEP_INPUTS, Architecture

#: Dropout rate of the Transformer layers in training mode (method.md §5).
TRAIN_DROPOUT = 0.1

#: Additive attention bias for a masked key. Finite, so a fully masked row cannot make NaN;
#: exp(score - 1e9 - max) underflows to exactly 0 in f32, i.e. masked keys get weight 0.
MASKED_BIAS = -1e9


class ConvBN(nn.Module):
    """3x3 convolution (padding 1) + BatchNorm + ReLU; after :meth:`fold`, conv(+bias) + ReLU."""

    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        self.stride = stride
        conv = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.weight = conv.weight
        self.register_parameter("bias", None)
        self.bn: nn.BatchNorm2d | None = nn.BatchNorm2d(c_out, eps=NORM_EPS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.conv2d(x, self.weight, self.bias, stride=self.stride, padding=1)
        if self.bn is not None:
            x = self.bn(x)
        return F.relu(x)

    @torch.no_grad()
    def fold(self) -> None:
        """Fold the BatchNorm running statistics into the convolution (computed in f64)."""
        bn = self.bn
        if bn is None:
            return
        scale = bn.weight.double() / torch.sqrt(bn.running_var.double() + bn.eps)
        w = self.weight.double() * scale[:, None, None, None]
        b = bn.bias.double() - bn.running_mean.double() * scale
        if self.bias is not None:
            b = b + self.bias.double() * scale
        self.weight = nn.Parameter(w.float())
        self.bias = nn.Parameter(b.float())
        self.bn = None


class CoordEncoder(nn.Module):
    """sin/cos(2^j c), j < n, ordered [sin_x, cos_x, sin_y, cos_y]; Linear, ReLU, Linear."""

    def __init__(self, n_freqs: int, hidden: int, out: int) -> None:
        super().__init__()
        self.register_buffer(
            "freqs", 2.0 ** torch.arange(n_freqs, dtype=torch.float32), persistent=False
        )
        self.l0 = nn.Linear(4 * n_freqs, hidden)
        self.l1 = nn.Linear(hidden, out)

    def features(self, c: torch.Tensor) -> torch.Tensor:
        x = c[..., 0:1] * self.freqs
        y = c[..., 1:2] * self.freqs
        return torch.cat([torch.sin(x), torch.cos(x), torch.sin(y), torch.cos(y)], dim=-1)

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        return self.l1(F.relu(self.l0(self.features(c))))


class SelfAttention(nn.Module):
    """Multi-head self-attention from plain ops; packed in_proj rows are [q; k; v]."""

    def __init__(self, d_model: int, n_heads: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.d_head = d_model // n_heads
        self.dropout = float(dropout)
        self.in_proj = nn.Linear(d_model, 3 * d_model)
        self.out_proj = nn.Linear(d_model, d_model)

    def forward(self, x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        qkv = self.in_proj(x).reshape(b, t, 3, self.n_heads, self.d_head)
        qkv = qkv.permute(2, 0, 3, 1, 4)  # [3, B, H, T, dh]
        q, k, v = qkv[0], qkv[1], qkv[2]
        scores = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(self.d_head))
        attn = torch.softmax(scores + bias.unsqueeze(1), dim=-1)
        attn = training_dropout(attn, self.dropout, self.training)
        out = torch.matmul(attn, v).transpose(1, 2).reshape(b, t, d)
        return self.out_proj(out)

    @torch.no_grad()
    def reset_like_release(self) -> None:
        """In-projection Xavier-uniform over the packed [3d, d] matrix, both biases zero
        (what ``nn.MultiheadAttention`` does); the out-projection weight keeps its init."""
        nn.init.xavier_uniform_(self.in_proj.weight)
        nn.init.zeros_(self.in_proj.bias)
        nn.init.zeros_(self.out_proj.bias)


def training_dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Dropout in training mode only. In eval mode (and so in every export) it is not even
    an op of the graph: inference, ONNX and the runtimes never see it (method.md §5)."""
    if training and p > 0.0:
        return F.dropout(x, p, training=True)
    return x


class FeedForward(nn.Module):
    def __init__(self, d_model: int, d_ff: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.dropout = float(dropout)
        self.l0 = nn.Linear(d_model, d_ff)
        self.l1 = nn.Linear(d_ff, d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        hidden = F.gelu(self.l0(x), approximate="none")
        return self.l1(training_dropout(hidden, self.dropout, self.training))


class EncoderLayer(nn.Module):
    """Post-norm Transformer encoder layer: x = LN1(x + drop(attn(x))); x = LN2(x + drop(ff(x))).

    Dropout (training only, method.md §5) acts on the attention weights, the feed-forward
    hidden layer and both residual branches.
    """

    def __init__(self, d_model: int, n_heads: int, d_ff: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.dropout = float(dropout)
        self.attn = SelfAttention(d_model, n_heads, dropout)
        self.norm1 = nn.LayerNorm(d_model, eps=NORM_EPS)
        self.ff = FeedForward(d_model, d_ff, dropout)
        self.norm2 = nn.LayerNorm(d_model, eps=NORM_EPS)

    def forward(self, x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        p, on = self.dropout, self.training
        x = self.norm1(x + training_dropout(self.attn(x, bias), p, on))
        return self.norm2(x + training_dropout(self.ff(x), p, on))


class MLP(nn.Module):
    """Linear layers ``l0, l1, ...`` with ReLU between them (none after the last)."""

    def __init__(self, dims: list[int]) -> None:
        super().__init__()
        self.n = len(dims) - 1
        for i in range(self.n):
            setattr(self, f"l{i}", nn.Linear(dims[i], dims[i + 1]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i in range(self.n):
            x = getattr(self, f"l{i}")(x)
            if i + 1 < self.n:
                x = F.relu(x)
        return x


def attention_bias(mask: torch.Tensor) -> torch.Tensor:
    """[B,T] validity (1 valid, 0 pad) → [B,T,T] additive bias [b, query i, key j]:
    0 where j <= i and key j is valid, MASKED_BIAS otherwise.

    Written in float arithmetic only (no boolean tensors): tract 0.23 computes a wrong
    broadcast shape for ``Cast(bool[T,T]) * x[B,1,T]`` and for boolean ``And``/``Where``
    broadcasts of the same shapes, which the obvious formulation exports to.
    """
    t = mask.shape[1]
    ar = torch.arange(t, device=mask.device).to(mask.dtype)
    future = (ar.unsqueeze(0) - ar.unsqueeze(1)).clamp(0.0, 1.0)  # [i, j]: 1 where j > i
    padded = (1.0 - mask).unsqueeze(1)  # [B, 1, j]: 1 where key j is padding
    masked = (future.unsqueeze(0) + padded).clamp(0.0, 1.0)
    return masked * MASKED_BIAS


def last_valid(h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Token of the highest valid frame index per batch row, as a one-hot weighted sum over T
    (one-hot built arithmetically, see :func:`attention_bias`)."""
    t = mask.shape[1]
    ar = torch.arange(t, device=mask.device).to(mask.dtype)
    last = (mask * ar.unsqueeze(0)).amax(dim=1, keepdim=True)  # [B,1]
    onehot = (1.0 - (ar.unsqueeze(0) - last).abs()).clamp(0.0, 1.0)  # [B,T]
    return (h * onehot.unsqueeze(-1)).sum(dim=1)


class ObservationEncoder(nn.Module):
    """images [B,T,4,128,128], coords [B,T,2], mask [B,T] → z_ctx [B,d_model]."""

    def __init__(self, arch: Architecture, dropout: float = TRAIN_DROPOUT) -> None:
        super().__init__()
        self.arch = arch
        ch, st = arch.cnn_channels, arch.cnn_strides
        self.cnn = nn.ModuleList(ConvBN(ch[i], ch[i + 1], st[i]) for i in range(len(st)))
        self.cnn_proj = nn.Linear(ch[-1], arch.cnn_feat)
        self.coord_obs = CoordEncoder(arch.coord_freqs, arch.coord_hidden, arch.coord_out)
        self.obs_proj = nn.Linear(arch.cnn_feat + arch.coord_out, arch.d_model)
        self.pos_table = nn.Parameter(torch.randn(arch.max_len, arch.d_model) * 0.02)
        self.layers = nn.ModuleList(
            EncoderLayer(arch.d_model, arch.n_heads, arch.d_ff, dropout) for _ in range(arch.n_layers)
        )
        self.final_norm = nn.LayerNorm(arch.d_model, eps=NORM_EPS)

    @torch.no_grad()
    def init_layers_like_release(self) -> None:
        """Training initialisation of the Transformer (method.md §5): layer 0's attention
        gets a Xavier-uniform in-projection and zero biases, then every layer becomes a copy
        of layer 0. Called by the trainer after construction, so that constructing a model
        draws the same random numbers as before (the golden bundles depend on it)."""
        first = self.layers[0]
        first.attn.reset_like_release()
        state = first.state_dict()
        for layer in self.layers[1:]:
            layer.load_state_dict(state)

    def frame_features(self, frames: torch.Tensor) -> torch.Tensor:
        """[N,4,H,W] → [N,cnn_feat]: convolutions, global average pool, projection."""
        x = frames
        for conv in self.cnn:
            x = conv(x)
        return self.cnn_proj(x.mean(dim=(2, 3)))

    def cnn_features(self, images: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, t = images.shape[0], images.shape[1]
        frames = images.flatten(0, 1)
        if self.training:
            # Pack the valid frames so BatchNorm statistics exclude padding.
            valid = mask.flatten() > 0.5
            feat = frames.new_zeros(frames.shape[0], self.arch.cnn_feat)
            feat[valid] = self.frame_features(frames[valid])
        else:
            feat = self.frame_features(frames)
        return feat.reshape(b, t, self.arch.cnn_feat)

    def frame_outputs(
        self,
        images: torch.Tensor,
        coords: torch.Tensor,
        mask: torch.Tensor,
        frame_index: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Per-frame outputs after the final LayerNorm, [B,T,d_model]. With the causal mask,
        frame t depends only on frames 0..t.

        ``frame_index`` [B,T] (int64, optional) is the position-embedding row of each input
        frame: the video-frame index of observation-subsampled (strided) frames packed
        densely (data-format.md §4). Without it row t is used for input t — which is also
        how a strided observation runs through the exported graph: every frame at its own
        index, the frames the stride drops marked 0 in ``mask`` (padding is a key mask, so
        it may have holes)."""
        t = images.shape[1]
        if not torch.compiler.is_exporting():
            check_input_shapes(images, coords, mask)
        if not torch.compiler.is_exporting() and t > self.arch.max_len:
            raise ValueError(f"{t} observed frames exceed the position table ({self.arch.max_len})")
        feat = self.cnn_features(images, mask)
        return self.temporal_outputs(feat, coords, mask, frame_index)

    def temporal_outputs(
        self,
        feat: torch.Tensor,
        coords: torch.Tensor,
        mask: torch.Tensor,
        frame_index: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Everything after the CNN: per-frame CNN features [B,T,cnn_feat] → [B,T,d_model].
        The trainer calls it with features of packed valid frames (zeros on padding)."""
        t = feat.shape[1]
        h = self.obs_proj(torch.cat([feat, self.coord_obs(coords)], dim=-1))
        if frame_index is None:
            h = h + self.pos_table[:t].unsqueeze(0)
        else:
            if not torch.compiler.is_exporting():
                check_frame_index(frame_index, mask, self.arch.max_len)
            h = h + self.pos_table[frame_index]
        bias = attention_bias(mask)
        for layer in self.layers:
            h = layer(h, bias)
        return self.final_norm(h)

    def forward(
        self,
        images: torch.Tensor,
        coords: torch.Tensor,
        mask: torch.Tensor,
        frame_index: torch.Tensor | None = None,
    ) -> torch.Tensor:
        return last_valid(self.frame_outputs(images, coords, mask, frame_index), mask)


def step_input(k, n_pred, step_inputs: int = 1) -> torch.Tensor:
    """The policy's step input for prediction step ``k`` of ``n_pred`` — the one definition
    that batches, validation and reference rollouts, distillation and exports share.

    ``k`` and ``n_pred`` are integers or tensors that broadcast together (shape ``S``); the
    result is f32 ``[*S, step_inputs]``: width 1 ``[k/n_pred]`` (method.md §5, f32(k) /
    f32(n_pred), what every runtime computes), width 3 ``[k/n_pred, (k+1)/n_pred,
    n_pred/ν]`` with ν = :data:`config.HORIZON_SCALE` = 64 frames (§8.3: the horizon in
    the state; core's ``step_input`` module computes the same values in every runtime)."""
    if step_inputs not in STEP_INPUTS:
        raise ValueError(f"step_inputs must be one of {STEP_INPUTS}, not {step_inputs}")
    device = next((x.device for x in (k, n_pred) if isinstance(x, torch.Tensor)), None)
    kf = torch.as_tensor(k, device=device).to(torch.float32)
    nf = torch.as_tensor(n_pred, device=device).to(torch.float32)
    kf, nf = torch.broadcast_tensors(kf, nf)
    cols = [kf / nf]
    if step_inputs == 3:
        cols += [(kf + 1.0) / nf, nf / HORIZON_SCALE]
    return torch.stack(cols, dim=-1)


def step_inputs_of(policy) -> int:
    """The step-input width a policy expects (``policy.arch.step_inputs``; 1 for a callable
    without an architecture, e.g. a test stand-in)."""
    arch = getattr(policy, "arch", None)
    return int(getattr(arch, "step_inputs", 1))


class Policy(nn.Module):
    """z_ctx [B,D], pos [B,2], goal [B,2], step [B,step_inputs] → logits [B,9], magnitude
    [B,1]. The step input (:func:`step_input`; ONNX name ``step_ratio``) is ``[k/n_pred]``
    for ``arch.step_inputs = 1`` (the method's), with the horizon for 3."""

    def __init__(self, arch: Architecture, delta_max: float) -> None:
        super().__init__()
        self.arch = arch
        self.delta_max = float(delta_max)
        mk = lambda: CoordEncoder(arch.coord_freqs, arch.coord_hidden, arch.coord_out)  # noqa: E731
        self.coord_pos = mk()
        self.coord_guid = mk()
        self.coord_rel = mk()
        self.step = nn.Linear(arch.step_inputs, arch.step_dim)
        self.dir_head = MLP([arch.d_state, *arch.dir_hidden, N_ACTIONS])
        self.mag_head = MLP([arch.d_state, *arch.mag_hidden, 1])

    def state(self, z_ctx, pos, goal, step_ratio) -> torch.Tensor:
        return torch.cat(
            [
                z_ctx,
                self.coord_pos(pos),
                self.coord_guid(goal),
                self.coord_rel(goal - pos),
                F.relu(self.step(step_ratio)),
            ],
            dim=-1,
        )

    def heads(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.dir_head(state)
        magnitude = torch.sigmoid(self.mag_head(state)) * self.delta_max
        return logits, magnitude

    def forward(self, z_ctx, pos, goal, step_ratio):
        return self.heads(self.state(z_ctx, pos, goal, step_ratio))


class Critic(nn.Module):
    """Training only: Linear, LayerNorm, ReLU, Linear, LayerNorm, ReLU, Linear(→9)."""

    def __init__(self, d_state: int, hidden: int) -> None:
        super().__init__()
        self.l0 = nn.Linear(d_state, hidden)
        self.n0 = nn.LayerNorm(hidden, eps=NORM_EPS)
        self.l1 = nn.Linear(hidden, hidden)
        self.n1 = nn.LayerNorm(hidden, eps=NORM_EPS)
        self.l2 = nn.Linear(hidden, N_ACTIONS)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.n0(self.l0(state)))
        x = F.relu(self.n1(self.l1(x)))
        return self.l2(x)


class SutureFormer(nn.Module):
    """The whole family member: encoder, policy (direction + magnitude heads), twin critics."""

    def __init__(self, arch: Architecture, delta_max: float, dropout: float = TRAIN_DROPOUT) -> None:
        super().__init__()
        self.arch = arch
        self.encoder = ObservationEncoder(arch, dropout)
        self.policy = Policy(arch, delta_max)
        self.critic1 = Critic(arch.d_state, arch.critic_hidden)
        self.critic2 = Critic(arch.d_state, arch.critic_hidden)

    def forward(self, images, coords, mask, pos, goal, step_ratio):
        z = self.encoder(images, coords, mask)
        return self.policy(z, pos, goal, step_ratio)


def fold_batchnorm(model: nn.Module) -> nn.Module:
    """Fold every ConvBN of `model` in place (eval-mode semantics) and return it."""
    for m in model.modules():
        if isinstance(m, ConvBN):
            m.fold()
    return model


def bundle_state(model: SutureFormer) -> dict[str, torch.Tensor]:
    """The runtime tensors of a folded model, named as in WEIGHTS.md (critics excluded)."""
    for m in model.modules():
        if isinstance(m, ConvBN) and m.bn is not None:
            raise ValueError("fold_batchnorm first")
    out: dict[str, torch.Tensor] = {}
    for part in (model.encoder, model.policy):
        for k, v in part.state_dict().items():
            if k in out:
                raise AssertionError(f"duplicate tensor name {k}")
            out[k] = v.detach().to(torch.float32).contiguous()
    return out


def load_bundle_state(model: SutureFormer, tensors: dict[str, torch.Tensor]) -> SutureFormer:
    """Load runtime tensors (e.g. from weights.safetensors) into a folded model."""
    fold_batchnorm(model)
    enc = {k: v for k, v in tensors.items() if k in model.encoder.state_dict()}
    pol = {k: v for k, v in tensors.items() if k in model.policy.state_dict()}
    if len(enc) + len(pol) != len(tensors):
        raise KeyError("unknown tensor names in bundle")
    model.encoder.load_state_dict(enc, strict=True)
    model.policy.load_state_dict(pol, strict=True)
    return model


def check_input_shapes(images, coords, mask) -> None:
    if images.ndim != 5 or images.shape[2:] != (4, CROP_SIZE, CROP_SIZE):
        raise ValueError(f"images must be [B,T,4,{CROP_SIZE},{CROP_SIZE}], got {tuple(images.shape)}")
    if coords.shape != (*images.shape[:2], 2) or mask.shape != images.shape[:2]:
        raise ValueError("coords must be [B,T,2] and mask [B,T]")


def check_frame_index(frame_index: torch.Tensor, mask: torch.Tensor, max_len: int) -> None:
    """Position rows must be int64 [B,T] inside the table (padding included: use row 0)."""
    if frame_index.shape != mask.shape or frame_index.dtype != torch.int64:
        raise ValueError(f"frame_index must be int64 {tuple(mask.shape)}, got "
                         f"{frame_index.dtype} {tuple(frame_index.shape)}")
    if frame_index.numel() and (int(frame_index.min()) < 0 or int(frame_index.max()) >= max_len):
        raise ValueError(f"frame indices {int(frame_index.min())}..{int(frame_index.max())} "
                         f"outside the position table ({max_len} rows)")
