"""Batches of `prepare` trajectories for the trainer (method.md §8, §8.2).

A batch packs the valid observed frames of its trajectories (so the CNN never runs on
padding and BatchNorm statistics exclude it) and lists every transition k = 0..n_pred-1
of each trajectory with its teacher-forced state inputs (p_k, g_k, the step input of
k/n_pred), expert action and magnitude, the clip's pixel scale, and n-step return
tables. Augmentations (§8: coordinate jitter, brightness, temporal dropout, guidance
noise) are drawn here, in the order of §8.2, and so is the choice of the trajectories
whose states the trainer replaces by its own rollout's (`rollout_share`, §8.1). Nothing
geometric is computed: every target comes from the shards (core).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from . import cql
from .model import SutureFormer, last_valid, step_input
from .shards import ShardError, SplitData
from .trainconfig import TrainConfig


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
    """The split with its n-step returns for the configuration's γ and n."""
    counts = [t.n_pred for t in data.trajectories]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    reward = np.concatenate([np.asarray(data.pred(i, "reward")) for i in range(len(data))])
    done = np.concatenate([np.asarray(data.pred(i, "done")) for i in range(len(data))])
    R, done_n, nxt, disc = cql.nstep_returns(reward, done, offsets, cfg.gamma, cfg.n_step)
    traj = np.repeat(np.arange(len(data)), counts)
    local = np.where(nxt >= 0, nxt - offsets[traj], -1)
    return Prepared(data, offsets, R, done_n, local, disc)


def open_split(root: Path, cfg: TrainConfig, split: str) -> SplitData:
    """`root/<setting>-<guidance>/<split>`, checked against the configuration."""
    folder = Path(root) / f"{cfg.setting}-{cfg.guidance_mode}" / split
    data = SplitData(folder)
    if data.setting != cfg.setting or data.guidance_mode != cfg.guidance_mode:
        raise ShardError(f"{folder}: shards are {data.setting}/{data.guidance_mode}, the "
                         f"configuration wants {cfg.setting}/{cfg.guidance_mode}")
    if data.obs_stride != cfg.obs_stride:
        raise ShardError(f"{folder}: shards have obs_stride {data.obs_stride}, the configuration "
                         f"wants {cfg.obs_stride} (sutureformer prepare --obs-stride)")
    if data.crop != 128:
        raise ShardError(f"{folder}: crop {data.crop}; the model contract fixes 128")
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
    ratio: torch.Tensor       # [M,S] step input (model.step_input; column 0 = k / n_pred)
    action: torch.Tensor      # [M] expert action
    mag: torch.Tensor         # [M,1] expert magnitude
    target: torch.Tensor      # [M,2] p*_k, the true point the transition leads to
    scale: torch.Tensor       # [M,2] (W-1, H-1) of the transition's clip: normalised → pixels
    relabel: torch.Tensor     # [M] bool: k >= 1 of a trajectory drawn for rollout states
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
    row, so each process's share equals that part of the one-process batch.

    With ``cfg.rollout_share > 0`` (and `rng`) each trajectory is drawn for rollout states
    with that probability (one draw after its guidance noise); ``relabel`` marks its
    transitions k >= 1. Without it nothing extra is drawn, so the random stream of every
    other configuration is unchanged. A ``guidance_noise_fraction`` of 0 applies no noise
    (the coin is still tossed, keeping the stream of the runs made before)."""
    d = p.data
    rank, world = share
    width = cfg.architecture().step_inputs
    frames, coords, findex, n_kept = [], [], [], []
    trans = {k: [] for k in ("row", "pos", "goal", "ratio", "action", "mag", "target", "scale",
                             "relabel", "R", "done", "discount", "next", "tglobal")}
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
        rolled = rng is not None and cfg.rollout_share > 0 and rng.random() < cfg.rollout_share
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
        trans["ratio"].append(step_input(torch.arange(n_pred), n_pred, width).numpy())
        trans["action"].append(np.asarray(d.pred(i, "expert_action"), np.int64))
        trans["mag"].append(np.asarray(d.pred(i, "expert_mag"), np.float32)[:, None])
        trans["target"].append(gt)
        trans["scale"].append(np.repeat(d.frame_scale(i).astype(np.float32)[None], n_pred, axis=0))
        trans["relabel"].append(np.arange(n_pred) >= 1 if rolled else np.zeros(n_pred, bool))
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
    empty = {"row": np.int64, "action": np.int64, "next": np.int64, "tglobal": np.int64,
             "relabel": np.bool_}
    widths = {"pos": (2,), "goal": (2,), "ratio": (width,), "mag": (1,), "target": (2,),
              "scale": (2,)}
    cat = {k: torch.from_numpy(np.concatenate(v) if v else
                               np.zeros((0, *widths.get(k, ())), empty.get(k, np.float32)))
           for k, v in trans.items()}
    crop = d.crop
    return Batch(
        frames=torch.cat(frames) if frames else torch.zeros(0, 4, crop, crop),
        pack_index=torch.cat(pack), coords=coords_p, mask=mask,
        frame_index=fi_p, row=cat["row"], pos=cat["pos"].float(), goal=cat["goal"].float(),
        ratio=cat["ratio"].float(), action=cat["action"], mag=cat["mag"].float(),
        target=cat["target"].float(), scale=cat["scale"].float(), relabel=cat["relabel"],
        R=cat["R"].float(), done=cat["done"].float(), discount=cat["discount"].float(),
        next=cat["next"], tglobal=cat["tglobal"], m_global=torch.tensor(m_global),
    )


def encode(model: SutureFormer, batch: Batch) -> torch.Tensor:
    """z_ctx [B,D]: the CNN on the packed valid frames only, then the temporal part."""
    enc = model.encoder
    b, t = batch.mask.shape
    feat_valid = enc.frame_features(batch.frames)
    f = feat_valid.shape[1]
    feat = feat_valid.new_zeros(b * t, f).index_copy(0, batch.pack_index, feat_valid).reshape(b, t, f)
    h = enc.temporal_outputs(feat, batch.coords, batch.mask, batch.frame_index)
    return last_valid(h, batch.mask)
