#!/usr/bin/env python3
"""PyTorch's reference outputs of a shipped bundle along one path (issue 17, item 4).

    ~/.cache/sutureformer/venv/bin/python models/train/make_shipped_golden.py \
        --bundle models/student-kf6 --golden tests/shipped/student-kf6          # write
    ... --check                                                               # compare

``GOLDEN/inputs.safetensors`` is written by the Rust side (``cargo test -p sutureformer
--test shipped -- --ignored write_shipped_inputs``): what ``sutureformer predict`` feeds the
embedded default model for the embedded default clip — the kept observed frames' u8 crops
(RGB and guidance, ``/255`` is the model input), their frame indices, every observed
point, the guidance ``goals`` of the bundle's own guidance source, and the frame size.

This script loads the bundle's ``weights.safetensors`` into the PyTorch model, encodes the
kept frames (each at its frame index's position row), and rolls the policy out from the
last observed point exactly as method.md §6 (f32: step input ``f32(k)/f32(P)``,
``p_{k+1} = clamp(p_k + m Σ_a π_a u_a, 0, 1)``), writing ``GOLDEN/outputs.safetensors``:
``z_ctx [D]``, ``logits [P,9]``, ``magnitude [P]``, ``positions [P,2]`` (p_1..p_P) and the
bundle's weights SHA-256 in the metadata. The Rust test feeds native and tract the same
``p_k`` (PyTorch's) and ``g_k`` at every step and requires every realised step within
0.01 px of PyTorch's, so a closed-loop rollout cannot hide (or amplify) a difference.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sutureformer_train.bundle import verify_manifest  # noqa: E402
from sutureformer_train.config import Architecture  # noqa: E402
from sutureformer_train.model import SutureFormer, load_bundle_state, step_input  # noqa: E402
from sutureformer_train.reference import ACTION_VECTORS  # noqa: E402


def outputs(bundle: Path, inputs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], str]:
    """The reference outputs and the weights' SHA-256."""
    man = verify_manifest(bundle)
    arch = Architecture.from_dict(man["architecture"])
    model = SutureFormer(arch, float(man["delta_max"]), dropout=0.0)
    weights = bundle / "weights.safetensors"
    load_bundle_state(model, {k: torch.from_numpy(v) for k, v in load_file(str(weights)).items()})
    model.eval()
    crops = torch.from_numpy(inputs["crops"].astype(np.float32)) / 255.0  # [K,4,S,S]
    index = torch.from_numpy(inputs["frame_index"].astype(np.int64))
    observed = torch.from_numpy(inputs["observed"])
    goals = torch.from_numpy(inputs["goals"])
    coords = observed[index]
    with torch.no_grad():
        z = model.encoder(crops[None], coords[None], torch.ones(1, len(index)), index[None])
        u = torch.from_numpy(ACTION_VECTORS)
        p = observed[-1][None]
        n_pred = goals.shape[0]
        logits_all, mag_all, pos_all = [], [], []
        for k in range(n_pred):
            step = step_input(k, n_pred, arch.step_inputs)[None]
            logits, m = model.policy(z, p, goals[k][None], step)
            p = torch.clamp(p + m * (torch.softmax(logits, dim=-1) @ u), 0.0, 1.0)
            logits_all.append(logits[0])
            mag_all.append(m[0, 0])
            pos_all.append(p[0])
    out = {
        "z_ctx": z[0].numpy().astype(np.float32),
        "logits": torch.stack(logits_all).numpy().astype(np.float32),
        "magnitude": torch.stack(mag_all).numpy().astype(np.float32),
        "positions": torch.stack(pos_all).numpy().astype(np.float32),
    }
    return out, hashlib.sha256(weights.read_bytes()).hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bundle", type=Path, required=True)
    ap.add_argument("--golden", type=Path, required=True, help="folder with inputs.safetensors")
    ap.add_argument("--check", action="store_true", help="compare with the committed outputs")
    args = ap.parse_args()
    torch.set_num_threads(1)
    inputs = load_file(str(args.golden / "inputs.safetensors"))
    out, sha = outputs(args.bundle, inputs)
    path = args.golden / "outputs.safetensors"
    if args.check:
        old = load_file(str(path))
        worst = {k: float(np.abs(old[k] - v).max()) for k, v in out.items()}
        print(json.dumps(worst))
        return 0 if all(w <= 1e-5 for w in worst.values()) else 1
    tmp = path.with_name(path.name + ".tmp")
    save_file(out, str(tmp), metadata={"weights_sha256": sha,
                                       "generator": "models/train/make_shipped_golden.py"})
    tmp.replace(path)
    print(f"{path}: {len(inputs['goals'])} steps, weights {sha[:12]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
