"""Golden bundles for cross-runtime tests (tests/golden/, see its README).

Each golden folder is a full model bundle with seeded random weights plus
``inputs.safetensors`` and ``outputs.safetensors``. Everything is a pure function of the
constants in this module, so regenerating gives identical bytes.

A folder guided by the learned ``kinematic`` predictor (method.md §7, §8.3) also carries
``kinematic.safetensors`` (:func:`golden_kinematic`, written by :mod:`.kinematic`), its
manifest has format version 2 and lists that file, and its inputs hold the keyframe flags
of the observed frames (``is_keyframe``), which the predictor reads.
"""

from __future__ import annotations

import dataclasses

from pathlib import Path

import numpy as np
import torch

from . import st
from .bundle import compare_bundle, inference_copy, write_bundle
from .config import CROP_SIZE, DELTA_MAX, Architecture, ModelSpec
from .kinematic import Kinematic, Layout
from .model import SutureFormer, step_input
from .reference import circle_guidance, guidance_bytes, kept_frames, quadratic_guidance, rollout
from .shards import KINEMATIC_FILE

#: Reduced-width variants of the two topologies, so four bundles total about 3 MB.
#: Teacher-shaped: the reference topology (6 convs with strides 1,2,1,2,1,2 at full
#: resolution, 8 heads, 4 post-norm layers, 512-row position table) at narrow widths.
#: Student-shaped: the student topology (strides 2,2,1,2,1,2, 4 heads, 2 layers).
GOLDEN_ARCHS = {
    "teacher": Architecture(
        cnn_channels=(4, 8, 8, 16, 16, 32, 32), cnn_strides=(1, 2, 1, 2, 1, 2), cnn_feat=64,
        coord_hidden=32, coord_out=16, d_model=32, n_heads=8, d_ff=64, n_layers=4,
        step_dim=8, dir_hidden=(64, 32), mag_hidden=(32, 16), critic_hidden=32,
    ),
    "student": Architecture(
        cnn_channels=(4, 4, 4, 8, 8, 16, 16), cnn_strides=(2, 2, 1, 2, 1, 2), cnn_feat=32,
        coord_hidden=16, coord_out=8, d_model=16, n_heads=4, d_ff=32, n_layers=2,
        step_dim=8, dir_hidden=(32, 16), mag_hidden=(16, 8), critic_hidden=16,
    ),
}
GOLDEN_SETTING = {"teacher": "kf6", "student": "kf3"}
WEIGHT_SEED = {"teacher": 1001, "student": 1002}
INPUT_SEED = 2001
MODES = ("window", "causal")

#: Every golden folder: (shape, guidance mode, extrapolator, observation stride). The
#: first four are the two topologies in both modes; `student-causal-s3` streams with
#: observation stride 3 (data-format.md §4); `student-window-circle` is guided by the
#: circle extrapolator (its sample 1 is near-collinear, so the quadratic fallback runs too);
#: `student-causal-kinematic` (setting kf6, :data:`FOLDER_SETTING`) by the kinematic
#: predictor of :func:`golden_kinematic`; `student-causal-horizon` is the same with the
#: horizon in the state (`step_inputs = 3`, :data:`FOLDER_ARCH`: method.md §8.3).
GOLDEN = {
    "teacher-window": ("teacher", "window", "quadratic", 1),
    "teacher-causal": ("teacher", "causal", "quadratic", 1),
    "student-window": ("student", "window", "quadratic", 1),
    "student-causal": ("student", "causal", "quadratic", 1),
    "student-causal-s3": ("student", "causal", "quadratic", 3),
    "student-window-circle": ("student", "window", "circle", 1),
    "student-causal-kinematic": ("student", "causal", "kinematic", 1),
    "student-causal-horizon": ("student", "causal", "kinematic", 1),
}
#: Folders whose architecture differs from their shape's (GOLDEN_ARCHS) by these values.
FOLDER_ARCH = {"student-causal-horizon": {"step_inputs": 3}}
#: Folders whose setting is not their shape's (GOLDEN_SETTING): the kinematic predictor
#: of a kf6 bundle has kf6's 6 keyframe slots.
FOLDER_SETTING = {"student-causal-kinematic": "kf6", "student-causal-horizon": "kf6"}
#: Keyframe slots of each setting (core's `Setting::observed_keyframes`).
SETTING_KEYFRAMES = {"kf6": 6, "kf3": 3}
#: The golden kinematic predictor: anchors (as the CLI's fit) and seed.
KINEMATIC_ANCHORS = 12
KINEMATIC_SEED = 1003

