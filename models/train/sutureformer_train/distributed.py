"""Multi-process training with PyTorch's DistributedDataParallel (torchrun).

``torchrun --nproc_per_node=N models/train/train.py ...`` starts N processes; each
takes every N-th trajectory of each global batch (the batches, augmentations and policy
subsets are drawn for the whole global batch on every process, so they equal the
one-process run's), losses are sums over the local share divided by the global counts,
and DDP's gradient averaging is undone by a factor N, so the gradients are those of the
global batch. BatchNorm statistics must also be global: on CUDA with
``nn.SyncBatchNorm``; on CPU (gloo), where ``nn.SyncBatchNorm`` is not supported,
:class:`GlobalBatchNorm2d` all-reduces the per-channel sums through the autograd-aware
``torch.distributed.nn.functional.all_reduce``. Dropout masks are per process, so runs
with dropout agree in distribution only; with dropout 0 a DDP run equals the
one-process run up to float rounding (tested on CPU with 2 processes).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    """This process's place in the run (world 1 = no distribution)."""

    world: int = 1
    rank: int = 0
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_from_env(cuda: bool) -> DistInfo:
    """Join the process group torchrun describes (WORLD_SIZE > 1), else a single process."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    return DistInfo(world, dist.get_rank(), int(os.environ.get("LOCAL_RANK", "0")))


def distributed() -> bool:
    """Whether this process is one of several in a process group."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


class GlobalBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics cover the batches of all processes (CPU
    replacement of ``nn.SyncBatchNorm``; same parameters, buffers and state-dict names).
    Outside training or a process group it is ``nn.BatchNorm2d``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and distributed()):
            return super().forward(x)
        # The autograd-aware all-reduce (its backward all-reduces the gradient); torch 2.15
        # marks it deprecated in favour of functional collectives without autograd.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            from torch.distributed.nn.functional import all_reduce

            c = x.shape[1]
            local = torch.cat([x.sum(dim=(0, 2, 3)), (x * x).sum(dim=(0, 2, 3)),
                               x.new_tensor([x.numel() // c])])
            stats = all_reduce(local)
        n = stats[-1]
        mean = stats[:c] / n
        var = (stats[c:2 * c] / n - mean * mean).clamp(min=0.0)
        with torch.no_grad():
            m = self.momentum if self.momentum is not None else 0.1
            self.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
            self.running_var.mul_(1 - m).add_(var.detach() * (n / (n - 1)), alpha=m)
            self.num_batches_tracked.add_(1)
        shape = (1, c, 1, 1)
        y = (x - mean.view(shape)) * torch.rsqrt(var + self.eps).view(shape)
        return y * self.weight.view(shape) + self.bias.view(shape)


def globalise_batchnorm(module: nn.Module, cuda: bool) -> nn.Module:
    """Replace every BatchNorm2d of `module` in place by a synchronised one."""
    if cuda:
        return nn.SyncBatchNorm.convert_sync_batchnorm(module)
    for name, child in module.named_children():
        if type(child) is nn.BatchNorm2d:
            g = GlobalBatchNorm2d(child.num_features, child.eps, child.momentum, child.affine,
                                  child.track_running_stats)
            g.load_state_dict(child.state_dict())
            setattr(module, name, g)
        else:
            globalise_batchnorm(child, cuda)
    return module


def all_reduce_sum(values: dict[str, float], device) -> dict[str, float]:
    """Sum scalars over all processes (for the log)."""
    if not distributed() or not values:
        return values
    keys = sorted(values)
    t = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t)
    return dict(zip(keys, t.tolist()))
