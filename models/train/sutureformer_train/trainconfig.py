"""Training configuration: presets are TOML files (``models/train/presets/``).

A preset may ``extends = "<other preset>"`` and then lists only what it changes.
Ablations (``presets/ablations/``) are one-value overlays applied on top of a preset
(``--ablation no-cql``); ``--set key=value`` overrides any value. The resolved
configuration (every value, the setting's constants filled in) is what a run stores in
``config.json``, its checkpoints and the bundle's ``model.json`` training record.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .config import DELTA_MAX, EXTRAPOLATORS, GUIDANCE_MODES, PRESETS, SETTINGS, Architecture

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"
ABLATION_DIR = PRESET_DIR / "ablations"

#: Temporal-dropout probability per setting (method.md §8; it belongs to the setting).
TEMPORAL_DROPOUT = {"kf6": 0.2, "kf3": 0.1}
#: Extrapolators the `matched` guidance may name: every test-time extrapolator, the learned
#: `kinematic` one included (its shards' `guidance_kinematic` is out-of-fold on train).
MATCHED_EXTRAPOLATORS = EXTRAPOLATORS
#: Architecture keys a configuration may leave out (their defaults apply); they are written
#: to the resolved configuration only when they differ from the default, so the stored
#: configurations of runs made before they existed are unchanged.
OPTIONAL_ARCH = {"step_inputs": 1}
#: `step_loss` values (see TrainConfig.step_loss).
STEP_LOSSES = ("magnitude", "pixel")
#: Which epoch a run exports (TrainConfig.select).
SELECTIONS = ("best", "last")


class ConfigError(ValueError):
    """An invalid preset, overlay or override (message names the key and the file)."""


@dataclass
class TrainConfig:
    """Every value a run uses. Defaults are the `paper` preset's method constants."""

    name: str = ""
    description: str = ""
    setting: str = "kf6"
    #: Guidance-channel mode of the shards and the bundle (method.md §4).
    guidance_mode: str = "window"
    #: `oracle` or `matched:<extrapolator>` (method.md §8.1).
    training_guidance: str = "oracle"
    #: Test-time extrapolator recorded in the bundle; `matched:<e>` forces `e`.
    extrapolator: str = "quadratic"
    #: `matched` mixture variant: fraction of samples with oracle guidance at epoch 0,
    #: annealed linearly to 0 at `oracle_mix_epochs` (0 = no mixture).
    oracle_mix: float = 0.0
    oracle_mix_epochs: int = 0
    #: Guidance noise: N(0, std²) on all steps of this fraction of samples (clamped). The
    #: oracle recipe's cure; under `matched` ours v2 sets the fraction to 0 (no noise at all).
    guidance_noise_std: float = 0.02
    guidance_noise_fraction: float = 0.5
    #: Observed-frame stride the shards must have been prepared with (data-format.md §4).
    obs_stride: int = 1
    #: Architecture: a preset name of config.PRESETS or a table of sizes (optional `base`).
    arch: dict = field(default_factory=lambda: {"base": "teacher"})
    dropout: float = 0.1
    #: False: RGB channels zeroed in training and validation, and the first convolution's
    #: RGB weights zeroed in the bundle, so every runtime ignores RGB (`no-vision`).
    vision: bool = True
    epochs: int = 100
    batch_size: int = 8
    buckets: int = 10
    lr_encoder: float = 1e-4
    lr_actor: float = 3e-4
    lr_critic: float = 3e-4
    lr_magnitude: float = 3e-4
    #: Cosine schedule per epoch from the learning rate down to this fraction of it.
    lr_final_fraction: float = 0.01
    grad_clip: float = 1.0
    gamma: float = 0.95
    alpha: float = 0.2
    alpha_cql: float = 0.01
    lambda_bc: float = 1.0
    lambda_mag: float = 100.0
    #: The magnitude part of the actor's loss (method.md §8, §8.3). `magnitude`: the
    #: release's `lambda_mag MSE(m, m*)` in normalised units. `pixel` (ours v2): the squared
    #: error of the realised step, |p_k + m Σ_a π_a u_a − p*_k|², in pixels of the
    #: transition's clip ((W−1, H−1), method.md §1), summed over x and y and averaged over
    #: the policy subset, weighted by `lambda_step`; its gradient reaches both heads and the
    #: encoders, `lambda_mag` is then unused. The direction cross-entropy stays in both.
    #: `log.csv` has both columns (`mag_loss`, `step_loss`) whichever is trained.
    step_loss: str = "magnitude"
    lambda_step: float = 0.1
    n_step: int = 3
    tau: float = 0.005
    policy_subset: int = 2048
    #: False: the `bc` ablation (BC + magnitude only; critics are not trained).
    policy_loss: bool = True
    #: `cql` (method.md §8) or `regress`: the paper's BC baseline `bc-regress` — the same
    #: encoder and heads, trained only by the squared error of the rolled-out future
    #: coordinates (the differentiable rollout of §6 from the last observed point, no
    #: teacher forcing, no action labels, no critics), so its bundle runs everywhere.
    objective: str = "cql"
    #: `regress`: the rolled-out position enters the next step's state encoders detached
    #: (method.md §8.3: the coordinate features' derivatives explode through ~50 steps
    #: otherwise); the error still flows through each step's m and d and the additive
    #: chain of positions. False reproduces the first `bc-regress` runs.
    regress_detach: bool = True
    #: Rollout states (method.md §8.1, DAgger-style): each batch the current policy is
    #: rolled out without gradient from the last kept observed point with the batch's
    #: guidance (§6), and for each trajectory drawn with this probability the start p_k of
    #: every transition k >= 1 becomes the visited q_k, relabelled with the expert
    #: transition toward the same target p*_k (action of Δ = p*_k − q_k by core's rule,
    #: magnitude |Δ|, not clipped). Relabelled transitions feed the BC, step/magnitude and
    #: actor losses only; the critics train on the teacher-forced transitions. 0 = off.
    rollout_share: float = 0.0
    #: Exponential moving average of the encoder and policy (every floating parameter and
    #: the BatchNorm running statistics), updated after every batch with decay
    #: min(ema_decay, (1 + t) / (10 + t)) at update t (a warm-up, so early epochs are not
    #: dominated by the initialisation); validation and the exported bundle use it, and it
    #: is part of checkpoint.pt. 0 = off.
    ema_decay: float = 0.0
    #: Warm start (warm_start.py): a bundle folder (relative to the repository root or
    #: absolute) whose encoder and policy weights start the run, its BatchNorm statistics
    #: re-derived from the train split's frames; the critics start fresh. The bundle's
    #: architecture must equal the run's; its name and weights SHA-256 enter the training
    #: record. "" = the seeded initialisation.
    init_bundle: str = ""
    #: Which epoch's model the bundle is: `best` (the strictly lowest validation keyframe
    #: ADE) or `last` (the final epoch's, validation only logged). `last` is what a run
    #: whose train shards also hold the validation trajectories must use (prepare
    #: --splits with the val patients in train: the final retraining on every labelled
    #: patient once the recipe is fixed); with `best` such a run is refused, since the
    #: selection would read the training data.
    select: str = "best"
    #: Coordinate jitter: N(0, std²) on the encoder's observed coordinates only (normalised
    #: units; 0.002 ≈ 2.5 px on a 1264-px-wide clip; ours v2 0.0004 ≈ 0.5 px). 0 = none.
    coord_jitter: float = 0.002
    brightness: float = 0.1
    #: Filled in from the setting (kf6 0.2, kf3 0.1); a preset must not set it.
    temporal_dropout: float | None = None
    temporal_dropout_min_obs: int = 4
    delta_max: float | None = None
    seed: int = 0
    #: Torch intra-op threads (results are deterministic for a fixed count).
    threads: int = 2
    device: str = "cpu"
    checkpoint_every: int = 5
    validate_every: int = 1
    #: Set by the loader: the preset chain and overlays this configuration came from.
    preset: str = ""

    def architecture(self) -> Architecture:
        a = dict(self.arch)
        base = a.pop("base", None)
        if base is not None and base not in PRESETS:
            raise ConfigError(f"arch.base {base!r} is not one of {sorted(PRESETS)}")
        start = dataclasses.asdict(PRESETS[base]) if base else dict(OPTIONAL_ARCH)
        unknown = set(a) - set(Architecture.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"arch: unknown keys {sorted(unknown)}")
        start.update(a)
        missing = set(Architecture.__dataclass_fields__) - set(start)
        if missing:
            raise ConfigError(f"arch: no base and missing sizes {sorted(missing)}")
        try:
            return Architecture.from_dict(start)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"arch: {e}") from e

    @property
    def guidance_kind(self) -> str:
        return self.training_guidance.split(":", 1)[0]

    @property
    def matched_extrapolator(self) -> str | None:
        if self.guidance_kind != "matched":
            return None
        return self.training_guidance.split(":", 1)[1]

    def validate(self) -> None:
        if self.setting not in SETTINGS:
            raise ConfigError(f"setting {self.setting!r} not in {SETTINGS}")
        if self.guidance_mode not in GUIDANCE_MODES:
            raise ConfigError(f"guidance_mode {self.guidance_mode!r} not in {GUIDANCE_MODES}")
        kind = self.guidance_kind
        if self.oracle_mix and self.oracle_mix_epochs < 1:
            raise ConfigError("oracle_mix needs oracle_mix_epochs >= 1 (it is annealed to 0)")
        if kind == "oracle":
            if self.training_guidance != "oracle":
                raise ConfigError("training_guidance: `oracle` takes no extrapolator")
            if self.oracle_mix:
                raise ConfigError("oracle_mix is a variant of `matched` guidance")
        elif kind == "matched":
            e = self.matched_extrapolator
            if e not in MATCHED_EXTRAPOLATORS:
                raise ConfigError(f"training_guidance matched:{e}: extrapolator not in "
                                  f"{MATCHED_EXTRAPOLATORS}")
            if e != self.extrapolator:
                raise ConfigError(f"matched:{e} trains on {e}'s guidance, so the bundle's "
                                  f"extrapolator must be {e!r}, not {self.extrapolator!r}")
        else:
            raise ConfigError(f"training_guidance {self.training_guidance!r}: oracle or matched:<e>")
        if self.extrapolator not in EXTRAPOLATORS:
            raise ConfigError(f"extrapolator {self.extrapolator!r} not in {EXTRAPOLATORS}")
        checks = [
            ("obs_stride", self.obs_stride >= 1), ("epochs", self.epochs >= 1),
            ("batch_size", self.batch_size >= 1), ("buckets", self.buckets >= 1),
            ("n_step", self.n_step >= 1), ("policy_subset", self.policy_subset >= 1),
            ("checkpoint_every", self.checkpoint_every >= 1),
            ("validate_every", self.validate_every >= 1), ("threads", self.threads >= 0),
            ("dropout", 0.0 <= self.dropout < 1.0), ("tau", 0.0 < self.tau <= 1.0),
            ("gamma", 0.0 <= self.gamma <= 1.0), ("oracle_mix", 0.0 <= self.oracle_mix <= 1.0),
            ("guidance_noise_fraction", 0.0 <= self.guidance_noise_fraction <= 1.0),
            ("lr_final_fraction", 0.0 <= self.lr_final_fraction <= 1.0),
            ("device", self.device in ("cpu", "cuda", "auto")),
            ("objective", self.objective in ("cql", "regress")),
            ("step_loss", self.step_loss in STEP_LOSSES),
            ("lambda_step", math.isfinite(self.lambda_step) and self.lambda_step >= 0.0),
            ("coord_jitter", math.isfinite(self.coord_jitter) and self.coord_jitter >= 0.0),
            ("guidance_noise_std", math.isfinite(self.guidance_noise_std)
             and self.guidance_noise_std >= 0.0),
            ("rollout_share", 0.0 <= self.rollout_share <= 1.0),
            ("ema_decay", 0.0 <= self.ema_decay < 1.0),
            ("select", self.select in SELECTIONS),
        ]
        for key, ok in checks:
            if not ok:
                raise ConfigError(f"{key} = {getattr(self, key)!r} is out of range")
        if self.rollout_share > 0 and self.objective != "cql":
            raise ConfigError("rollout_share relabels transitions of the `cql` objective; "
                              "`regress` already trains on its own rollout")
        self.architecture()

    def resolved(self) -> "TrainConfig":
        """A copy with the setting's constants filled in and the architecture expanded."""
        c = dataclasses.replace(self)
        for f in dataclasses.fields(c):  # TOML integers in float fields become floats
            v = getattr(c, f.name)
            if isinstance(f.default, float) and isinstance(v, int) and not isinstance(v, bool):
                setattr(c, f.name, float(v))
        if c.temporal_dropout is None:
            c.temporal_dropout = TEMPORAL_DROPOUT[c.setting]
        if c.delta_max is None:
            c.delta_max = DELTA_MAX[c.setting]
        if c.temporal_dropout != TEMPORAL_DROPOUT[c.setting] or c.delta_max != DELTA_MAX[c.setting]:
            raise ConfigError("temporal_dropout and delta_max belong to the setting "
                              f"({c.setting}); presets must not change them")
        c.arch = {k: list(v) if isinstance(v, tuple) else v
                  for k, v in dataclasses.asdict(self.architecture()).items()
                  if not (k in OPTIONAL_ARCH and v == OPTIONAL_ARCH[k])}
        c.validate()
        return c

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}
#: Keys a preset file must not set (the loader or the setting owns them).
RESERVED = {"preset", "temporal_dropout", "delta_max"}


