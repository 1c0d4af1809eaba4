"""Architecture sizes and bundle settings of the SutureFormer family (method.md §5).

Every size of the network lives in :class:`Architecture`; the teacher preset is the
reference, the student preset a cheaper member of the same family. Values that the
method ties to a setting (``delta_max``) or to the data (``guidance_mode``) live in
:class:`ModelSpec` and are written to the bundle manifest, never assumed by a runtime.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

#: Format version of the bundle manifest and of the weight naming (WEIGHTS.md).
FORMAT_VERSION = 1

#: Manifest format version of a bundle guided by the `kinematic` extrapolator: such a bundle
#: also carries the predictor's weights (``kinematic.safetensors``, listed in ``files``).
#: Every other bundle keeps :data:`FORMAT_VERSION`, so existing bundles are unchanged.
KINEMATIC_FORMAT_VERSION = 2

#: Horizon scale ν (frames) of the step input's `n_pred / ν` column (method.md §8.3).
HORIZON_SCALE = 64.0

#: Widths of the policy's step input (:func:`model.step_input`): 1 = `[k/n_pred]` (method.md
#: §5, every runtime), 3 = `[k/n_pred, (k+1)/n_pred, n_pred/ν]` (§8.3, training-side
#: experiment; the Rust runtimes do not read it yet).
STEP_INPUTS = (1, 3)

#: Crop edge in pixels (method.md §4); fixed by the ONNX contract.
CROP_SIZE = 128

#: Number of discrete actions (method.md §5 action table).
N_ACTIONS = 9

#: LayerNorm and BatchNorm epsilon (method.md §5).
NORM_EPS = 1e-5

#: delta_max per setting, in normalised units (method.md §5). Recorded in the manifest.
DELTA_MAX = {"kf6": 0.05, "kf3": 0.07}

GUIDANCE_MODES = ("window", "causal")
SETTINGS = ("kf6", "kf3")
#: Test-time extrapolators (method.md §7). `kinematic` is the learned ridge predictor: its
#: guidance comes from the shards' `guidance_kinematic` and its weights travel in the bundle.
EXTRAPOLATORS = ("quadratic", "hold", "constant-velocity", "circle", "kinematic")


@dataclass(frozen=True)
class Architecture:
    """Sizes of one member of the family. Defaults are the reference (teacher) sizes."""

    #: Input channels followed by the output channels of each 3x3 convolution.
    cnn_channels: tuple[int, ...] = (4, 32, 32, 64, 64, 128, 128)
    #: Stride of each convolution (padding is always 1).
    cnn_strides: tuple[int, ...] = (1, 2, 1, 2, 1, 2)
    #: Width of the per-frame feature after the CNN projection.
    cnn_feat: int = 256
    #: Frequencies 2^0 .. 2^(n-1) per axis in the sinusoidal coordinate encoding.
    coord_freqs: int = 16
    coord_hidden: int = 128
    coord_out: int = 64
    d_model: int = 256
    n_heads: int = 8
    d_ff: int = 512
    n_layers: int = 4
    #: Rows of the learned absolute position table (maximum observed frames).
    max_len: int = 512
    step_dim: int = 32
    dir_hidden: tuple[int, ...] = (256, 128)
    mag_hidden: tuple[int, ...] = (128, 64)
    critic_hidden: int = 256
    #: Width of the step input (:data:`STEP_INPUTS`). Written to the manifest and the
    #: weights' metadata only when it is not 1, so bundles of width 1 are unchanged.
    step_inputs: int = 1

    def __post_init__(self) -> None:
        if self.cnn_channels[0] != 4:
            raise ValueError("the CNN input has 4 channels (RGB + guidance)")
        if len(self.cnn_strides) != len(self.cnn_channels) - 1:
            raise ValueError("one stride per convolution")
        if self.d_model % self.n_heads != 0:
            raise ValueError("d_model must be a multiple of n_heads")
        if self.step_inputs not in STEP_INPUTS:
            raise ValueError(f"step_inputs must be one of {STEP_INPUTS}")

    @property
    def d_head(self) -> int:
        return self.d_model // self.n_heads

    @property
    def coord_in(self) -> int:
        return 4 * self.coord_freqs

    @property
    def d_state(self) -> int:
        """Width of the policy state: z_ctx, three coordinate encodings, step feature."""
        return self.d_model + 3 * self.coord_out + self.step_dim

    def cnn_out_size(self, crop: int = CROP_SIZE) -> int:
        s = crop
        for stride in self.cnn_strides:
            s = (s + 2 - 3) // stride + 1
        return s

    def to_dict(self) -> dict:
        """Sizes plus the fixed choices, as written to model.json and safetensors metadata."""
        d = asdict(self)
        d = {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
        if d["step_inputs"] == 1:  # the default: absent, as in every bundle before it
            del d["step_inputs"]
        d.update(
            d_head=self.d_head,
            coord_in=self.coord_in,
            d_state=self.d_state,
            n_actions=N_ACTIONS,
            conv_kernel=3,
            conv_padding=1,
            norm_eps=NORM_EPS,
            activation_cnn="relu",
            activation_ff="gelu_erf",
            transformer_norm="post",
            attention_mask="causal+padding",
        )
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_dict(cls, d: dict) -> "Architecture":
        names = {f for f in cls.__dataclass_fields__}
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
        return cls(**kw)


#: Reference sizes (method.md §5).
TEACHER = Architecture()

#: Default student: same topology, half-width CNN with a stride-2 first convolution
#: (128→64→32→32→16→16→8), d_model 128 / 4 heads / ff 256 / 2 layers, narrower coordinate
#: encoders, step feature and heads. About 15x fewer CNN multiply-adds per frame than the
#: teacher (18.9 M vs 283 M). The distilled, stream-sized student of the bundles has its own
#: sizes in presets/distill/*.toml (budgets: budget.py).
STUDENT = Architecture(
    cnn_channels=(4, 16, 16, 32, 32, 64, 64),
    cnn_strides=(2, 2, 1, 2, 1, 2),
    cnn_feat=128,
    coord_hidden=64,
    coord_out=32,
    d_model=128,
    n_heads=4,
    d_ff=256,
    n_layers=2,
    step_dim=16,
    dir_hidden=(128, 64),
    mag_hidden=(64, 32),
    critic_hidden=128,
)

PRESETS = {"teacher": TEACHER, "student": STUDENT}


@dataclass(frozen=True)
class ModelSpec:
    """Everything a bundle records about a model besides its weights."""

    arch: Architecture
    setting: str
    guidance_mode: str
    delta_max: float
    extrapolator: str = "quadratic"
    crop_size: int = CROP_SIZE
    #: Observation stride S (data-format.md §4): frames 0, S, 2S, … and the last enter
    #: the encoder, each at its frame index's position-embedding row.
    obs_stride: int = 1

    def __post_init__(self) -> None:
        if self.setting not in SETTINGS:
            raise ValueError(f"setting must be one of {SETTINGS}")
        if self.guidance_mode not in GUIDANCE_MODES:
            raise ValueError(f"guidance_mode must be one of {GUIDANCE_MODES}")
        if self.extrapolator not in EXTRAPOLATORS:
            raise ValueError(f"extrapolator must be one of {EXTRAPOLATORS}")
        if not 1 <= self.obs_stride <= 512:
            raise ValueError("obs_stride must be in 1..=512")
        if self.crop_size != CROP_SIZE:
            raise ValueError("the ONNX contract fixes the crop at 128x128")

    @classmethod
    def for_setting(cls, arch: Architecture, setting: str, guidance_mode: str, **kw) -> "ModelSpec":
        """Spec with the method's delta_max for `setting` (kf6: 0.05, kf3: 0.07)."""
        return cls(arch=arch, setting=setting, guidance_mode=guidance_mode,
                   delta_max=DELTA_MAX[setting], **kw)
