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
    GOLDEN,
    folder_arch,
    golden_model,
    golden_outputs,
    images_from_crops,
    stride_mask,
)

TOL = 1e-5  # measured: 4.9e-7 (ONNX Runtime and tract vs PyTorch on the goldens)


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


@pytest.mark.parametrize("folder", list(GOLDEN))
def test_golden_files_match_pytorch(golden_root, folder):
    shape, mode, extrapolator, stride = GOLDEN[folder]
    arch = folder_arch(folder)  # the shape's, or e.g. the horizon folder's step_inputs = 3
    folder = golden_root / folder
    assert folder.exists(), f"{folder} is missing: run models/train/make_golden.py"
    man = verify_manifest(folder)
    assert (man["guidance_mode"], man["extrapolator"], man["obs_stride"]) == (mode, extrapolator, stride)
    inputs = {k: torch.from_numpy(v) for k, v in load_file(str(folder / "inputs.safetensors")).items()}
    want = load_file(str(folder / "outputs.safetensors"))
    tensors = {k: torch.from_numpy(v) for k, v in load_file(str(folder / "weights.safetensors")).items()}
    assert man["architecture"].get("step_inputs", 1) == arch.step_inputs
    model = load_bundle_state(SutureFormer(arch, man["delta_max"]).eval(), tensors)
    got = golden_outputs(model, inputs, extrapolator, stride)
    assert set(got) == set(want)
    for k, v in got.items():
        np.testing.assert_allclose(v.numpy(), want[k], rtol=1e-5, atol=1e-6, err_msg=k)
    # And the ONNX graphs of the bundle reproduce them (strided: dropped frames masked).
    images = images_from_crops(inputs["crops"]).numpy()
    mask = stride_mask(inputs["mask"], inputs["n_obs"], stride).numpy()
    feeds = {"images": images, "coords": inputs["coords"].numpy(), "mask": mask}
    (z,) = run_onnxruntime(folder / "encoder.onnx", feeds)
    assert errors(z, want["z_ctx"])["max_rel"] < TOL
    # Each frame's z_frames entry is the z_ctx of the observation ending there.
    n0 = int(inputs["n_obs"][0])
    prefix = stride_mask(inputs["mask"][:1, :3], torch.tensor([3]), stride).numpy()
    feeds3 = {"images": images[:1, :3], "coords": feeds["coords"][:1, :3], "mask": prefix}
    (z3,) = run_onnxruntime(folder / "encoder.onnx", feeds3)
    assert n0 >= 3 and errors(z3[0], want["z_frames"][0, 2])["max_rel"] < TOL


def test_strided_encoder_equals_packed_frames_at_their_rows():
    """A strided observation through the export path (every frame at its own index, dropped
    frames masked) equals the packed kept frames with their frame indices (the trainer's
    path)."""
    model = golden_model("student").eval()
    g = torch.Generator().manual_seed(5)
    images = torch.rand(1, 8, 4, 128, 128, generator=g)
    coords = torch.rand(1, 8, 2, generator=g)
    kept = [0, 3, 6, 7]
    mask = torch.zeros(1, 8)
    mask[0, kept] = 1.0
    with torch.no_grad():
        dense = model.encoder(images, coords, mask)
        packed = model.encoder(images[:, kept], coords[:, kept], torch.ones(1, 4),
                               torch.tensor([kept]))
        plain = model.encoder(images[:, kept], coords[:, kept], torch.ones(1, 4))
    np.testing.assert_allclose(dense.numpy(), packed.numpy(), rtol=1e-5, atol=1e-6)
    # Without the frame indices the rows differ, and so does z_ctx.
    assert errors(plain.numpy(), dense.numpy())["max_rel"] > 1e-3


def test_reference_teacher_export(tmp_path):
    torch.manual_seed(0)
    model = SutureFormer(TEACHER, 0.05)
    write_bundle(model, ModelSpec.for_setting(TEACHER, "kf6", "window"), tmp_path, "ref", {"preset": "test"})
    enc_in, pol_in = shapes_inputs(TEACHER, 2, 3)
    for outs in compare_bundle(tmp_path, model, enc_in, pol_in).values():
        for name, err in outs.items():
            assert err["max_rel"] < TOL, (name, err)


@pytest.mark.parametrize("folder", list(GOLDEN))
def test_golden_guidance_channel(golden_root, folder):
    """Channel 3 of the golden crops is exactly round(255 c) of the folder's guidance mode,
    and the f32 channel is those bytes / 255 (method.md §4)."""
    from sutureformer_train.reference import guidance_bytes, guidance_channel

    mode = GOLDEN[folder][1]
    folder = golden_root / folder
    assert folder.exists(), f"{folder} is missing: run models/train/make_golden.py"
    inputs = load_file(str(folder / "inputs.safetensors"))
    other = "causal" if mode == "window" else "window"
    differs = False
    quantised = False
    for i, n in enumerate(inputs["n_obs"]):
        px, conf = inputs["obs_px"][i, :n], inputs["obs_conf"][i, :n]
        # The confidences are not multiples of 1/255: quantisation matters.
        quantised |= bool((np.abs(conf * 255 - np.round(conf * 255)) > 1e-3).any())
        for t in range(n):
            got = inputs["crops"][i, t, 3]
            assert np.array_equal(got, guidance_bytes(px, conf, t, mode))
            differs |= not np.array_equal(got, guidance_bytes(px, conf, t, other))
            np.testing.assert_array_equal(got.astype(np.float32) / np.float32(255),
                                          guidance_channel(px, conf, t, mode))
        assert not inputs["crops"][i, n:].any() and not inputs["mask"][i, n:].any()
    assert differs and quantised


def test_guidance_rounds_half_away_from_zero():
    """As core's libm::roundf: 255 c = 2.5 exactly (f32) gives 3, where rint would give 2."""
    from sutureformer_train.reference import guidance_bytes

    px = np.array([[10, 10]])
    c25 = np.float32(2.5) / np.float32(255)
    assert np.float32(255) * c25 == np.float32(2.5)
    for c, q in [(c25, 3), (0.5, 128), (1.0, 255), (0.45, 115), (0.9, 230), (0.0, 0)]:
        assert guidance_bytes(px, np.array([c], np.float32), 0, "window")[64, 64] == q, c