def _check_types(values: dict, where: str) -> None:
    for k, v in values.items():
        if k == "extends":
            continue
        if k not in FIELDS:
            raise ConfigError(f"{where}: unknown key {k!r}")
        if k in RESERVED:
            owner = "the loader" if k == "preset" else "the setting (method.md §8.2)"
            raise ConfigError(f"{where}: {k!r} belongs to {owner} and cannot be set")
        default = FIELDS[k].default if FIELDS[k].default is not dataclasses.MISSING else None
        if k == "arch":
            if not isinstance(v, (str, dict)):
                raise ConfigError(f"{where}: arch must be a preset name or a table")
        elif isinstance(default, bool):
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: {k} must be true or false")
        elif isinstance(default, float):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}: {k} must be a number")
        elif isinstance(default, int):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{where}: {k} must be an integer")
        elif isinstance(default, str) and not isinstance(v, str):
            raise ConfigError(f"{where}: {k} must be a string")


def _read(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(f"{path}: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: {e}") from e


def preset_values(name: str, _seen: tuple = ()) -> dict:
    """The merged values of a preset file and the presets it extends."""
    path = Path(name) if name.endswith(".toml") else PRESET_DIR / f"{name}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in PRESET_DIR.glob("*.toml"))
        raise ConfigError(f"preset {name!r}: no file {path} (presets: {known})")
    if name in _seen:
        raise ConfigError(f"preset {name!r} extends itself ({' -> '.join(_seen)})")
    values = _read(path)
    _check_types(values, str(path))
    parent = values.pop("extends", None)
    merged = preset_values(parent, (*_seen, name)) if parent else {}
    merged.update(values)
    return merged


def parse_override(text: str) -> tuple[str, object]:
    """``key=value`` with a TOML value (bare words are strings)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected key=value")
    key, raw = (s.strip() for s in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def load_config(preset: str, ablations: list[str] = (), overrides: dict | None = None) -> TrainConfig:
    """Preset (with its `extends` chain), then ablation overlays, then overrides; resolved."""
    values = preset_values(preset)
    label = [Path(preset).stem]
    for ab in ablations:
        path = ABLATION_DIR / f"{ab}.toml"
        if not path.is_file():
            known = sorted(p.stem for p in ABLATION_DIR.glob("*.toml"))
            raise ConfigError(f"ablation {ab!r}: no file {path} (ablations: {known})")
        overlay = _read(path)
        _check_types(overlay, str(path))
        if "extends" in overlay:
            raise ConfigError(f"{path}: an ablation is an overlay and extends nothing")
        values.update(overlay)
        label.append(ab)
    overrides = dict(overrides or {})
    _check_types(overrides, "--set")
    values.update(overrides)
    if isinstance(values.get("arch"), str):
        values["arch"] = {"base": values["arch"]}
    cfg = TrainConfig(**values)
    cfg.preset = "+".join(label)
    if not cfg.name:
        cfg.name = cfg.preset
    return cfg.resolved()


def config_from_dict(d: dict) -> TrainConfig:
    """Rebuild a resolved configuration (config.json, a checkpoint) exactly."""
    unknown = set(d) - set(FIELDS)
    if unknown:
        raise ConfigError(f"unknown configuration keys {sorted(unknown)}")
    return TrainConfig(**d).resolved()
