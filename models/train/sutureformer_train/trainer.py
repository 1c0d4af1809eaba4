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
BC and magnitude (or pixel step) losses against the just-updated critics, on a random
subset of at most `policy_subset` transitions, each of the encoder / actor / magnitude
groups clipped and stepped by its own Adam; then the EMA update when `ema_decay > 0`.

Ours v2 (method.md §8.3), each a preset value off by default: `step_loss = "pixel"` (the
realised step's squared error in pixels instead of the magnitude MSE), `rollout_share`
(DAgger-style rollout states, §8.1: the policy's own visited positions, relabelled with
the expert transition toward the same target, replace the teacher-forced start points of
a share of the trajectories for the BC, step/magnitude and actor losses; the critics
keep training on the teacher-forced transitions only, whose rewards core computed),
`ema_decay` (validation, the best model and the bundle use the moving average), and for
`bc-regress` `regress_detach` (the rolled-out position enters the next state detached).

Randomness is drawn from generators seeded by ``(seed, epoch)`` at the start of every
epoch (batch order, augmentations, policy subsets, dropout), so a run resumed from an
epoch checkpoint is bit-identical to an uninterrupted one on the same machine.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import cql
from .batches import Batch, encode, make_batch, oracle_fraction, open_split, prepare_split, \
    buckets_batches
from .bundle import write_bundle
from .bundle import kinematic_source
from .config import N_ACTIONS, ModelSpec
from .distributed import DistInfo, all_reduce_sum, globalise_batchnorm, init_from_env
from .model import SutureFormer
from .reference import ACTION_VECTORS, expert_action
from .shards import ShardError
from .trainconfig import TrainConfig, config_from_dict
from .validation import validate
from .warm_start import WarmStartError, load_folded, warm_start

CHECKPOINT_FORMAT = 1
LOG_COLUMNS = [
    "epoch", "steps", "seconds", "lr_encoder", "lr_actor", "lr_critic", "lr_magnitude",
    "critic_loss", "critic_td", "cql_penalty", "q_mean", "policy_loss", "bc_loss", "mag_loss",
    "step_loss", "actor_loss", "regress_loss", "oracle_fraction", "val_ade", "val_fde", "val_fd", "val_n", "best",
]
GROUPS = ("encoder", "actor", "critic", "magnitude")


class TrainError(RuntimeError):
    """A run that cannot start or continue (message says what and where)."""


# ----------------------------------------------------------------------------- data


# ----------------------------------------------------------------------------- model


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
    """Initial learning rate of each optimiser group."""
    return {"encoder": cfg.lr_encoder, "actor": cfg.lr_actor, "critic": cfg.lr_critic,
            "magnitude": cfg.lr_magnitude}


def rollout_transitions(policy, z: torch.Tensor, batch: Batch, detach: bool = False) -> torch.Tensor:
    """The §6 rollout of every trajectory of the batch from its first transition's start
    point (the last kept observed point) with the batch's guidance and step inputs:
    ``p_{k+1}`` for every transition, [M,2] in transition order. Differentiable; with
    ``detach`` the position enters each step's state encoders detached, while the returned
    chain ``p_{k+1} = clamp(p_k + m_k d_k)`` keeps its gradient through every m and d."""
    rows = batch.row
    b, m_n = z.shape[0], rows.shape[0]
    if m_n == 0:
        return z.new_zeros(0, 2)
    counts = torch.bincount(rows, minlength=b)
    starts = torch.cumsum(counts, 0) - counts
    local = torch.arange(m_n, device=rows.device) - starts[rows]
    p_len = int(counts.max())
    goal = z.new_zeros(b, p_len, 2).index_put((rows, local), batch.goal)
    step = z.new_zeros(b, p_len, batch.ratio.shape[1]).index_put((rows, local), batch.ratio)
    p = batch.pos[starts.clamp(max=m_n - 1)]
    u = torch.from_numpy(ACTION_VECTORS).to(z.device)
    out = []
    for k in range(p_len):
        logits, m = policy(z, p.detach() if detach else p, goal[:, k], step[:, k])
        live = (k < counts)[:, None]
        p = torch.where(live, torch.clamp(p + m * (torch.softmax(logits, dim=-1) @ u), 0.0, 1.0), p)
        out.append(p)
    return torch.stack(out, 1)[rows, local]


@torch.no_grad()
def rollout_relabel(policy, z: torch.Tensor, batch: Batch):
    """Rollout states (method.md §8.1): the positions q_k the current policy visits (no
    gradient; q_0 is the last kept observed point), and for the transitions marked
    ``batch.relabel`` (k >= 1 of the drawn trajectories) the start point replaced by q_k
    and the expert transition toward the same target p*_k (reference.expert_action: core's
    rule, magnitude |Δ| not clipped). Returns (pos [M,2], action [M], mag [M,1])."""
    visited = rollout_transitions(policy, z, batch)
    before = torch.cat([batch.pos[:1], visited[:-1]], 0)  # transition j-1's end, same trajectory when k >= 1
    r = batch.relabel
    q = torch.where(r[:, None], before, batch.pos)
    action, mag = expert_action(batch.target - q)
    return (q, torch.where(r, action, batch.action), torch.where(r[:, None], mag, batch.mag))


class ActorNet(torch.nn.Module):
    """Encoder + policy as one module (what DDP wraps): states of every transition (the
    teacher-forced ones, for the critics) and the heads on the selected (policy-subset)
    ones — whose start points are the rollout states where the batch marks ``relabel``."""

    def __init__(self, model: SutureFormer, rollout_states: bool = False) -> None:
        super().__init__()
        self.encoder, self.policy = model.encoder, model.policy
        self._model = [model]  # not a submodule: the critics are not part of this module
        self.rollout_states = rollout_states

    def forward(self, batch: Batch, sel: torch.Tensor):
        """(teacher-forced states [M], the subset's states, logits, magnitude, and the
        subset's start points, expert actions and magnitudes)."""
        z = encode(self._model[0], batch)
        zr = z[batch.row]
        state = self.policy.state(zr, batch.pos, batch.goal, batch.ratio)
        pos, action, mag = batch.pos, batch.action, batch.mag
        if self.rollout_states and bool(batch.relabel.any()):
            pos, action, mag = rollout_relabel(self.policy, z.detach(), batch)
            state_a = self.policy.state(zr[sel], pos[sel], batch.goal[sel], batch.ratio[sel])
        else:
            state_a = state[sel]
        logits, magnitude = self.policy.heads(state_a)
        return state, state_a, logits, magnitude, pos[sel], action[sel], mag[sel]


def step_error(logits: torch.Tensor, magnitude: torch.Tensor, pos: torch.Tensor,
               target: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """Per transition, the squared error of the realised step in pixels (method.md §8.3):
    |(p_k + m Σ_a π_a u_a − p*_k) · (W−1, H−1)|², summed over x and y. [M]."""
    u = torch.from_numpy(ACTION_VECTORS).to(logits.device)
    realised = pos + magnitude * (torch.softmax(logits, dim=-1) @ u)
    return (((realised - target) * scale) ** 2).sum(-1)


class EMA:
    """Exponential moving average of a model's encoder and policy: every floating
    parameter and buffer (BatchNorm running statistics), with decay
    ``min(decay, (1 + t) / (10 + t))`` at update t = 0, 1, ...; integer buffers and the
    critics (not averaged) are copied. ``model`` is the averaged copy (eval only)."""

    AVERAGED = ("encoder.", "policy.")

    def __init__(self, model: SutureFormer, decay: float) -> None:
        self.model = copy.deepcopy(model).requires_grad_(False)
        self.decay = float(decay)
        self.updates = 0

    def rate(self) -> float:
        t = self.updates
        return min(self.decay, (1.0 + t) / (10.0 + t))

    @torch.no_grad()
    def update(self, model: SutureFormer) -> None:
        d = self.rate()
        src = model.state_dict()
        for k, v in self.model.state_dict().items():
            if v.dtype.is_floating_point and k.startswith(self.AVERAGED):
                v.mul_(d).add_(src[k], alpha=1.0 - d)
            else:
                v.copy_(src[k])
        self.updates += 1

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "updates": self.updates}

    def load_state_dict(self, sd: dict) -> None:
        self.model.load_state_dict(sd["model"])
        self.updates = int(sd["updates"])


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
        self.ema = EMA(self.model, cfg.ema_decay) if cfg.ema_decay > 0 else None
        self.actor_net: torch.nn.Module = ActorNet(self.model, cfg.rollout_share > 0)
        self.critic_net: torch.nn.Module = CriticNet(self.model)
        if dist_info.world > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP

            ids = [device.index] if device.type == "cuda" else None
            self.actor_net = DDP(self.actor_net, device_ids=ids, broadcast_buffers=False)
            self.critic_net = DDP(self.critic_net, device_ids=ids, broadcast_buffers=False)

    def warm_start(self, folded: SutureFormer, frames: torch.Tensor) -> None:
        """Start the encoder and policy (and their EMA copy) from a folded bundle model."""
        warm_start(self.model, folded.to(self.device), frames.to(self.device))
        if self.ema is not None:
            self.ema.model.load_state_dict(self.model.state_dict())

    def set_epoch_lr(self, epoch: int) -> dict[str, float]:
        lrs = {g: lr * lr_factor(self.cfg, epoch) for g, lr in base_lr(self.cfg).items()}
        for g, opt in self.opt.items():
            for pg in opt.param_groups:
                pg["lr"] = lrs[g]
        return lrs

    def eval_model(self) -> SutureFormer:
        """What validation and export use: the EMA model when `ema_decay > 0`, else the model."""
        return self.ema.model if self.ema is not None else self.model

    def step(self, batch: Batch, rng: np.random.Generator) -> dict[str, float]:
        """One batch (§8.2), then the EMA update. Returned losses are this process's share
        of the global means (sum them over processes, see distributed.all_reduce_sum)."""
        out = self.regress_step(batch) if self.cfg.objective == "regress" else self.cql_step(batch, rng)
        if self.ema is not None:
            self.ema.update(self.model)
        return out

    def cql_step(self, batch: Batch, rng: np.random.Generator) -> dict[str, float]:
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
        state, state_a, logits, magnitude, pos_s, action_s, mag_s = self.actor_net(batch, sel)
        s_det = state.detach()
        out: dict[str, float] = {}
        if cfg.policy_loss:  # the critics: teacher-forced transitions only
            out.update(self.critic_step(s_det, batch, m_g))
        bc = F.cross_entropy(logits, action_s, reduction="sum") / s_g
        mag = F.mse_loss(magnitude, mag_s, reduction="sum") / s_g
        pixel = cfg.step_loss == "pixel"
        with torch.set_grad_enabled(pixel):  # logged in both modes, trained under `pixel`
            step = step_error(logits, magnitude, pos_s, batch.target[sel], batch.scale[sel]).sum() / s_g
        if pixel:
            loss = cfg.lambda_bc * bc + cfg.lambda_step * step
        else:
            loss = cfg.lambda_bc * bc + cfg.lambda_mag * mag
        if cfg.policy_loss:
            with torch.no_grad():
                a_det = state_a.detach()
                q_min = torch.minimum(model.critic1(a_det), model.critic2(a_det))
            pl = cql.actor_loss(logits, q_min, cfg.alpha, count=s_g)
            loss = loss + pl
            out["policy_loss"] = pl.item()
        for g in ("encoder", "actor", "magnitude"):
            self.opt[g].zero_grad(set_to_none=True)
        (loss * self.dist.world).backward()  # DDP averages over processes: undo it
        for g in ("encoder", "actor", "magnitude"):
            torch.nn.utils.clip_grad_norm_(self.groups[g], cfg.grad_clip)
            self.opt[g].step()
        out.update(bc_loss=bc.item(), mag_loss=mag.item(), step_loss=step.item(), actor_loss=loss.item())
        return out

    def regress_step(self, batch: Batch) -> dict[str, float]:
        """`bc-regress` (objective `regress`): roll the policy out from the last kept
        observed point exactly as §6 does at test time (probability-weighted direction
        times magnitude, clamped), with the batch's guidance, and minimise the mean
        squared error of the visited points against the true future points, summed over
        x and y and averaged over the transitions. Gradients reach the encoder, the state
        encoders and both heads; the critics are not trained. With `regress_detach` (the
        default, method.md §8.3) each step's state encoders see the position detached: the
        error flows through every step's m and d and the additive chain of positions, not
        through the coordinate encoders of later states."""
        if self.dist.world > 1:
            raise TrainError("objective `regress` runs in one process (no DDP)")
        model = self.model
        model.train()
        z = encode(model, batch)
        visited = rollout_transitions(model.policy, z, batch, detach=self.cfg.regress_detach)
        loss = ((visited - batch.target) ** 2).sum(-1).sum() / max(1, batch.row.shape[0])
        for g in ("encoder", "actor", "magnitude"):
            self.opt[g].zero_grad(set_to_none=True)
        loss.backward()
        for g in ("encoder", "actor", "magnitude"):
            torch.nn.utils.clip_grad_norm_(self.groups[g], self.cfg.grad_clip)
            self.opt[g].step()
        return {"regress_loss": loss.item()}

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
        sd = {"model": self.model.state_dict(), "target1": self.target1.state_dict(),
              "target2": self.target2.state_dict(),
              "opt": {g: o.state_dict() for g, o in self.opt.items()}}
        if self.ema is not None:
            sd["ema"] = self.ema.state_dict()
        return sd

    def load_state_dict(self, sd: dict) -> None:
        self.model.load_state_dict(sd["model"])
        self.target1.load_state_dict(sd["target1"])
        self.target2.load_state_dict(sd["target2"])
        for g, o in self.opt.items():
            o.load_state_dict(sd["opt"][g])
        if self.ema is not None:
            if "ema" not in sd:
                raise TrainError("ema_decay > 0 but the checkpoint holds no EMA state")
            self.ema.load_state_dict(sd["ema"])


# ----------------------------------------------------------------------------- validation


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
    """`cpu`, `cuda`, or `auto` (CUDA when available)."""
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
        for e in sorted({guidance, cfg.extrapolator} - {"oracle"}):
            if not split.data.has_guidance(e):
                raise TrainError(f"{split.data.folder}: shards carry no {e} guidance "
                                 "(data-format.md §4 guidance_<name>)")
    if cfg.extrapolator == "kinematic":  # the bundle will carry the weights: check them now
        kinematic_folders(train_set, val_set)
    shared = val_in_train(train_set, val_set)
    if shared and cfg.select != "last":
        raise TrainError(overlap_message(train_set, val_set, shared) + '; set select = "last"')
    learner = Learner(cfg, device, di)
    best = {"ade": math.inf, "epoch": -1, "model": None, "metrics": None}
    rows: list[dict] = []
    epoch0 = 0
    init_info = None
    if resume:
        ck = torch.load(out / "checkpoint.pt", map_location=device, weights_only=False)
        if ck.get("format") != CHECKPOINT_FORMAT:
            raise TrainError(f"{out / 'checkpoint.pt'}: checkpoint format {ck.get('format')}")
        learner.load_state_dict(ck["learner"])
        best, rows, epoch0 = ck["best"], ck["log"], ck["epoch"]
        init_info = ck.get("init")
        log(f"resumed {out} after epoch {epoch0}")
    elif cfg.init_bundle:
        try:
            folded, init_info = load_folded(cfg.init_bundle)
            learner.warm_start(folded, warm_start_frames(train_set, cfg, guidance))
        except WarmStartError as e:
            raise TrainError(str(e)) from e
        log(f"warm start from {init_info['path']} ({init_info['name']}, weights "
            f"{init_info['weights_sha256'][:12]})")
    lengths = np.array([t.n_obs + t.n_pred for t in train_set.data.trajectories])

    def checkpoint(epoch_done: int) -> None:
        if not main:
            return
        _atomic_torch_save({"format": CHECKPOINT_FORMAT, "config": cfg.to_dict(), "epoch": epoch_done,
                            "learner": learner.state_dict(), "best": best, "log": rows,
                            **({"init": init_info} if init_info else {})},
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
            metrics = validate(learner.eval_model(), val_set, cfg, device)
            row.update(val_ade=metrics["ade"], val_fde=metrics["fde"], val_fd=metrics["fd"],
                       val_n=metrics["n"])
            if metrics["ade"] < best["ade"]:  # strictly lower; NaN never wins
                best = {"ade": metrics["ade"], "epoch": epoch + 1, "metrics": metrics,
                        "model": copy.deepcopy(learner.eval_model().state_dict())}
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
    chosen = best
    if cfg.select == "last":
        chosen = last_epoch(rows)
        summary.update(selected_epoch=chosen["epoch"], selected_val_ade=chosen["ade"])
    if main:
        if export:
            summary["bundle"] = str(out / "bundle")
            export_best(cfg, learner, chosen, rows, train_set, val_set, out / "bundle", init_info,
                        val_in_train=len(shared))
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


#: Trajectories of the train split whose kept frames give a warm start's BatchNorm statistics.
WARM_START_TRAJECTORIES = 48


def warm_start_frames(train_set, cfg: TrainConfig, guidance: str) -> torch.Tensor:
    """The kept observed frames, unaugmented, of `WARM_START_TRAJECTORIES` trajectories
    spread evenly over the train split (the same frames on every run)."""
    n = len(train_set.data.trajectories)
    rows = np.unique(np.linspace(0, n - 1, min(n, WARM_START_TRAJECTORIES)).round().astype(np.int64))
    return make_batch(train_set, rows, cfg, None, 0.0, guidance).frames


def val_in_train(train_set, val_set) -> list[str]:
    """Ids of the trajectories both splits hold (sorted): empty unless the train shards
    were prepared with the validation patients in train (select = "last" runs)."""
    return sorted({t.id for t in train_set.data.trajectories}
                  & {t.id for t in val_set.data.trajectories})


def overlap_message(train_set, val_set, shared: list[str]) -> str:
    """Why a run that chooses its epoch on validation refuses shards sharing the
    trajectories ``shared`` (:func:`val_in_train`): the trainer's and distillation's words."""
    return (f"{train_set.data.folder} and {val_set.data.folder} share {len(shared)} "
            f"trajectories (first {shared[0]}): choosing the best epoch on validation would "
            "read training data")


def last_epoch(rows: list[dict]) -> dict:
    """The final epoch as `export_best`'s choice (select = "last"): its number and its
    logged validation scores, the model being the learner's own (`model` None)."""
    row = rows[-1]
    metrics = {k: row[f"val_{k}"] for k in ("ade", "fde", "fd", "n") if f"val_{k}" in row}
    return {"ade": metrics.get("ade", math.nan), "epoch": row["epoch"], "model": None,
            "metrics": metrics}


def kinematic_folders(train_set, val_set) -> list[Path]:
    """The split folders whose ``kinematic.safetensors`` a kinematic-guided bundle copies:
    each present, matching its shards' kinematic record, and the two byte-identical."""
    try:
        folders = [s.data.kinematic_weights().parent for s in (train_set, val_set)]
        kinematic_source(folders)
    except (ShardError, ValueError) as e:
        raise TrainError(str(e)) from e
    return folders


def export_best(cfg, learner, chosen, rows, train_set, val_set, folder: Path,
                init_info: dict | None = None, val_in_train: int = 0) -> dict:
    """Export the chosen epoch's model — the best one, or `last_epoch`'s under select =
    "last"; the learner's own when `chosen` holds no model (no validation ever improved,
    or `last`); the EMA model when `ema_decay > 0` — as a bundle whose model.json training
    record holds the resolved configuration (and, for a warm-started run, the bundle it
    started from; for a run trained on validation trajectories their count,
    `val_in_train`, so its validation figure reads as a training fit); a kinematic-guided
    bundle carries the splits' kinematic weights."""
    model = copy.deepcopy(learner.eval_model()).cpu()
    if chosen["model"] is not None:
        model.load_state_dict({k: v.cpu() for k, v in chosen["model"].items()})
    if not cfg.vision:
        if model.encoder.cnn[0].weight[:, :3].abs().max() != 0:
            raise AssertionError("no-vision: RGB weights moved although RGB was zero")
    training = {
        "preset": cfg.preset,
        "training_guidance": cfg.training_guidance,
        "guidance_variants": {"oracle_mix": cfg.oracle_mix, "oracle_mix_epochs": cfg.oracle_mix_epochs,
                              "noise_std": cfg.guidance_noise_std,
                              "noise_fraction": cfg.guidance_noise_fraction,
                              # only when used, so the records of earlier runs are unchanged
                              **({"rollout_share": cfg.rollout_share} if cfg.rollout_share > 0 else {})},
        "obs_stride": cfg.obs_stride,
        "vision": cfg.vision,
        **({"init": init_info} if init_info else {}),
        "config": cfg.to_dict(),
        "data": {"train": train_set.data.summary(), "val": val_set.data.summary()},
        "best_epoch": chosen["epoch"],
        # only when used, so the records of earlier runs are unchanged
        **({"select": cfg.select} if cfg.select != "best" else {}),
        **({"val_in_train": val_in_train} if val_in_train else {}),
        "validation": {"protocol": "keyframe", "guidance": cfg.extrapolator, **(chosen["metrics"] or {})},
        "epochs_run": len(rows),
        "torch": torch.__version__,
        "generator": "models/train/train.py",
    }
    kin = kinematic_folders(train_set, val_set) if cfg.extrapolator == "kinematic" else ()
    return write_bundle(model, model_spec(cfg, model.arch), folder, cfg.name, training,
                        kinematic_from=kin)