#: Frame size of the golden clip (W, H); coordinates divide by (W-1, H-1).
FRAME_SIZE = (320, 240)
#: Observed tip pixels (x, y) and confidences, per sample. The confidences are not
#: multiples of 1/255 (they are densification confidences, method.md §3), so the guidance
#: channel is quantised to round(255 c) / 255 on every runtime (method.md §4): the native
#: f32 path must reproduce the stored bytes.
#: Sample 0: 5 frames; its last point lands on the crop's right border seen from frame 0.
#: Sample 1: 3 frames (2 padded); its third point lies outside frame 0's crop, and the
#: linear extrapolation runs off the bottom edge (tests clamping).
TRAJECTORIES = [
    ([(150, 120), (163, 112), (178, 103), (196, 96), (213, 92)], [1.0, 0.9, 0.6375, 0.7875, 1.0]),
    ([(60, 170), (100, 205), (140, 236)], [1.0, 0.45, 1.0]),
]
T_MAX = 5
N_PRED = 7


def folder_setting(folder: str) -> str:
    """The setting of a golden folder: its shape's, unless :data:`FOLDER_SETTING` says."""
    return FOLDER_SETTING.get(folder, GOLDEN_SETTING[GOLDEN[folder][0]])


def folder_arch(folder: str) -> Architecture:
    """The architecture of a golden folder: its shape's, with :data:`FOLDER_ARCH`'s values."""
    return dataclasses.replace(GOLDEN_ARCHS[GOLDEN[folder][0]], **FOLDER_ARCH.get(folder, {}))


def golden_model(shape: str, setting: str | None = None, arch: Architecture | None = None) -> SutureFormer:
    """Seeded random model with non-trivial BatchNorm statistics and norm parameters
    (`delta_max` of `setting`, by default the shape's; the tensors do not depend on it);
    `arch` replaces the shape's architecture (a folder's, :func:`folder_arch`)."""
    arch = arch or GOLDEN_ARCHS[shape]
    torch.manual_seed(WEIGHT_SEED[shape])
    model = SutureFormer(arch, DELTA_MAX[setting or GOLDEN_SETTING[shape]])
    g = torch.Generator().manual_seed(WEIGHT_SEED[shape] + 1)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.2)
                m.running_var.copy_(torch.rand(m.num_features, generator=g) * 1.5 + 0.5)
                m.weight.copy_(1.0 + torch.randn(m.num_features, generator=g) * 0.2)
                m.bias.copy_(torch.randn(m.num_features, generator=g) * 0.2)
            elif isinstance(m, torch.nn.LayerNorm):
                m.weight.copy_(1.0 + torch.randn(m.weight.shape, generator=g) * 0.2)
                m.bias.copy_(torch.randn(m.bias.shape, generator=g) * 0.2)
        model.encoder.pos_table.copy_(torch.randn(model.encoder.pos_table.shape, generator=g) * 0.5)
    return model.eval()


def golden_kinematic(keyframes: int = SETTING_KEYFRAMES["kf6"]) -> Kinematic:
    """The golden kinematic predictor (layout: `keyframes` slots, 12 anchors, no scene),
    a pure function of :data:`KINEMATIC_SEED`: plausible, not fitted. Feature means and
    scales are drawn around each feature's typical size; the map continues the path at
    0.6 times the velocity since keyframe slot 1 plus 0.4 times the history's mean
    velocity (features `(c_1 - p)·P/d_1` and `(q_9 - p)·P/9`, linearly over the anchors),
    plus N(0, 0.001²) on every standardised weight and on the biases, so every feature
    (each keyframe slot, `P`, `n`) moves the goals."""
    layout = Layout(keyframes, KINEMATIC_ANCHORS, 0)
    nf, no, a = layout.n_features, layout.n_outputs, layout.anchors
    rng = np.random.default_rng(KINEMATIC_SEED)
    typical = np.empty(nf)
    typical[:2] = 0.5  # p
    typical[2:20] = 0.1  # q_i - p
    typical[20:22] = 0.3  # (q_9 - p) P / 9
    slot1 = 22 + 6  # first feature of keyframe slot 1
    for j in range(keyframes):
        b = 22 + 6 * j
        typical[b:b + 6] = [0.2, 0.2, 20.0, 1.0, 0.3, 0.3]  # c_j - p, d_j, d_j / P, velocity
    typical[22 + 6 * keyframes:] = [30.0, 60.0]  # P, n
    mean = typical * rng.uniform(-0.5, 0.5, nf)
    scale = typical * rng.uniform(0.5, 1.5, nf)
    noise_w = rng.standard_normal((no, nf)) * 0.001
    noise_b = rng.standard_normal(no) * 0.001
    # Raw-feature coefficients: output o = Σ c[o, f] x_f = Σ c[o, f] scale_f z_f + Σ c[o, f] mean_f.
    terms = []
    for k in range(a):
        frac = (k + 1) / a
        for axis in range(2):
            terms += [(2 * k + axis, slot1 + 4 + axis, -0.6 * frac), (2 * k + axis, 20 + axis, -0.4 * frac)]
    weight = noise_w.copy()
    bias = noise_b.copy()
    for o, f, c in terms:  # plain float arithmetic: the same bits on every machine
        weight[o, f] = float(weight[o, f]) + c * float(scale[f])
        bias[o] = float(bias[o]) + c * float(mean[f])
    return Kinematic(layout, mean.astype(np.float32), scale.astype(np.float32),
                     weight.astype(np.float32), bias.astype(np.float32))


