"""Warm start: a run's encoder and policy begin from another bundle's weights.

A bundle holds BatchNorm *folded* into the convolutions (``conv(x) + b``), while training
needs the unfolded form (``BN(conv(x))``). :func:`warm_start` copies every folded
convolution weight ``W`` as it is and re-derives each BatchNorm from the training frames:
with ``y = W * x`` the layer's pre-bias output over a fixed set of frames (mean ``mu``,
biased variance ``var`` per channel), it sets

    running_mean = mu,  running_var = var,  gamma = sqrt(var + eps),  beta = b + mu,

so that in eval mode the unfolded layer computes ``y + b`` exactly (the bundle's
function), and in training mode, where BatchNorm normalises by the batch's own
statistics, it computes ``y + b`` on a batch whose statistics are those frames'. The rest
of the encoder and the policy (both heads) are copied; the twin critics are not in a
bundle and keep their fresh initialisation. The architecture must equal the run's.

Used by the ``init_bundle`` preset value (trainconfig.py); the bundle's manifest hashes
are verified first, and its name and weights SHA-256 enter the run's training record.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F

from .bundle import bundle_path, load_bundle_model
from .model import SutureFormer


class WarmStartError(RuntimeError):
    """A bundle that cannot start this run (message says which file and why)."""


def load_folded(path: str | Path) -> tuple[SutureFormer, dict]:
    """The bundle at ``path`` (`bundle_path`; hashes verified) as a folded model, and its
    provenance for the training record."""
    p = bundle_path(path)
    try:
        model, man = load_bundle_model(p)
    except (OSError, ValueError, KeyError) as e:
        raise WarmStartError(f"init bundle {p}: {e}") from e
    info = {"path": str(path), "name": man.get("name", ""), "setting": man.get("setting", ""),
            "weights_sha256": man["files"]["weights.safetensors"]["sha256"]}
    return model, info


@torch.no_grad()
def warm_start(model: SutureFormer, folded: SutureFormer, frames: torch.Tensor) -> None:
    """Set `model` (unfolded, as built for training) to the folded model's function;
    `frames` [N,4,S,S] give each BatchNorm its statistics (module docstring)."""
    if model.arch != folded.arch:
        diff = sorted(k for k in vars(model.arch) if getattr(model.arch, k) != getattr(folded.arch, k))
        raise WarmStartError(f"init bundle's architecture differs from the run's in {diff}")
    if frames.ndim != 4 or frames.shape[0] < 2:
        raise WarmStartError(f"warm start needs >= 2 frames [N,4,S,S], got {tuple(frames.shape)}")
    x = frames.float()
    for i, (dst, src) in enumerate(zip(model.encoder.cnn, folded.encoder.cnn)):
        if dst.bn is None or src.bn is not None or src.bias is None:
            raise WarmStartError(f"convolution {i}: expected an unfolded run model and a folded bundle")
        y = F.conv2d(x, src.weight, None, stride=src.stride, padding=1)
        mu = y.mean(dim=(0, 2, 3))
        var = y.var(dim=(0, 2, 3), unbiased=False)
        dst.weight.copy_(src.weight)
        dst.bn.running_mean.copy_(mu)
        dst.bn.running_var.copy_(var)
        dst.bn.weight.copy_(torch.sqrt(var + dst.bn.eps))
        dst.bn.bias.copy_(src.bias + mu)
        x = F.relu(y + src.bias[None, :, None, None])
    cnn_keys = {k for k in folded.encoder.state_dict() if k.startswith("cnn.")}
    rest = {k: v for k, v in folded.encoder.state_dict().items() if k not in cnn_keys}
    missing, unexpected = model.encoder.load_state_dict(rest, strict=False)
    if unexpected or any(not k.startswith("cnn.") for k in missing):
        raise WarmStartError(f"encoder tensors do not match: missing {missing}, unexpected {unexpected}")
    model.policy.load_state_dict(folded.policy.state_dict(), strict=True)
