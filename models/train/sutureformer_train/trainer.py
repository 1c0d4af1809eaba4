"""Offline discrete CQL training (method.md §8) on `prepare` shards.

One run = one output folder::

    RUN/config.json       the resolved configuration (every value)
    RUN/log.csv           one row per epoch: losses, learning rates, validation ADE/FDE/FD
    RUN/checkpoint.pt     every `checkpoint_every` epochs and at the end (resume point)
    RUN/bundle/           the best model (strictly lowest validation keyframe ADE) as a
                          model bundle; model.json's `training` holds the configuration

Per batch (§8.2): one encoder forward over the packed valid frames (the CNN never runs
on padding), states of every transition; the critic step (twin critics on detached
states, one joint gradient clip, Polyak update of the targets) with `V(s')` from the
direction head before this batch's actor update; then one backward pass of the actor,
BC and magnitude losses against the just-updated critics, on a random subset of at most
`policy_subset` transitions, each of the encoder / actor / magnitude groups clipped and
stepped by its own Adam.

Randomness is drawn from generators seeded by ``(seed, epoch)`` at the start of every
epoch (batch order, augmentations, policy subsets, dropout), so a run resumed from an
epoch checkpoint is bit-identical to an uninterrupted one on the same machine.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import cql
from .bundle import write_bundle
from .config import N_ACTIONS, ModelSpec
from .distributed import DistInfo, all_reduce_sum, globalise_batchnorm, init_from_env
from .metrics import mean_scores, trajectory_scores
from .model import SutureFormer, last_valid
from .reference import ACTION_VECTORS
from .shards import SplitData, ShardError
from .trainconfig import TrainConfig, config_from_dict

CHECKPOINT_FORMAT = 1
LOG_COLUMNS = [
    "epoch", "steps", "seconds", "lr_encoder", "lr_actor", "lr_critic", "lr_magnitude",
    "critic_loss", "critic_td", "cql_penalty", "q_mean", "policy_loss", "bc_loss", "mag_loss",
    "actor_loss", "oracle_fraction", "val_ade", "val_fde", "val_fd", "val_n", "best",
]
GROUPS = ("encoder", "actor", "critic", "magnitude")


class TrainError(RuntimeError):
    """A run that cannot start or continue (message says what and where)."""


# ----------------------------------------------------------------------------- data


@dataclass
class Prepared:
    """A split plus the per-transition n-step tables (pure functions of reward/done/γ)."""

    data: SplitData
    offsets: np.ndarray  # [N+1] transitions of trajectory i
    R: np.ndarray
    done_n: np.ndarray
    next_local: np.ndarray  # step index k' within the trajectory, -1 when done
    discount: np.ndarray


def prepare_split(data: SplitData, cfg: TrainConfig) -> Prepared:
    counts = [t.n_pred for t in data.trajectories]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    reward = np.concatenate([np.asarray(data.pred(i, "reward")) for i in range(len(data))])
    done = np.concatenate([np.asarray(data.pred(i, "done")) for i in range(len(data))])
    R, done_n, nxt, disc = cql.nstep_returns(reward, done, offsets, cfg.gamma, cfg.n_step)
    traj = np.repeat(np.arange(len(data)), counts)
    local = np.where(nxt >= 0, nxt - offsets[traj], -1)
    return Prepared(data, offsets, R, done_n, local, disc)


def open_split(root: Path, cfg: TrainConfig, split: str) -> SplitData:
    folder = Path(root) / f"{cfg.setting}-{cfg.guidance_mode}" / split
    data = SplitData(folder)
    if data.setting != cfg.setting or data.guidance_mode != cfg.guidance_mode:
        raise TrainError(f"{folder}: shards are {data.setting}/{data.guidance_mode}, the "
                         f"configuration wants {cfg.setting}/{cfg.guidance_mode}")
    if data.obs_stride != cfg.obs_stride:
        raise TrainError(f"{folder}: shards have obs_stride {data.obs_stride}, the configuration "
                         f"wants {cfg.obs_stride} (sutureformer prepare --obs-stride)")
    if data.crop != 128:
        raise TrainError(f"{folder}: crop {data.crop}; the model contract fixes 128")
    return data


def buckets_batches(lengths: np.ndarray, n_buckets: int, batch_size: int,
                    rng: np.random.Generator) -> list[np.ndarray]:
    """§8/§8.2: sort by length (stable), buckets of max(1, N // n_buckets), shuffle within
    each bucket, cut into batches keeping incomplete last ones, shuffle all batches."""
    order = np.argsort(lengths, kind="stable")
    size = max(1, len(order) // n_buckets)
    batches = []
    for start in range(0, len(order), size):
        bucket = rng.permutation(order[start:start + size])
        batches += [bucket[i:i + batch_size] for i in range(0, len(bucket), batch_size)]
    perm = rng.permutation(len(batches))
    return [batches[i] for i in perm]


@dataclass
class Batch:
    """Tensors of one batch. Frames are packed (valid frames only)."""

    frames: torch.Tensor      # [Nv,4,S,S] f32
    pack_index: torch.Tensor  # [Nv] positions of the valid frames in the flattened [B*T]
    coords: torch.Tensor      # [B,T,2] encoder coordinates (jittered in training)
    mask: torch.Tensor        # [B,T]
    frame_index: torch.Tensor  # [B,T] int64
    row: torch.Tensor         # [M] batch row of each transition
    pos: torch.Tensor         # [M,2] p_k
    goal: torch.Tensor        # [M,2] g_k
    ratio: torch.Tensor       # [M,1] k / n_pred
    action: torch.Tensor      # [M] expert action
    mag: torch.Tensor         # [M,1] expert magnitude
    R: torch.Tensor
    done: torch.Tensor
    discount: torch.Tensor
    next: torch.Tensor        # [M] transition index of s' in this batch, -1 when done
    tglobal: torch.Tensor     # [M] index of each transition in the global batch
    m_global: torch.Tensor    # () transitions in the global batch (all processes)

    def to(self, device) -> "Batch":
        return Batch(**{f.name: getattr(self, f.name).to(device) for f in dataclasses.fields(self)})


def oracle_fraction(cfg: TrainConfig, epoch: int) -> float:
    """Share of samples with oracle guidance: 1 for `oracle`, the annealed mixture else."""
    if cfg.guidance_kind == "oracle":
        return 1.0
    if cfg.oracle_mix <= 0.0:
        return 0.0
    return cfg.oracle_mix * max(0.0, 1.0 - epoch / max(1, cfg.oracle_mix_epochs))


def make_batch(p: Prepared, rows: np.ndarray, cfg: TrainConfig, rng: np.random.Generator | None,
               oracle_frac: float, guidance: str, share: tuple[int, int] = (0, 1)) -> Batch:
    """Gather trajectories `rows` into a batch; with `rng` the four augmentations of §8
    are applied in the order of §8.2 (jitter, brightness, temporal dropout; guidance
    noise), without it (validation) nothing is. ``share = (rank, world)``: materialise
    only rows ``rank::world`` of the global batch; the random draws are made for every
    row, so each process's share equals that part of the one-process batch."""
    d = p.data
    rank, world = share
    frames, coords, findex, n_kept = [], [], [], []
    trans = {k: [] for k in ("row", "pos", "goal", "ratio", "action", "mag", "R", "done",
                             "discount", "next", "tglobal")}
    m_global = m_local = 0
    for pos_in_batch, i in enumerate(rows):
        i = int(i)
        c = np.asarray(d.obs(i, "obs_coords"), np.float32)
        n_pred = d.trajectories[i].n_pred
        keep = np.arange(len(c))
        jitter = shift = None
        if rng is not None:
            if cfg.coord_jitter > 0:
                jitter = rng.normal(0.0, cfg.coord_jitter, size=c.shape).astype(np.float32)
            if cfg.brightness > 0:
                shift = np.float32(rng.uniform(-cfg.brightness, cfg.brightness))
            if len(c) >= cfg.temporal_dropout_min_obs and rng.random() < cfg.temporal_dropout:
                drop = int(rng.integers(1, len(c) - 1))  # 1..n_obs-2: never the last frame
                keep = np.delete(keep, drop)
        # §8.1: oracle g_k = p*_k; matched: the extrapolator's guidance (the mixture
        # variant swaps in oracle guidance for a share of the samples).
        oracle = guidance == "oracle" or (
            rng is not None and oracle_frac > 0.0 and rng.random() < oracle_frac)
        noise = None
        if rng is not None and cfg.guidance_noise_std > 0 and rng.random() < cfg.guidance_noise_fraction:
            noise = rng.normal(0.0, cfg.guidance_noise_std, (n_pred, 2))
        first = m_global
        m_global += n_pred
        if pos_in_batch % world != rank:
            continue
        b = len(n_kept)
        img = torch.from_numpy(np.asarray(d.obs(i, "obs_crops"))[keep].astype(np.float32)) / 255.0
        if shift is not None:
            img[:, :3] = (img[:, :3] + shift).clamp(0.0, 1.0)
        if not cfg.vision:
            img[:, :3] = 0.0
        enc_c = c if jitter is None else c + jitter
        frames.append(img)
        coords.append(torch.from_numpy(np.ascontiguousarray(enc_c[keep])))
        findex.append(torch.from_numpy(np.ascontiguousarray(d.frame_index(i)[keep])))
        n_kept.append(len(keep))
        # Transitions (teacher forcing). p_0 = the last kept observed point (never dropped).
        gt = np.asarray(d.pred(i, "pred_coords"), np.float32)
        pos = np.concatenate([c[keep[-1]][None], gt[:-1]], axis=0)
        goal = gt.copy() if oracle else np.array(d.guidance(i, guidance), np.float32)
        if noise is not None:
            goal = np.clip(goal + noise, 0.0, 1.0)
        a, e = p.offsets[i], p.offsets[i + 1]
        nl = p.next_local[a:e]
        trans["row"].append(np.full(n_pred, b, np.int64))
        trans["pos"].append(pos)
        trans["goal"].append(goal.astype(np.float32))
        trans["ratio"].append((np.arange(n_pred, dtype=np.float32) / np.float32(n_pred))[:, None])
        trans["action"].append(np.asarray(d.pred(i, "expert_action"), np.int64))
        trans["mag"].append(np.asarray(d.pred(i, "expert_mag"), np.float32)[:, None])
        trans["R"].append(p.R[a:e])
        trans["done"].append(p.done_n[a:e])
        trans["discount"].append(p.discount[a:e])
        trans["next"].append(np.where(nl >= 0, nl + m_local, -1))
        trans["tglobal"].append(np.arange(first, first + n_pred, dtype=np.int64))
        m_local += n_pred
    b_n, t_max = len(n_kept), max(n_kept, default=1)
    coords_p = torch.zeros(b_n, t_max, 2)
    mask = torch.zeros(b_n, t_max)
    fi_p = torch.zeros(b_n, t_max, dtype=torch.int64)
    pack = [torch.zeros(0, dtype=torch.int64)]
    for b, n in enumerate(n_kept):
        coords_p[b, :n] = coords[b]
        mask[b, :n] = 1.0
        fi_p[b, :n] = findex[b]
        pack.append(torch.arange(n) + b * t_max)
    empty = {"row": np.int64, "action": np.int64, "next": np.int64, "tglobal": np.int64}
    widths = {"pos": (2,), "goal": (2,), "ratio": (1,), "mag": (1,)}
    cat = {k: torch.from_numpy(np.concatenate(v) if v else
                               np.zeros((0, *widths.get(k, ())), empty.get(k, np.float32)))
           for k, v in trans.items()}
    crop = d.crop
    return Batch(
        frames=torch.cat(frames) if frames else torch.zeros(0, 4, crop, crop),
        pack_index=torch.cat(pack), coords=coords_p, mask=mask,
        frame_index=fi_p, row=cat["row"], pos=cat["pos"].float(), goal=cat["goal"].float(),
        ratio=cat["ratio"].float(), action=cat["action"], mag=cat["mag"].float(),
        R=cat["R"].float(), done=cat["done"].float(), discount=cat["discount"].float(),
        next=cat["next"], tglobal=cat["tglobal"], m_global=torch.tensor(m_global),
    )


# ----------------------------------------------------------------------------- model


def encode(model: SutureFormer, batch: Batch) -> torch.Tensor:
    """z_ctx [B,D]: the CNN on the packed valid frames only, then the temporal part."""
    enc = model.encoder
    b, t = batch.mask.shape
    feat_valid = enc.frame_features(batch.frames)
    f = feat_valid.shape[1]
    feat = feat_valid.new_zeros(b * t, f).index_copy(0, batch.pack_index, feat_valid).reshape(b, t, f)
    h = enc.temporal_outputs(feat, batch.coords, batch.mask, batch.frame_index)
    return last_valid(h, batch.mask)


def build_model(cfg: TrainConfig) -> SutureFormer:
    """Seeded model with the release's Transformer initialisation (method.md §5)."""
    torch.manual_seed(cfg.seed)
    model = SutureFormer(cfg.architecture(), cfg.delta_max, dropout=cfg.dropout)
    model.encoder.init_layers_like_release()
    if not cfg.vision:
        zero_rgb_weights(model)
    return model


@torch.no_grad()
def zero_rgb_weights(model: SutureFormer) -> None:
    """`no-vision`: the first convolution ignores the RGB channels in every runtime."""
    model.encoder.cnn[0].weight[:, :3] = 0.0


def param_groups(model: SutureFormer) -> dict[str, list[torch.nn.Parameter]]:
    """encoder, actor (state encoder + direction head), critic (both), magnitude."""
    pol = model.policy
    groups = {
        "encoder": list(model.encoder.parameters()),
        "actor": [p for n, p in pol.named_parameters() if not n.startswith("mag_head.")],
        "critic": list(model.critic1.parameters()) + list(model.critic2.parameters()),
        "magnitude": list(pol.mag_head.parameters()),
    }
    seen = [id(p) for ps in groups.values() for p in ps]
    if len(seen) != len(set(seen)) or len(seen) != len(list(model.parameters())):
        raise AssertionError("parameter groups must partition the model")
    return groups


def lr_factor(cfg: TrainConfig, epoch: int) -> float:
    """Cosine per epoch from 1 at epoch 0 toward `lr_final_fraction` at `epochs`."""
    f = cfg.lr_final_fraction
    return f + (1.0 - f) * 0.5 * (1.0 + math.cos(math.pi * epoch / cfg.epochs))


def base_lr(cfg: TrainConfig) -> dict[str, float]:
    return {"encoder": cfg.lr_encoder, "actor": cfg.lr_actor, "critic": cfg.lr_critic,
            "magnitude": cfg.lr_magnitude}


class ActorNet(torch.nn.Module):
    """Encoder + policy as one module (what DDP wraps): states of every transition and the
    heads on the selected (policy-subset) ones."""

    def __init__(self, model: SutureFormer) -> None:
        super().__init__()
        self.encoder, self.policy = model.encoder, model.policy
        self._model = [model]  # not a submodule: the critics are not part of this module

    def forward(self, batch: Batch, sel: torch.Tensor):
        z = encode(self._model[0], batch)
        state = self.policy.state(z[batch.row], batch.pos, batch.goal, batch.ratio)
        logits, magnitude = self.policy.heads(state[sel])
        return state, logits, magnitude


class CriticNet(torch.nn.Module):
    """The twin critics as one module (what DDP wraps)."""

    def __init__(self, model: SutureFormer) -> None:
        super().__init__()
        self.critic1, self.critic2 = model.critic1, model.critic2

    def forward(self, state: torch.Tensor):
        return self.critic1(state), self.critic2(state)


class Learner:
    """Model, target critics and the four optimisers; one `step` per batch. With a
    process group (torchrun) the encoder+policy and the critics are DDP-wrapped."""

    def __init__(self, cfg: TrainConfig, device: torch.device, dist_info: DistInfo = DistInfo()) -> None:
        self.cfg = cfg
        self.device = device
        self.dist = dist_info
        model = build_model(cfg)
        if dist_info.world > 1:
            globalise_batchnorm(model, device.type == "cuda")
        self.model = model.to(device)
        self.target1 = copy.deepcopy(self.model.critic1).requires_grad_(False)
        self.target2 = copy.deepcopy(self.model.critic2).requires_grad_(False)
        self.groups = param_groups(self.model)
        self.opt = {g: torch.optim.Adam(ps, lr=base_lr(cfg)[g]) for g, ps in self.groups.items()}
        self.actor_net: torch.nn.Module = ActorNet(self.model)
        self.critic_net: torch.nn.Module = CriticNet(self.model)
        if dist_info.world > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP

            ids = [device.index] if device.type == "cuda" else None
            self.actor_net = DDP(self.actor_net, device_ids=ids, broadcast_buffers=False)
            self.critic_net = DDP(self.critic_net, device_ids=ids, broadcast_buffers=False)

    def set_epoch_lr(self, epoch: int) -> dict[str, float]:
        lrs = {g: lr * lr_factor(self.cfg, epoch) for g, lr in base_lr(self.cfg).items()}
        for g, opt in self.opt.items():
            for pg in opt.param_groups:
                pg["lr"] = lrs[g]
        return lrs

    def step(self, batch: Batch, rng: np.random.Generator) -> dict[str, float]:
        """One batch (§8.2). Returned losses are this process's share of the global means
        (sum them over processes, see distributed.all_reduce_sum)."""
        cfg, model = self.cfg, self.model
        model.train()
        m_g = int(batch.m_global)
        if m_g > cfg.policy_subset:  # one global subset, drawn identically by every process
            chosen = np.sort(rng.permutation(m_g)[:cfg.policy_subset])
            sel = torch.from_numpy(np.isin(batch.tglobal.cpu().numpy(), chosen)).to(self.device)
            s_g = cfg.policy_subset
        else:
            sel = torch.ones(batch.row.shape[0], dtype=torch.bool, device=self.device)
            s_g = m_g
        state, logits, magnitude = self.actor_net(batch, sel)
        s_det = state.detach()
        out: dict[str, float] = {}
        if cfg.policy_loss:
            out.update(self.critic_step(s_det, batch, m_g))
        bc = F.cross_entropy(logits, batch.action[sel], reduction="sum") / s_g
        mag = F.mse_loss(magnitude, batch.mag[sel], reduction="sum") / s_g
        loss = cfg.lambda_bc * bc + cfg.lambda_mag * mag
        if cfg.policy_loss:
            with torch.no_grad():
                q_min = torch.minimum(model.critic1(s_det[sel]), model.critic2(s_det[sel]))
            pl = cql.actor_loss(logits, q_min, cfg.alpha, count=s_g)
            loss = loss + pl
            out["policy_loss"] = pl.item()
        for g in ("encoder", "actor", "magnitude"):
            self.opt[g].zero_grad(set_to_none=True)
        (loss * self.dist.world).backward()  # DDP averages over processes: undo it
        for g in ("encoder", "actor", "magnitude"):
            torch.nn.utils.clip_grad_norm_(self.groups[g], cfg.grad_clip)
            self.opt[g].step()
        out.update(bc_loss=bc.item(), mag_loss=mag.item(), actor_loss=loss.item())
        return out

    @torch.no_grad()
    def critic_target(self, s_det: torch.Tensor, batch: Batch) -> torch.Tensor:
        """y = R + γ^J (1 - done) V(s'), V from the online direction head and the target
        critics on the state after the n-step window (another transition of the batch)."""
        has_next = batch.next >= 0
        s_next = s_det[batch.next.clamp(min=0)]
        v = cql.soft_value(self.model.policy.dir_head(s_next), self.target1(s_next),
                           self.target2(s_next), self.cfg.alpha)
        v = torch.where(has_next, v, torch.zeros_like(v))
        return cql.critic_target(batch.R, batch.discount, batch.done, v)

    def critic_step(self, s_det: torch.Tensor, batch: Batch, m_g: int) -> dict[str, float]:
        cfg, model = self.cfg, self.model
        y = self.critic_target(s_det, batch)
        q1, q2 = self.critic_net(s_det)
        l1, td1, pen1 = cql.critic_loss(q1, batch.action, y, cfg.alpha_cql, count=m_g)
        l2, td2, pen2 = cql.critic_loss(q2, batch.action, y, cfg.alpha_cql, count=m_g)
        loss = l1 + l2
        self.opt["critic"].zero_grad(set_to_none=True)
        (loss * self.dist.world).backward()
        torch.nn.utils.clip_grad_norm_(self.groups["critic"], cfg.grad_clip)
        self.opt["critic"].step()
        cql.polyak(self.target1, model.critic1, cfg.tau)
        cql.polyak(self.target2, model.critic2, cfg.tau)
        return {"critic_loss": loss.item(), "critic_td": (td1 + td2).item() / 2,
                "cql_penalty": (pen1 + pen2).item() / 2,
                "q_mean": ((q1.sum() + q2.sum()) / (2 * N_ACTIONS * m_g)).item()}

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "target1": self.target1.state_dict(),
                "target2": self.target2.state_dict(),
                "opt": {g: o.state_dict() for g, o in self.opt.items()}}

    def load_state_dict(self, sd: dict) -> None:
        self.model.load_state_dict(sd["model"])
        self.target1.load_state_dict(sd["target1"])
        self.target2.load_state_dict(sd["target2"])
        for g, o in self.opt.items():
            o.load_state_dict(sd["opt"][g])