def golden_inputs(shape: str, mode: str, keyframes: bool = False,
                  step_inputs: int = 1) -> dict[str, torch.Tensor]:
    """The input batch: B=2 observations (5 and 3 valid frames) and a B=3 policy batch
    (steps 3 of 6, 6 of 7 and 0 of 1, as `step_inputs`-wide step inputs); with
    `keyframes`, also `is_keyframe` (u8 [B,T]: 1 on the observed frames of confidence 1,
    the keyframes of method.md §3; 0 elsewhere and on padding)."""
    W, H = FRAME_SIZE
    b = len(TRAJECTORIES)
    g = torch.Generator().manual_seed(INPUT_SEED)
    rgb = torch.randint(0, 256, (b, T_MAX, 3, CROP_SIZE, CROP_SIZE), generator=g, dtype=torch.uint8)
    crops = torch.zeros(b, T_MAX, 4, CROP_SIZE, CROP_SIZE, dtype=torch.uint8)
    obs_px = torch.zeros(b, T_MAX, 2, dtype=torch.int32)
    obs_conf = torch.zeros(b, T_MAX)
    mask = torch.zeros(b, T_MAX)
    n_obs = torch.zeros(b, dtype=torch.int64)
    for i, (pts, q) in enumerate(TRAJECTORIES):
        n = len(pts)
        px = np.array(pts, np.int64)
        conf = np.array(q, np.float32)
        n_obs[i] = n
        mask[i, :n] = 1.0
        obs_px[i, :n] = torch.from_numpy(px.astype(np.int32))
        obs_conf[i, :n] = torch.from_numpy(conf)
        for t in range(n):
            crops[i, t, :3] = rgb[i, t]
            crops[i, t, 3] = torch.from_numpy(guidance_bytes(px, conf, t, mode))
    scale = torch.tensor([W - 1, H - 1], dtype=torch.float32)
    coords = obs_px.to(torch.float32) / scale * mask[..., None]
    d = GOLDEN_ARCHS[shape].d_model
    gp = torch.Generator().manual_seed(INPUT_SEED + 1 + d)
    pos = torch.tensor([[0.25, 0.5], [0.9, 0.1], [0.0, 0.0]])
    goal = torch.tensor([[0.25, 0.5], [0.6, 0.3], [1.0, 1.0]])
    extra = {}
    if keyframes:
        extra["is_keyframe"] = ((obs_conf == 1.0) & (mask > 0)).to(torch.uint8)
    return {
        "crops": crops,
        "coords": coords,
        "mask": mask,
        "obs_px": obs_px,
        "obs_conf": obs_conf,
        "n_obs": n_obs,
        "frame_size": torch.tensor(FRAME_SIZE, dtype=torch.int64),
        "n_pred": torch.tensor([N_PRED], dtype=torch.int64),
        "policy_z_ctx": torch.randn(3, d, generator=gp),
        "policy_pos": pos,
        "policy_goal": goal,
        "policy_step_ratio": step_input(torch.tensor([3, 6, 0]), torch.tensor([6, 7, 1]), step_inputs),
        **extra,
    }


def images_from_crops(crops: torch.Tensor) -> torch.Tensor:
    """Network input: crops (u8) / 255 in f32, all four channels."""
    return crops.to(torch.float32) / 255.0


def stride_mask(mask: torch.Tensor, n_obs: torch.Tensor, stride: int) -> torch.Tensor:
    """The encoder's mask for observations of `n_obs` frames under observation stride
    `stride`: valid and kept (reference.kept_frames)."""
    out = torch.zeros_like(mask)
    for i in range(mask.shape[0]):
        out[i, kept_frames(int(n_obs[i]), stride)] = 1.0
    return out * mask


