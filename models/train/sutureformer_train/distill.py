"""Distillation of a frozen teacher into a streaming student (method.md §9).

The student is the same family at smaller sizes (``presets/distill/*.toml``, sized to the
budgets of :mod:`.budget`), in ``causal`` guidance mode so that it streams. Per batch:

- states from expert transitions (teacher forcing on the ground truth: ``p_k`` the last
  observed point then the GT frames, exactly the trainer's transitions) and from the
  teacher's own rollouts (``q_k``, the teacher's position before step k of its §6 rollout,
  k >= 1; k = 0 is the expert state), every state with the teacher's test-time guidance
  ``g_k`` (its extrapolator's, from the shards) and step ratio ``k / n_pred``;
- loss ``λ_KL KL(π_teacher ‖ π_student) + λ_mag MSE(m_student, m_teacher)`` averaged over
  all these states, plus ``λ_BC CE(logits_student, a*)`` on the expert transitions.

The teacher sees its own shards (its guidance mode and observation stride), clean (no
augmentation); the student sees its shards with the trainer's augmentations (coordinate
jitter, brightness, temporal dropout; no guidance noise, so both see the same states).
The two shard sets must hold the same trajectories in the same order (checked). The
teacher is deterministic, so its ``z_ctx``, rollouts and targets are computed once per
run (``TeacherTargets``) and the teacher's CNN never runs again.

A run folder mirrors the trainer's: ``config.json``, ``log.csv`` (per epoch),
``checkpoint.pt`` (resume point, every ``checkpoint_every`` epochs and at the end),
``bundle/`` (the student with the strictly lowest validation distillation loss
``λ_KL KL + λ_mag MSE``), ``summary.json``. Randomness is seeded by ``(seed, epoch)`` at
every epoch start, so a resumed run equals an uninterrupted one. One process only (no DDP).

Of the trainer's method.md §8.3 values the student takes its architecture ones
(``coord_freqs``, ``step_inputs``: teacher and student each get their own step input),
its augmentations (``coord_jitter``) and kinematic guidance (a kinematic teacher's
student is kinematic-guided and its bundle carries the same ``kinematic.safetensors``);
``step_loss``, ``ema_decay``, ``rollout_share`` and ``regress_detach`` are trainer values
that distillation does not use (its magnitude target is the teacher's, its rollout states
the teacher's).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import json
import math
import os
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .batches import Prepared, encode, make_batch, open_split, prepare_split, buckets_batches
from .budget import budget
from .bundle import bundle_path, kinematic_source, load_bundle_model, write_bundle
from .config import TEACHER, Architecture, ModelSpec
from .model import SutureFormer, fold_batchnorm, step_input
from .shards import ShardError
from .trainconfig import PRESET_DIR, ConfigError, TrainConfig, config_from_dict, load_config
from .trainer import (base_lr, build_model, lr_factor, model_spec, overlap_message,
                      pick_device, val_in_train)
from .validation import rollout_ragged, validate

DISTILL_PRESET_DIR = PRESET_DIR / "distill"
CHECKPOINT_FORMAT = 1
LOG_COLUMNS = [
    "epoch", "steps", "seconds", "lr_encoder", "lr_actor", "lr_magnitude", "loss", "kl",
    "kl_expert", "kl_rollout", "mag_mse", "bc_loss", "val_loss", "val_kl", "val_mag_mse",
    "val_ade", "val_fde", "val_fd", "val_n", "best",
]
GROUPS = ("encoder", "actor", "magnitude")


class DistillError(RuntimeError):
    """A distillation run that cannot start or continue (message says what and where)."""


# ----------------------------------------------------------------------------- configuration


@dataclass
class DistillConfig:
    """Every value of a distillation run. ``student`` is the resolved configuration of the
    student (a trainer preset with overrides): its data, sizes, augmentations, learning
    rates, epochs, seed and device are used; its CQL values are not."""

    name: str = ""
    description: str = ""
    #: The frozen teacher: a bundle folder (model.json) or a trainer checkpoint.pt;
    #: relative paths are relative to the repository root.
    teacher: str = ""
    lambda_kl: float = 1.0
    lambda_mag: float = 100.0
    lambda_bc: float = 0.1
    #: Also distil on the states of the teacher's own rollouts (method.md §9).
    rollout_states: bool = True
    #: Refuse a student architecture over the budgets of :mod:`.budget`.
    enforce_budget: bool = True
    student: dict = field(default_factory=dict)
    #: Set by the loader.
    preset: str = ""

    def student_config(self) -> TrainConfig:
        return config_from_dict(self.student)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


DISTILL_FIELDS = {f.name: f for f in dataclasses.fields(DistillConfig)}


def _typed(key: str, value, where: str):
    f = DISTILL_FIELDS.get(key)
    if f is None or key in ("student", "preset"):
        raise ConfigError(f"{where}: unknown or reserved distillation key {key!r}")
    default = f.default
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    else:
        ok = isinstance(value, str)
    if not ok:
        raise ConfigError(f"{where}: {key} = {value!r} has the wrong type")
    if isinstance(default, float) and not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"{where}: {key} = {value!r} must be finite and >= 0")
    return value


def load_distill_config(preset: str, overrides: dict | None = None,
                        student_overrides: dict | None = None) -> DistillConfig:
    """A distillation preset (``presets/distill/<name>.toml`` or a path): top-level
    distillation keys and a ``[student]`` table (``extends = "<trainer preset>"`` plus the
    values it changes); then ``overrides`` (distillation keys) and ``student_overrides``."""
    path = Path(preset) if preset.endswith(".toml") else DISTILL_PRESET_DIR / f"{preset}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in DISTILL_PRESET_DIR.glob("*.toml"))
        raise ConfigError(f"distillation preset {preset!r}: no file {path} (presets: {known})")
    try:
        values = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"{path}: {e}") from e
    student = dict(values.pop("student", {}))
    base = student.pop("extends", None)
    if not isinstance(base, str):
        raise ConfigError(f"{path}: [student] needs extends = \"<trainer preset>\"")
    student.update(student_overrides or {})
    kw = {k: _typed(k, v, str(path)) for k, v in values.items()}
    kw.update({k: _typed(k, v, "--set") for k, v in (overrides or {}).items()})
    scfg = load_config(base, [], student)
    if scfg.guidance_mode != "causal":
        raise ConfigError(f"{path}: the student must use causal guidance (it streams), "
                          f"not {scfg.guidance_mode!r}")
    cfg = DistillConfig(**kw, student=scfg.to_dict())
    cfg.preset = path.stem
    if not cfg.name:
        cfg.name = cfg.preset
    check_budget(cfg)
    return cfg


def distill_config_from_dict(d: dict) -> DistillConfig:
    """Rebuild a stored configuration (config.json, a checkpoint) exactly."""
    unknown = set(d) - set(DISTILL_FIELDS)
    if unknown:
        raise ConfigError(f"unknown distillation configuration keys {sorted(unknown)}")
    cfg = DistillConfig(**d)
    cfg.student = cfg.student_config().to_dict()
    return cfg


def check_budget(cfg: DistillConfig, teacher_arch=None) -> dict:
    """The student's budget figures; raises if over a budget and ``enforce_budget``. The
    multiply-add ratio is against ``teacher_arch``: the loaded teacher's architecture when
    distilling (the budget is 1/8 of *the bundled teacher's* cost), else the teacher
    bundle's recorded architecture when its model.json exists, else the reference sizes."""
    s = cfg.student_config()
    if teacher_arch is None:
        teacher_arch = _recorded_teacher_arch(cfg.teacher)
    b = budget(s.architecture(), s.obs_stride, teacher=teacher_arch)
    if cfg.enforce_budget and b.violations():
        raise ConfigError("student over budget: " + "; ".join(b.violations()))
    return b.to_dict()


def _recorded_teacher_arch(teacher: str):
    """The architecture a teacher bundle's model.json records, or the reference sizes."""
    path = Path(teacher) / "model.json"
    if not path.is_file():
        return TEACHER
    try:
        arch = json.loads(path.read_text())["architecture"]
        return Architecture.from_dict(arch)
    except (KeyError, TypeError, ValueError, json.JSONDecodeError):
        return TEACHER


# ----------------------------------------------------------------------------- teacher


@dataclass
class Teacher:
    """A frozen teacher (eval mode, BatchNorm folded) and what its bundle records."""

    model: SutureFormer
    spec: ModelSpec
    info: dict


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_teacher(path: str | Path) -> Teacher:
    """A bundle folder (hashes verified; ``weights.safetensors``) or a trainer checkpoint
    (``checkpoint.pt``: its best model, else its last)."""
    p = bundle_path(path)
    if p.is_dir():
        try:
            model, man = load_bundle_model(p)
        except (OSError, ValueError, KeyError) as e:
            raise DistillError(f"teacher bundle {p}: {e}") from e
        arch = model.arch
        spec = ModelSpec(arch=arch, setting=man["setting"], guidance_mode=man["guidance_mode"],
                         delta_max=float(man["delta_max"]), extrapolator=man["extrapolator"],
                         obs_stride=int(man.get("obs_stride", 1)))
        info = {"kind": "bundle", "path": str(p), "name": man.get("name", ""),
                "weights_sha256": man["files"]["weights.safetensors"]["sha256"]}
    elif p.is_file():
        try:
            ck = torch.load(p, map_location="cpu", weights_only=False)
            tcfg = config_from_dict(ck["config"])
            last = ck["learner"].get("ema", {}).get("model", ck["learner"]["model"])
            state = ck["best"]["model"] if ck["best"].get("model") is not None else last
        except (OSError, KeyError, TypeError, RuntimeError, ConfigError) as e:
            raise DistillError(f"teacher checkpoint {p}: {e}") from e
        arch = tcfg.architecture()
        spec = model_spec(tcfg, arch)
        model = SutureFormer(arch, tcfg.delta_max, dropout=0.0)
        model.load_state_dict(state)
        fold_batchnorm(model)
        info = {"kind": "checkpoint", "path": str(p), "name": tcfg.name,
                "checkpoint_sha256": _file_sha256(p), "epoch": int(ck.get("epoch", 0))}
    else:
        raise DistillError(f"teacher {p}: neither a bundle folder nor a checkpoint file")
    model.eval().requires_grad_(False)
    info.update(setting=spec.setting, guidance_mode=spec.guidance_mode,
                obs_stride=spec.obs_stride, extrapolator=spec.extrapolator,
                architecture=arch.to_dict())
    return Teacher(model, spec, info)


@dataclass
class TeacherTargets:
    """The teacher's outputs on every transition of a split, in transition order
    (``Prepared.offsets``): on the expert states and on its rollout states ``q_k``."""

    logits: np.ndarray       # [M, 9] expert states
    mag: np.ndarray          # [M, 1]
    roll_pos: np.ndarray     # [M, 2] q_k (k = 0: the last observed point)
    roll_logits: np.ndarray  # [M, 9]
    roll_mag: np.ndarray     # [M, 1]


def _transitions(p: Prepared, rows) -> np.ndarray:
    return np.concatenate([np.arange(p.offsets[i], p.offsets[i + 1]) for i in rows])


def check_aligned(student: Prepared, teacher: Prepared, extrapolator: str) -> None:
    """Both shard sets hold the same trajectories, predicted frames and guidance."""
    s, t = student.data, teacher.data
    if len(s) != len(t):
        raise DistillError(f"{s.folder} has {len(s)} trajectories, {t.folder} {len(t)}")
    for i in range(len(s)):
        a, b = s.trajectories[i], t.trajectories[i]
        same = (a.id == b.id and a.n_pred == b.n_pred
                and np.array_equal(s.pred(i, "pred_coords"), t.pred(i, "pred_coords"))
                and np.array_equal(s.guidance(i, extrapolator), t.guidance(i, extrapolator))
                and np.array_equal(s.obs(i, "obs_coords")[-1], t.obs(i, "obs_coords")[-1]))
        if not same:
            raise DistillError(f"trajectory {i} differs between {s.folder} ({a.id}) and "
                               f"{t.folder} ({b.id}): prepare both from the same dataset")


@torch.no_grad()
def teacher_targets(teacher: Teacher, p: Prepared, cfg: TrainConfig, device,
                    batch_size: int = 16) -> TeacherTargets:
    """One clean pass of the teacher over a split: expert-state targets, its rollout from
    the last observed point with its test guidance (method.md §6), rollout-state targets."""
    model = teacher.model.to(device)
    e = teacher.spec.extrapolator
    m_total = int(p.offsets[-1])
    out = {k: np.zeros((m_total, w), np.float32) for k, w in
           (("logits", 9), ("mag", 1), ("roll_pos", 2), ("roll_logits", 9), ("roll_mag", 1))}
    for start in range(0, len(p.data), batch_size):
        rows = np.arange(start, min(len(p.data), start + batch_size))
        batch = make_batch(p, rows, cfg, None, 0.0, e).to(device)
        z = encode(model, batch)
        n_pred = torch.tensor([p.data.trajectories[i].n_pred for i in rows], device=device)
        first = torch.cumsum(torch.cat([n_pred.new_zeros(1), n_pred[:-1]]), 0)
        k = torch.arange(batch.row.shape[0], device=device) - first[batch.row]
        st = step_input(k, n_pred[batch.row], model.arch.step_inputs)  # the teacher's width
        logits, mag = model.policy(z[batch.row], batch.pos, batch.goal, st)
        g = batch.goal.new_zeros(len(rows), int(n_pred.max()), 2)
        g[batch.row, k] = batch.goal
        p0 = batch.pos[first]
        positions = rollout_ragged(model.policy, z, p0, g, n_pred)  # [B, P, 2]: q_1..q_P
        before = torch.cat([p0[:, None], positions[:, :-1]], 1)    # q_0..q_{P-1}
        q = before[batch.row, k]
        r_logits, r_mag = model.policy(z[batch.row], q, batch.goal, st)
        idx = _transitions(p, rows)
        for name, v in (("logits", logits), ("mag", mag), ("roll_pos", q),
                        ("roll_logits", r_logits), ("roll_mag", r_mag)):
            out[name][idx] = v.cpu().numpy()
    return TeacherTargets(**out)


# ----------------------------------------------------------------------------- losses


def kl_teacher_student(t_logits: torch.Tensor, s_logits: torch.Tensor) -> torch.Tensor:
    """Per state ``KL(π_t ‖ π_s) = Σ_a π_t (log π_t - log π_s)``, π = softmax. [M]."""
    lt = F.log_softmax(t_logits, dim=-1)
    ls = F.log_softmax(s_logits, dim=-1)
    return (lt.exp() * (lt - ls)).sum(dim=-1)


def distill_losses(student: SutureFormer, batch, tgt: dict, cfg: DistillConfig) -> dict:
    """The losses of one batch (tensors). ``tgt`` holds the teacher's targets of the
    batch's transitions (see :class:`TeacherTargets`)."""
    z = encode(student, batch)[batch.row]
    logits, mag = student.policy(z, batch.pos, batch.goal, batch.ratio)
    kl_e = kl_teacher_student(tgt["logits"], logits)
    mse_e = ((mag - tgt["mag"]) ** 2).squeeze(1)
    bc = F.cross_entropy(logits, batch.action)
    kls, mses = [kl_e], [mse_e]
    kl_r = torch.zeros(0)
    if cfg.rollout_states:
        sel = (batch.ratio[:, 0] > 0).nonzero().squeeze(1)  # k >= 1 (k = 0: expert state)
        r_logits, r_mag = student.policy(z[sel], tgt["roll_pos"][sel], batch.goal[sel],
                                         batch.ratio[sel])
        kl_r = kl_teacher_student(tgt["roll_logits"][sel], r_logits)
        kls.append(kl_r)
        mses.append(((r_mag - tgt["roll_mag"][sel]) ** 2).squeeze(1))
    kl = torch.cat(kls).mean()
    mse = torch.cat(mses).mean()
    loss = cfg.lambda_kl * kl + cfg.lambda_mag * mse + cfg.lambda_bc * bc
    return {"loss": loss, "kl": kl, "kl_expert": kl_e.mean(),
            "kl_rollout": kl_r.mean() if kl_r.numel() else torch.zeros(()), "mag_mse": mse,
            "bc_loss": bc}


def _batch_targets(tt: TeacherTargets, idx: np.ndarray, device) -> dict:
    return {k: torch.from_numpy(getattr(tt, k)[idx]).to(device)
            for k in ("logits", "mag", "roll_pos", "roll_logits", "roll_mag")}


@torch.no_grad()
def evaluate_kl(student: SutureFormer, p: Prepared, tt: TeacherTargets, cfg: DistillConfig,
                scfg: TrainConfig, device, batch_size: int = 16) -> dict:
    """Distillation losses of the student (eval mode, clean inputs) over a whole split,
    weighted by transitions: ``kl``, ``mag_mse``, ``loss`` = λ_KL kl + λ_mag mag_mse."""
    student.eval()
    sums = {"kl": 0.0, "mag_mse": 0.0, "kl_expert": 0.0}
    n = 0
    for start in range(0, len(p.data), batch_size):
        rows = np.arange(start, min(len(p.data), start + batch_size))
        batch = make_batch(p, rows, scfg, None, 0.0, scfg.extrapolator).to(device)
        out = distill_losses(student, batch, _batch_targets(tt, _transitions(p, rows), device), cfg)
        m = batch.row.shape[0]
        for k in sums:
            sums[k] += float(out[k]) * m
        n += m
    res = {k: v / max(n, 1) for k, v in sums.items()}
    res["loss"] = cfg.lambda_kl * res["kl"] + cfg.lambda_mag * res["mag_mse"]
    return res


# ----------------------------------------------------------------------------- run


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


def student_groups(model: SutureFormer) -> dict[str, list[torch.nn.Parameter]]:
    """encoder, actor (state encoder + direction head), magnitude head (critics unused)."""
    pol = model.policy
    return {"encoder": list(model.encoder.parameters()),
            "actor": [p for n, p in pol.named_parameters() if not n.startswith("mag_head.")],
            "magnitude": list(pol.mag_head.parameters())}


def resolve_student(cfg: DistillConfig, teacher: Teacher) -> TrainConfig:
    """The student's configuration with the teacher's setting checked and the teacher's
    test-time guidance (extrapolator) adopted: training and test guidance alike."""
    s = cfg.student_config()
    if s.setting != teacher.spec.setting:
        raise DistillError(f"the student is {s.setting}, the teacher {teacher.spec.setting}")
    e = teacher.spec.extrapolator
    return dataclasses.replace(s, training_guidance=f"matched:{e}", extrapolator=e).resolved()


def distill(cfg: DistillConfig | None, data_root: Path, out: Path, resume: bool = False,
            stop_after: int | None = None, log=print, export: bool = True,
            teacher_path: str | None = None) -> dict:
    """Distil (or resume) a run in `out`; returns the summary. As :func:`trainer.train`:
    ``stop_after`` ends after that many epochs with a checkpoint, ``resume`` continues with
    the stored configuration, ``export=False`` skips the bundle. ``teacher_path``
    replaces the configuration's teacher (a new run only)."""
    out = Path(out)
    cfg_path = out / "config.json"
    if resume:
        if not (out / "checkpoint.pt").is_file():
            raise DistillError(f"{out}: no checkpoint.pt to resume from")
        stored = distill_config_from_dict(json.loads(cfg_path.read_text()))
        if cfg is not None and teacher_path:
            cfg = dataclasses.replace(cfg, teacher=teacher_path)
        if cfg is not None and cfg.to_dict() != stored.to_dict():
            diff = sorted(k for k, v in cfg.to_dict().items() if stored.to_dict()[k] != v)
            raise DistillError(f"{cfg_path}: the run was configured differently ({diff})")
        cfg = stored
    else:
        if cfg is None:
            raise DistillError("a new run needs a configuration")
        if teacher_path:
            cfg = dataclasses.replace(cfg, teacher=teacher_path)
        if (out / "checkpoint.pt").exists():
            raise DistillError(f"{out} already holds a run; resume it or choose another folder")
    if not cfg.teacher:
        raise DistillError("no teacher: set `teacher` in the preset or pass --teacher")
    teacher = load_teacher(cfg.teacher)
    figures = check_budget(cfg, teacher.model.arch)
    scfg = resolve_student(cfg, teacher)
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True, warn_only=True)
    if scfg.threads > 0:
        torch.set_num_threads(scfg.threads)
    device = pick_device(scfg)
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        cfg_path.write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    # The teacher's view of the same data: its guidance mode and observation stride.
    tcfg = dataclasses.replace(scfg, guidance_mode=teacher.spec.guidance_mode,
                               obs_stride=teacher.spec.obs_stride)
    e = teacher.spec.extrapolator
    sets = {}
    try:
        for split in ("train", "val"):
            s = prepare_split(open_split(data_root, scfg, split), scfg)
            t = prepare_split(open_split(data_root, tcfg, split), tcfg)
            for d in (s.data, t.data):
                if not d.has_guidance(e):
                    raise DistillError(f"{d.folder}: shards carry no {e} guidance")
            check_aligned(s, t, e)
            sets[split] = (s, t)
    except ShardError as err:
        raise DistillError(str(err)) from err
    shared = val_in_train(sets["train"][0], sets["val"][0])
    if shared:  # distillation always chooses its epoch on validation (lowest loss)
        raise DistillError(overlap_message(sets["train"][0], sets["val"][0], shared))
    kin_folders = []
    if e == "kinematic":  # the bundle will carry the weights: check them now
        kin_folders = [sets[sp][0].data.folder for sp in ("train", "val")]
        if teacher.info["kind"] == "bundle":
            kin_folders.append(Path(teacher.info["path"]))
        try:
            kinematic_source(kin_folders)
        except ValueError as err:
            raise DistillError(str(err)) from err
    t0 = time.perf_counter()
    targets = {split: teacher_targets(teacher, t, tcfg, device) for split, (_, t) in sets.items()}
    log(f"teacher targets in {time.perf_counter() - t0:.1f} s")
    train_set, val_set = sets["train"][0], sets["val"][0]
    student = build_model(scfg).to(device)
    groups = student_groups(student)
    lr0 = base_lr(scfg)
    opt = {g: torch.optim.Adam(ps, lr=lr0[g]) for g, ps in groups.items()}
    best = {"loss": math.inf, "epoch": -1, "model": None, "metrics": None}
    rows: list[dict] = []
    epoch0 = 0
    if resume:
        ck = torch.load(out / "checkpoint.pt", map_location=device, weights_only=False)
        if ck.get("format") != CHECKPOINT_FORMAT:
            raise DistillError(f"{out / 'checkpoint.pt'}: checkpoint format {ck.get('format')}")
        student.load_state_dict(ck["student"])
        for g, o in opt.items():
            o.load_state_dict(ck["opt"][g])
        best, rows, epoch0 = ck["best"], ck["log"], ck["epoch"]
        log(f"resumed {out} after epoch {epoch0}")

    def checkpoint(done: int) -> None:
        _atomic_torch_save({"format": CHECKPOINT_FORMAT, "config": cfg.to_dict(), "epoch": done,
                            "student": student.state_dict(),
                            "opt": {g: o.state_dict() for g, o in opt.items()},
                            "best": best, "log": rows}, out / "checkpoint.pt")

    # No guidance noise: the student's states must be the teacher's (and no trainer
    # rollout states: distillation has the teacher's).
    bcfg = dataclasses.replace(scfg, guidance_noise_fraction=0.0, rollout_share=0.0)
    lengths = np.array([t.n_obs + t.n_pred for t in train_set.data.trajectories])
    _write_csv(out / "log.csv", rows)
    for epoch in range(epoch0, scfg.epochs):
        t_start = time.perf_counter()
        rng = np.random.default_rng([scfg.seed, epoch])
        torch.manual_seed(int(rng.integers(0, 2**62)))
        lrs = {g: lr * lr_factor(scfg, epoch) for g, lr in lr0.items()}
        for g, o in opt.items():
            for pg in o.param_groups:
                pg["lr"] = lrs[g]
        sums: dict[str, float] = {}
        batches = buckets_batches(lengths, scfg.buckets, scfg.batch_size, rng)
        for rows_b in batches:
            student.train()
            batch = make_batch(train_set, rows_b, bcfg, rng, 0.0, e).to(device)
            tgt = _batch_targets(targets["train"], _transitions(train_set, rows_b), device)
            losses = distill_losses(student, batch, tgt, cfg)
            for o in opt.values():
                o.zero_grad(set_to_none=True)
            losses["loss"].backward()
            for g in GROUPS:
                torch.nn.utils.clip_grad_norm_(groups[g], scfg.grad_clip)
                opt[g].step()
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
        row = {"epoch": epoch + 1, "steps": len(batches)}
        row.update({f"lr_{g}": lrs[g] for g in GROUPS})
        row.update({k: v / len(batches) for k, v in sums.items()})
        if (epoch + 1) % scfg.validate_every == 0 or epoch + 1 == scfg.epochs:
            vk = evaluate_kl(student, val_set, targets["val"], cfg, scfg, device)
            metrics = validate(student, val_set, scfg, device)
            row.update(val_loss=vk["loss"], val_kl=vk["kl"], val_mag_mse=vk["mag_mse"],
                       val_ade=metrics["ade"], val_fde=metrics["fde"], val_fd=metrics["fd"],
                       val_n=metrics["n"])
            if vk["loss"] < best["loss"]:  # strictly lower; NaN never wins
                best = {"loss": vk["loss"], "epoch": epoch + 1, "metrics": {**metrics, **vk},
                        "model": copy.deepcopy(student.state_dict())}
                row["best"] = 1
        row["seconds"] = round(time.perf_counter() - t_start, 3)
        rows.append(row)
        _write_csv(out / "log.csv", rows)
        log(" ".join(f"{k}={v:.5g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
        done = epoch + 1
        if done % scfg.checkpoint_every == 0 or done == scfg.epochs or done == stop_after:
            checkpoint(done)
        if stop_after is not None and done >= stop_after and done < scfg.epochs:
            return {"stopped_after": done}
    summary = {"best_epoch": best["epoch"], "best_val_loss": best["loss"], "epochs_run": len(rows)}
    if export:
        model = copy.deepcopy(student).cpu()
        if best["model"] is not None:
            model.load_state_dict({k: v.cpu() for k, v in best["model"].items()})
        training = {
            "preset": cfg.preset,
            "generator": "models/train/distill.py",
            "method": "distillation (method.md §9)",
            "teacher": teacher.info,
            "training_guidance": scfg.training_guidance,
            "distillation": {"lambda_kl": cfg.lambda_kl, "lambda_mag": cfg.lambda_mag,
                             "lambda_bc": cfg.lambda_bc, "rollout_states": cfg.rollout_states},
            "budget": figures,
            "obs_stride": scfg.obs_stride,
            "config": cfg.to_dict(),
            "data": {"train": train_set.data.summary(), "val": val_set.data.summary()},
            "best_epoch": best["epoch"],
            "validation": {"protocol": "keyframe", "guidance": scfg.extrapolator,
                           **(best["metrics"] or {})},
            "epochs_run": len(rows),
            "torch": torch.__version__,
        }
        write_bundle(model, model_spec(scfg, model.arch), out / "bundle", cfg.name, training,
                     kinematic_from=kin_folders)
        summary["bundle"] = str(out / "bundle")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