# ----------------------------------------------------------------------------- validation


@torch.no_grad()
def rollout_ragged(policy, z_ctx: torch.Tensor, p0: torch.Tensor, guidance: torch.Tensor,
                   n_pred: torch.Tensor) -> torch.Tensor:
    """method.md §6 for a batch of different lengths: row b runs n_pred[b] steps with
    step_ratio f32(k)/f32(n_pred[b]) (as reference.rollout); later steps are ignored."""
    u = torch.from_numpy(ACTION_VECTORS).to(z_ctx.device)
    b, p_len, _ = guidance.shape
    p = p0.float()
    n_f = n_pred.to(torch.float32)[:, None]
    out = []
    for k in range(p_len):
        sr = torch.full((b, 1), float(k), device=z_ctx.device) / n_f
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


# ----------------------------------------------------------------------------- run


def _epoch_rng(seed: int, epoch: int) -> np.random.Generator:
    return np.random.default_rng([seed, epoch])


def _atomic_torch_save(obj, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _write_csv(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=LOG_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in LOG_COLUMNS})
    os.replace(tmp, path)


def pick_device(cfg: TrainConfig) -> torch.device:
    if cfg.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise TrainError("device = cuda but no CUDA device is available")
    return torch.device(cfg.device)


def model_spec(cfg: TrainConfig, arch) -> ModelSpec:
    """The bundle's manifest values: setting, guidance mode, extrapolator, obs_stride."""
    return ModelSpec.for_setting(arch, cfg.setting, cfg.guidance_mode,
                                 extrapolator=cfg.extrapolator, obs_stride=cfg.obs_stride)


