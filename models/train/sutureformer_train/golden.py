"""Golden bundles for cross-runtime tests (tests/golden/, see its README).

Each golden folder is a full model bundle with seeded random weights plus
``inputs.safetensors`` and ``outputs.safetensors``. Everything is a pure function of the
constants in this module, so regenerating gives identical bytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from . import st
from .bundle import compare_bundle, inference_copy, write_bundle
from .config import CROP_SIZE, DELTA_MAX, Architecture, ModelSpec
from .model import SutureFormer
from .reference import guidance_channel, quadratic_guidance, rollout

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

#: Frame size of the golden clip (W, H); coordinates divide by (W-1, H-1).
FRAME_SIZE = (320, 240)
#: Observed tip pixels (x, y) and confidences as multiples of 1/255 (q/255), per sample.
#: Sample 0: 5 frames; its last point lands on the crop's right border seen from frame 0.
#: Sample 1: 3 frames (2 padded); its third point lies outside frame 0's crop, and the
#: linear extrapolation runs off the bottom edge (tests clamping).
TRAJECTORIES = [
    ([(150, 120), (163, 112), (178, 103), (196, 96), (213, 92)], [255, 200, 150, 180, 255]),
    ([(60, 170), (100, 205), (140, 236)], [255, 128, 255]),
]
T_MAX = 5
N_PRED = 7


def golden_model(shape: str) -> SutureFormer:
    """Seeded random model with non-trivial BatchNorm statistics and norm parameters."""
    arch = GOLDEN_ARCHS[shape]
    torch.manual_seed(WEIGHT_SEED[shape])
    model = SutureFormer(arch, DELTA_MAX[GOLDEN_SETTING[shape]])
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


def golden_inputs(shape: str, mode: str) -> dict[str, torch.Tensor]:
    """The input batch: B=2 observations (5 and 3 valid frames) and a B=3 policy batch."""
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
        conf = np.array(q, np.float32) / np.float32(255.0)
        n_obs[i] = n
        mask[i, :n] = 1.0
        obs_px[i, :n] = torch.from_numpy(px.astype(np.int32))
        obs_conf[i, :n] = torch.from_numpy(conf)
        for t in range(n):
            guid = guidance_channel(px, conf, t, mode)
            crops[i, t, :3] = rgb[i, t]
            crops[i, t, 3] = torch.from_numpy(np.rint(guid * 255.0).astype(np.uint8))
    scale = torch.tensor([W - 1, H - 1], dtype=torch.float32)
    coords = obs_px.to(torch.float32) / scale * mask[..., None]
    d = GOLDEN_ARCHS[shape].d_model
    gp = torch.Generator().manual_seed(INPUT_SEED + 1 + d)
    pos = torch.tensor([[0.25, 0.5], [0.9, 0.1], [0.0, 0.0]])
    goal = torch.tensor([[0.25, 0.5], [0.6, 0.3], [1.0, 1.0]])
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
        "policy_step_ratio": torch.tensor([[0.5], [6.0 / 7.0], [0.0]]),
    }


def images_from_crops(crops: torch.Tensor) -> torch.Tensor:
    """Network input: crops (u8) / 255 in f32, all four channels."""
    return crops.to(torch.float32) / 255.0


@torch.no_grad()
def golden_outputs(model: SutureFormer, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    m = inference_copy(model)
    images = images_from_crops(inputs["crops"])
    coords, mask = inputs["coords"], inputs["mask"]
    cnn = m.encoder.cnn_features(images, mask)
    z_frames = m.encoder.frame_outputs(images, coords, mask)
    z_ctx = m.encoder(images, coords, mask)
    logits, magnitude = m.policy(
        inputs["policy_z_ctx"], inputs["policy_pos"], inputs["policy_goal"], inputs["policy_step_ratio"]
    )
    n_pred = int(inputs["n_pred"][0])
    guid, p0 = [], []
    for i in range(coords.shape[0]):
        n = int(inputs["n_obs"][i])
        guid.append(quadratic_guidance(coords[i, :n].numpy(), n_pred))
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


def write_golden(out_root: Path, shape: str, mode: str, check_backends: bool = True) -> dict:
    """Write tests/golden/<shape>-<mode>/ and return the measured ONNX parity."""
    out = Path(out_root) / f"{shape}-{mode}"
    model = golden_model(shape)
    arch = GOLDEN_ARCHS[shape]
    spec = ModelSpec.for_setting(arch, GOLDEN_SETTING[shape], mode)
    training = {
        "preset": "random-init golden",
        "data": "none: seeded random weights (reduced-width "
        f"{shape} topology), seed {WEIGHT_SEED[shape]}",
        "generator": "models/train/make_golden.py",
    }
    write_bundle(model, spec, out, f"golden-{shape}-{mode}", training, {})
    inputs = golden_inputs(shape, mode)
    outputs = golden_outputs(model, inputs)
    meta = {"golden": f"{shape}-{mode}", "guidance_mode": mode,
            "images": "crops.to(f32) / 255 (all four channels)"}
    st.write(out / "inputs.safetensors", inputs, meta)
    st.write(out / "outputs.safetensors", outputs, meta)
    if not check_backends:
        return {}
    images = images_from_crops(inputs["crops"])
    enc_in = (images, inputs["coords"], inputs["mask"])
    pol_in = (inputs["policy_z_ctx"], inputs["policy_pos"], inputs["policy_goal"], inputs["policy_step_ratio"])
    return compare_bundle(out, model, enc_in, pol_in)


def folder_sizes(out_root: Path) -> dict[str, int]:
    return {
        p.name: sum(f.stat().st_size for f in p.iterdir())
        for p in sorted(Path(out_root).iterdir()) if p.is_dir()
    }