@torch.no_grad()
def golden_outputs(
    model: SutureFormer, inputs: dict[str, torch.Tensor], extrapolator: str, stride: int,
    kinematic: Kinematic | None = None,
) -> dict[str, torch.Tensor]:
    """PyTorch's outputs on the golden inputs; `kinematic` guidance comes from
    `kinematic` (default :func:`golden_kinematic`) and the inputs' `is_keyframe`."""
    m = inference_copy(model)
    images = images_from_crops(inputs["crops"])
    coords, mask, n_obs = inputs["coords"], inputs["mask"], inputs["n_obs"]
    cnn = m.encoder.cnn_features(images, mask)
    z_ctx = m.encoder(images, coords, stride_mask(mask, n_obs, stride))
    # z_frames[t]: the z_ctx of the observation that ends at frame t (what a stream holds
    # after frame t); padded frames stay 0.
    z_frames = torch.zeros(*mask.shape, model.arch.d_model)
    for i in range(mask.shape[0]):
        for t in range(int(n_obs[i])):
            sl = slice(i, i + 1)
            prefix = stride_mask(mask[sl, : t + 1], torch.tensor([t + 1]), stride)
            z_frames[i, t] = m.encoder(images[sl, : t + 1], coords[sl, : t + 1], prefix)[0]
    logits, magnitude = m.policy(
        inputs["policy_z_ctx"], inputs["policy_pos"], inputs["policy_goal"], inputs["policy_step_ratio"]
    )
    n_pred = int(inputs["n_pred"][0])
    frame_size = tuple(int(v) for v in inputs["frame_size"])
    guid, p0 = [], []
    for i in range(coords.shape[0]):
        n = int(n_obs[i])
        obs = coords[i, :n].numpy()
        if extrapolator == "quadratic":
            guid.append(quadratic_guidance(obs, n_pred))
        elif extrapolator == "circle":
            guid.append(circle_guidance(obs, n_pred, frame_size))
        elif extrapolator == "kinematic":
            k = kinematic or golden_kinematic()
            flags = inputs["is_keyframe"][i, :n].numpy().astype(bool)
            guid.append(k.predict(obs, flags, n_pred))
        else:
            raise ValueError(extrapolator)
        p0.append(coords[i, n - 1])
    guidance = torch.from_numpy(np.stack(guid).astype(np.float32))
    positions, r_logits, r_mag = rollout(m.policy, z_ctx, torch.stack(p0), guidance, n_pred)
    return {
        "cnn_features": cnn,
        "z_frames": z_frames,
        "z_ctx": z_ctx,
        "logits": logits,
        "magnitude": magnitude,
        "rollout_guidance": guidance,
        "rollout_positions": positions,
        "rollout_logits": r_logits,
        "rollout_magnitude": r_mag,
    }


def write_golden(out_root: Path, folder: str, check_backends: bool = True) -> dict:
    """Write tests/golden/<folder>/ (see GOLDEN) and return the measured ONNX parity."""
    shape, mode, extrapolator, stride = GOLDEN[folder]
    setting = folder_setting(folder)
    kinematic = extrapolator == "kinematic"
    out = Path(out_root) / folder
    arch = folder_arch(folder)
    model = golden_model(shape, setting, arch)
    spec = ModelSpec.for_setting(arch, setting, mode, extrapolator=extrapolator, obs_stride=stride)
    training = {
        "preset": "random-init golden",
        "data": "none: seeded random weights (reduced-width "
        f"{shape} topology), seed {WEIGHT_SEED[shape]}",
        "generator": "models/train/make_golden.py",
    }
    if kinematic:
        training["kinematic"] = ("seeded plausible weights, not fitted "
                                 f"(golden.golden_kinematic), seed {KINEMATIC_SEED}")
    k = golden_kinematic(SETTING_KEYFRAMES[setting]) if kinematic else None
    if k is not None:
        # write_bundle copies the predictor's file from the folders it is given: this one.
        out.mkdir(parents=True, exist_ok=True)
        k.write(out / KINEMATIC_FILE)
    write_bundle(model, spec, out, f"golden-{folder}", training, {},
                 kinematic_from=[out] if kinematic else ())
    inputs = golden_inputs(shape, mode, keyframes=kinematic, step_inputs=arch.step_inputs)
    outputs = golden_outputs(model, inputs, extrapolator, stride, k)
    meta = {"golden": folder, "guidance_mode": mode, "extrapolator": extrapolator,
            "obs_stride": str(stride), "images": "crops.to(f32) / 255 (all four channels)"}
    st.write(out / "inputs.safetensors", inputs, meta)
    st.write(out / "outputs.safetensors", outputs, meta)
    if not check_backends:
        return {}
    images = images_from_crops(inputs["crops"])
    enc_mask = stride_mask(inputs["mask"], inputs["n_obs"], stride)
    enc_in = (images, inputs["coords"], enc_mask)
    pol_in = (inputs["policy_z_ctx"], inputs["policy_pos"], inputs["policy_goal"], inputs["policy_step_ratio"])
    return compare_bundle(out, model, enc_in, pol_in)


def folder_sizes(out_root: Path) -> dict[str, int]:
    return {
        p.name: sum(f.stat().st_size for f in p.iterdir())
        for p in sorted(Path(out_root).iterdir()) if p.is_dir()
    }