def train(cfg: TrainConfig | None, data_root: Path, out: Path, resume: bool = False,
          stop_after: int | None = None, log=print, export: bool = True) -> dict:
    """Train (or resume) a run in `out`; returns the summary (best epoch and metrics).
    `stop_after` ends the process after that many completed epochs (a checkpoint is
    written), as an interruption would; resuming continues to `cfg.epochs`. With
    ``resume`` the stored configuration is used (`cfg` may be None; if given it must
    equal the stored one). ``export=False`` skips writing the bundle (tests)."""
    if cfg is None and not resume:
        raise TrainError("a new run needs a configuration")
    out = Path(out)
    cfg_path = out / "config.json"
    if resume:
        if not (out / "checkpoint.pt").is_file():
            raise TrainError(f"{out}: no checkpoint.pt to resume from")
        stored = config_from_dict(json.loads(cfg_path.read_text()))
        if cfg is not None and cfg.to_dict() != stored.to_dict():
            diff = sorted(k for k, v in cfg.to_dict().items() if stored.to_dict()[k] != v)
            raise TrainError(f"{cfg_path}: the run was configured differently ({diff})")
        cfg = stored
    elif (out / "checkpoint.pt").exists():
        raise TrainError(f"{out} already holds a run; resume it or choose another folder")
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True, warn_only=True)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    device = pick_device(cfg)
    di = init_from_env(device.type == "cuda")
    if device.type == "cuda" and di.world > 1:
        device = torch.device("cuda", di.local_rank)
        torch.cuda.set_device(device)
    main = di.main
    if not main:
        log = lambda *_: None  # noqa: E731
    if main:
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            cfg_path.write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    try:
        train_set = prepare_split(open_split(data_root, cfg, "train"), cfg)
        val_set = prepare_split(open_split(data_root, cfg, "val"), cfg)
    except ShardError as e:
        raise TrainError(str(e)) from e
    guidance = "oracle" if cfg.guidance_kind == "oracle" else cfg.matched_extrapolator
    for split in (train_set, val_set):
        for e in {guidance, cfg.extrapolator} - {"oracle"}:
            if not split.data.has_guidance(e):
                raise TrainError(f"{split.data.folder}: shards carry no {e} guidance "
                                 "(data-format.md §4 guidance_<name>)")
    learner = Learner(cfg, device, di)
    best = {"ade": math.inf, "epoch": -1, "model": None, "metrics": None}
    rows: list[dict] = []
    epoch0 = 0
    if resume:
        ck = torch.load(out / "checkpoint.pt", map_location=device, weights_only=False)
        if ck.get("format") != CHECKPOINT_FORMAT:
            raise TrainError(f"{out / 'checkpoint.pt'}: checkpoint format {ck.get('format')}")
        learner.load_state_dict(ck["learner"])
        best, rows, epoch0 = ck["best"], ck["log"], ck["epoch"]
        log(f"resumed {out} after epoch {epoch0}")
    lengths = np.array([t.n_obs + t.n_pred for t in train_set.data.trajectories])

    def checkpoint(epoch_done: int) -> None:
        if not main:
            return
        _atomic_torch_save({"format": CHECKPOINT_FORMAT, "config": cfg.to_dict(), "epoch": epoch_done,
                            "learner": learner.state_dict(), "best": best, "log": rows},
                           out / "checkpoint.pt")

    if main:
        _write_csv(out / "log.csv", rows)
    for epoch in range(epoch0, cfg.epochs):
        t0 = time.perf_counter()
        rng = _epoch_rng(cfg.seed, epoch)
        torch.manual_seed(int(rng.integers(0, 2**62)))
        lrs = learner.set_epoch_lr(epoch)
        frac = oracle_fraction(cfg, epoch)
        sums: dict[str, float] = {}
        batches = buckets_batches(lengths, cfg.buckets, cfg.batch_size, rng)
        for rows_b in batches:
            batch = make_batch(train_set, rows_b, cfg, rng, frac, guidance,
                               (di.rank, di.world)).to(device)
            for k, v in learner.step(batch, rng).items():
                sums[k] = sums.get(k, 0.0) + v
        sums = all_reduce_sum(sums, device)  # each process holds its share of the means
        row = {"epoch": epoch + 1, "steps": len(batches), "oracle_fraction": frac}
        row.update({f"lr_{g}": lrs[g] for g in GROUPS})
        row.update({k: v / len(batches) for k, v in sums.items()})
        if (epoch + 1) % cfg.validate_every == 0 or epoch + 1 == cfg.epochs:
            metrics = validate(learner.model, val_set, cfg, device)
            row.update(val_ade=metrics["ade"], val_fde=metrics["fde"], val_fd=metrics["fd"],
                       val_n=metrics["n"])
            if metrics["ade"] < best["ade"]:  # strictly lower; NaN never wins
                best = {"ade": metrics["ade"], "epoch": epoch + 1, "metrics": metrics,
                        "model": copy.deepcopy(learner.model.state_dict())}
                row["best"] = 1
        row["seconds"] = round(time.perf_counter() - t0, 3)
        rows.append(row)
        if main:
            _write_csv(out / "log.csv", rows)
        log(" ".join(f"{k}={v:.5g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
        done = epoch + 1
        if done % cfg.checkpoint_every == 0 or done == cfg.epochs or done == stop_after:
            checkpoint(done)
        if stop_after is not None and done >= stop_after and done < cfg.epochs:
            return {"stopped_after": done}
    summary = {"best_epoch": best["epoch"], "best_val_ade": best["ade"], "epochs_run": len(rows)}
    if main:
        if export:
            summary["bundle"] = str(out / "bundle")
            export_best(cfg, learner, best, rows, train_set, val_set, out / "bundle")
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def export_best(cfg, learner, best, rows, train_set, val_set, folder: Path) -> dict:
    """Export the best model (the last one if no validation ever improved) as a bundle
    whose model.json training record holds the resolved configuration; returns it."""
    model = copy.deepcopy(learner.model).cpu()
    if best["model"] is not None:
        model.load_state_dict({k: v.cpu() for k, v in best["model"].items()})
    if not cfg.vision:
        if model.encoder.cnn[0].weight[:, :3].abs().max() != 0:
            raise AssertionError("no-vision: RGB weights moved although RGB was zero")
    training = {
        "preset": cfg.preset,
        "training_guidance": cfg.training_guidance,
        "guidance_variants": {"oracle_mix": cfg.oracle_mix, "oracle_mix_epochs": cfg.oracle_mix_epochs,
                              "noise_std": cfg.guidance_noise_std,
                              "noise_fraction": cfg.guidance_noise_fraction},
        "obs_stride": cfg.obs_stride,
        "vision": cfg.vision,
        "config": cfg.to_dict(),
        "data": {"train": train_set.data.summary(), "val": val_set.data.summary()},
        "best_epoch": best["epoch"],
        "validation": {"protocol": "keyframe", "guidance": cfg.extrapolator, **(best["metrics"] or {})},
        "epochs_run": len(rows),
        "torch": torch.__version__,
        "generator": "models/train/train.py",
    }
    return write_bundle(model, model_spec(cfg, model.arch), folder, cfg.name, training)
