import json
import shutil

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file
from safetensors import safe_open

from sutureformer_train import TEACHER, Architecture, ModelSpec, SutureFormer, load_bundle_state
from sutureformer_train.bundle import (
    compare_bundle,
    errors,
    run_onnxruntime,
    verify_manifest,
    write_bundle,
)
from sutureformer_train.golden import (
    GOLDEN_ARCHS,
    MODES,
    golden_model,
    golden_outputs,
    images_from_crops,
)

TOL = 1e-4


def shapes_inputs(arch, b, t, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(b, t, 4, 128, 128, generator=g)
    coords = torch.rand(b, t, 2, generator=g)
    mask = torch.ones(b, t)
    if t > 1:
        mask[0, t // 2 + 1 :] = 0
    pol = (torch.randn(b, arch.d_model, generator=g), torch.rand(b, 2, generator=g),
           torch.rand(b, 2, generator=g), torch.rand(b, 1, generator=g))
    return (images, coords, mask), pol


@pytest.fixture(scope="module")
def small_bundle(tmp_path_factory):
    model = golden_model("teacher")
    spec = ModelSpec.for_setting(model.arch, "kf6", "causal")
    out = tmp_path_factory.mktemp("bundle")
    write_bundle(model, spec, out, "test", {"preset": "test"})
    return model, out


@pytest.mark.parametrize("b,t", [(2, 5), (3, 7), (1, 1)])
def test_onnx_parity_dynamic_shapes(small_bundle, b, t):
    model, out = small_bundle
    enc_in, pol_in = shapes_inputs(model.arch, b, t)
    result = compare_bundle(out, model, enc_in, pol_in)
    assert "onnxruntime" in result
    for backend, outs in result.items():
        for name, err in outs.items():
            assert err["max_rel"] < TOL, (backend, name, err)


def test_manifest_and_weights(small_bundle, tmp_path):
    model, out = small_bundle
    man = verify_manifest(out)
    assert man["format_version"] == 1 and man["guidance_mode"] == "causal"
    assert man["delta_max"] == 0.05 and man["setting"] == "kf6" and man["extrapolator"] == "quadratic"
    assert set(man["files"]) == {"weights.safetensors", "encoder.onnx", "policy.onnx"}
    with safe_open(str(out / "weights.safetensors"), "np") as f:
        arch = json.loads(f.metadata()["architecture"])
    assert arch == json.loads(json.dumps(man["architecture"]))
    assert Architecture.from_dict(arch) == model.arch
    # Loading the safetensors into a fresh model reproduces the exported behaviour exactly.
    tensors = {k: torch.from_numpy(v) for k, v in load_file(str(out / "weights.safetensors")).items()}
    assert not any(k.startswith("critic") or "bn" in k for k in tensors)
    fresh = load_bundle_state(SutureFormer(model.arch, 0.05).eval(), tensors)
    enc_in, _ = shapes_inputs(model.arch, 2, 4)
    with torch.no_grad():
        (z_onnx,) = run_onnxruntime(out / "encoder.onnx", dict(zip(["images", "coords", "mask"],
                                                                   [x.numpy() for x in enc_in])))
        z = fresh.encoder(*enc_in).numpy()
    assert errors(z_onnx, z)["max_rel"] < TOL
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    (bad / "policy.onnx").write_bytes((bad / "policy.onnx").read_bytes() + b"\0")
    with pytest.raises(ValueError, match="SHA-256"):
        verify_manifest(bad)


def test_export_is_deterministic(small_bundle, tmp_path):
    model, out = small_bundle
    spec = ModelSpec.for_setting(model.arch, "kf6", "causal")
    write_bundle(model, spec, tmp_path, "test", {"preset": "test"})
    for f in ["model.json", "weights.safetensors", "encoder.onnx", "policy.onnx"]:
        assert (tmp_path / f).read_bytes() == (out / f).read_bytes(), f


@pytest.mark.parametrize("shape", list(GOLDEN_ARCHS))
@pytest.mark.parametrize("mode", MODES)
def test_golden_files_match_pytorch(golden_root, shape, mode):
    folder = golden_root / f"{shape}-{mode}"
    assert folder.is_dir(), f"{folder}: committed golden bundle missing (models/train/make_golden.py)"
    man = verify_manifest(folder)
    assert man["guidance_mode"] == mode
    inputs = {k: torch.from_numpy(v) for k, v in load_file(str(folder / "inputs.safetensors")).items()}
    want = load_file(str(folder / "outputs.safetensors"))
    tensors = {k: torch.from_numpy(v) for k, v in load_file(str(folder / "weights.safetensors")).items()}
    arch = GOLDEN_ARCHS[shape]
    model = load_bundle_state(SutureFormer(arch, man["delta_max"]).eval(), tensors)
    got = golden_outputs(model, inputs)
    assert set(got) == set(want)
    for k, v in got.items():
        np.testing.assert_allclose(v.numpy(), want[k], rtol=1e-5, atol=1e-6, err_msg=k)
    # And the ONNX graphs of the bundle reproduce them.
    feeds = {"images": images_from_crops(inputs["crops"]).numpy(),
             "coords": inputs["coords"].numpy(), "mask": inputs["mask"].numpy()}
    (z,) = run_onnxruntime(folder / "encoder.onnx", feeds)
    assert errors(z, want["z_ctx"])["max_rel"] < TOL
    if mode == "causal":
        # Streaming property: each frame's output is the z_ctx of the prefix ending there.
        n0 = int(inputs["n_obs"][0])
        feeds3 = {k: v[:1, :3] for k, v in feeds.items()}
        (z3,) = run_onnxruntime(folder / "encoder.onnx", feeds3)
        assert n0 >= 3 and errors(z3[0], want["z_frames"][0, 2])["max_rel"] < TOL


def test_reference_teacher_export(tmp_path):
    torch.manual_seed(0)
    model = SutureFormer(TEACHER, 0.05)
    write_bundle(model, ModelSpec.for_setting(TEACHER, "kf6", "window"), tmp_path, "ref", {"preset": "test"})
    enc_in, pol_in = shapes_inputs(TEACHER, 2, 3)
    for outs in compare_bundle(tmp_path, model, enc_in, pol_in).values():
        for name, err in outs.items():
            assert err["max_rel"] < TOL, (name, err)


@pytest.mark.parametrize("shape", list(GOLDEN_ARCHS))
@pytest.mark.parametrize("mode", MODES)
def test_golden_guidance_channel(golden_root, shape, mode):
    """Channel 3 of the golden crops is exactly round(255 g) of the folder's guidance mode."""
    from sutureformer_train.reference import guidance_channel

    folder = golden_root / f"{shape}-{mode}"
    assert folder.is_dir(), f"{folder}: committed golden bundle missing (models/train/make_golden.py)"
    inputs = load_file(str(folder / "inputs.safetensors"))
    other = "causal" if mode == "window" else "window"
    differs = False
    for i, n in enumerate(inputs["n_obs"]):
        px, conf = inputs["obs_px"][i, :n], inputs["obs_conf"][i, :n]
        for t in range(n):
            got = inputs["crops"][i, t, 3]
            assert np.array_equal(got, np.rint(guidance_channel(px, conf, t, mode) * 255).astype(np.uint8))
            differs |= not np.array_equal(got, np.rint(guidance_channel(px, conf, t, other) * 255).astype(np.uint8))
            np.testing.assert_array_equal(got.astype(np.float32) / np.float32(255),
                                          guidance_channel(px, conf, t, mode))
        assert not inputs["crops"][i, n:].any() and not inputs["mask"][i, n:].any()
    assert differs
