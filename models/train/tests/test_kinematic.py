"""sutureformer_train.kinematic (numpy) against core's kinematic predictor (Rust): the
weights that `sutureformer baseline --method kinematic` fits on a synthetic dataset, read
by both, must predict the same pixels; plus hand-made cases and the file format."""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import _run, sutureformer_binary
from sutureformer_train import st
from sutureformer_train.kinematic import (
    FIXED_FEATURES,
    HISTORY,
    Kinematic,
    KinematicError,
    Layout,
)

#: Pixel tolerance of the parity with core (both round the same f32 points; expect 0).
TOLERANCE_PX = 1e-3
SETTINGS = {"kf6": 6, "kf3": 3}


@pytest.fixture(scope="module")
def synth_data(tmp_path_factory) -> Path:
    """6 patients of 3 trajectories: 4 train patients (12 trajectories) to fit on."""
    data = tmp_path_factory.mktemp("kinematic") / "data"
    _run(sutureformer_binary(), ["synth", "--out", str(data), "--patients", "6",
                                 "--trajectories-per-patient", "3"])
    return data


def fit(data: Path, setting: str, scene: bool = False) -> tuple[Path, Path]:
    """`baseline --method kinematic` fitted on train (λ on val), predicting every
    trajectory (train, val and test)."""
    tag = f"{setting}{'-scene' if scene else ''}"
    pred, weights = data.parent / f"{tag}.json", data.parent / f"{tag}.safetensors"
    args = ["baseline", "--data", str(data), "--setting", setting, "--method", "kinematic",
            "--out", str(pred), "--save-weights", str(weights)]
    _run(sutureformer_binary(), args + (["--scene-features"] if scene else []))
    return pred, weights


def trajectories(data: Path, k: int):
    """Every trajectory as core's reader sees it under setting kfK: (id, frame size,
    observed pixels, observed keyframe flags, n_pred, scene values by name)."""
    manifest = json.loads((data / "dataset.json").read_text())
    for patient in sorted(p for s in manifest["split"].values() for p in s):
        for traj in sorted(p for p in (data / patient).iterdir() if p.is_dir()):
            doc = json.loads((traj / f"{patient}_{traj.name}_labels.json").read_text())
            w, h = doc.get("width", manifest["width"]), doc.get("height", manifest["height"])
            labels = doc["labels"]
            keys = [i for i, lab in enumerate(labels) if lab["is_keyframe"]]
            if len(keys) < k + 1:
                continue
            n_obs = keys[k - 1] + 1
            px = [(lab["pos_x"], lab["pos_y"]) for lab in labels[:n_obs]]
            flags = [lab["is_keyframe"] for lab in labels[:n_obs]]
            scene = json.loads((traj / "scene.json").read_text())
            yield f"{patient}/{traj.name}", (w, h), px, flags, len(labels) - n_obs, scene


def normalised(px, size) -> np.ndarray:
    """core's FrameSize::to_normalized: f32(x / (W-1)), f32(y / (H-1))."""
    w, h = size
    return np.array([(x / (w - 1), y / (h - 1)) for x, y in px], dtype=np.float32)


@pytest.mark.parametrize("setting,scene", [("kf6", False), ("kf3", False), ("kf6", True)])
def test_predictions_equal_core_on_fitted_weights(synth_data, setting, scene):
    k = SETTINGS[setting]
    pred_file, weights = fit(synth_data, setting, scene)
    model = Kinematic.read(weights)
    names = json.loads(model.metadata["scene_features"])
    assert model.layout == Layout(k, 12, len(names))
    assert (len(names) > 0) == scene
    want = json.loads(pred_file.read_text())
    seen = 0
    worst = 0.0
    for tid, size, px, flags, n_pred, scene_values in trajectories(synth_data, k):
        got = model.predict(normalised(px, size), flags, n_pred, [scene_values[n] for n in names])
        w, h = size
        pixels = got.astype(np.float64) * np.array([w - 1, h - 1], np.float64)
        ref = np.array(want[tid], np.float64)
        assert pixels.shape == ref.shape, tid
        worst = max(worst, float(np.abs(pixels - ref).max()))
        seen += 1
    assert seen == len(want) and seen >= 12
    assert worst <= TOLERANCE_PX, f"{setting}: {worst} px from core"


def test_fitted_weights_round_trip(synth_data):
    _, weights = fit(synth_data, "kf6")
    data = weights.read_bytes()
    model = Kinematic.from_bytes(data)
    again = Kinematic.from_bytes(model.to_bytes())
    for name in ("mean", "scale", "weight", "bias"):
        np.testing.assert_array_equal(getattr(again, name), getattr(model, name))
    assert again.metadata == model.metadata and set(model.metadata) == {"fit", "scene_features"}
    # The same architecture text as core writes.
    header = json.loads(data[8:8 + int.from_bytes(data[:8], "little")])
    assert header["__metadata__"]["architecture"] == model.layout.architecture()


def test_features_by_hand():
    # 3 observed points, keyframes at 0 and 2, P = 4, one scene value.
    lay = Layout(3, 2, 1)
    obs = [(0.5, 0.5), (0.25, 0.5), (0.75, 0.25)]
    f = lay.features(obs, [True, False, True], 4, [7.0])
    assert lay.n_features == len(f) == 2 + 18 + 2 + 18 + 2 + 1
    assert list(f[:2]) == [0.75, 0.25]
    assert list(f[2:4]) == [-0.5, 0.25]
    for i in range(2, HISTORY):  # q_2.. are the first point
        assert list(f[2 * i:2 * i + 2]) == [-0.25, 0.25]
    assert list(f[20:22]) == [-0.25 * (4 / 9), 0.25 * (4 / 9)]
    assert list(f[22:28]) == [0.0] * 6  # slot 0: p itself
    slot1 = [-0.25, 0.25, 2.0, 0.5, -0.5, 0.5]
    assert list(f[28:34]) == slot1 and list(f[34:40]) == slot1  # slot 2 repeats slot 1
    assert list(f[40:]) == [4.0, 3.0, 7.0]
    # No keyframe observed: every slot holds the first point.
    g = lay.features(obs, [False] * 3, 4, [7.0])
    assert list(g[22:28]) == slot1
    for bad in [lambda: lay.features(obs, [True], 4, [7.0]),
                lambda: lay.features(obs, [True] * 3, 0, [7.0]),
                lambda: lay.features(obs, [True] * 3, 4, []),
                lambda: lay.features(obs, [True] * 3, 4, [float("inf")]),
                lambda: lay.features([], [], 4, [7.0]),
                lambda: lay.features([(float("nan"), 0.0)], [True], 4, [7.0])]:
        with pytest.raises(KinematicError):
            bad()


def test_anchors_and_interpolation_by_hand():
    # Future moving +0.125 in x per frame; P = 3, A = 2: anchors at 1.5 and 3 frames.
    lay = Layout(1, 2, 0)
    last = (0.125, 0.5)
    fut = [(0.25, 0.5), (0.375, 0.5), (0.5, 0.5)]
    t = lay.anchor_targets(last, fut)
    assert list(t) == [0.1875, 0.0, 0.375, 0.0]
    out = lay.interpolate(last, t, 3)
    np.testing.assert_allclose(out, np.array(fut, np.float32), atol=1e-6)
    assert list(lay.anchor_targets(last, fut[:1])) == [0.0625, 0.0, 0.125, 0.0]
    # Clamped, and non-finite displacements count as zero.
    out = lay.interpolate(last, [5.0, -5.0, float("nan"), 0.0], 3)
    assert list(out[0]) == [1.0, 0.0] and list(out[2]) == [np.float32(0.125), 0.5]
    with pytest.raises(KinematicError):
        lay.interpolate(last, t[:3], 3)


def hand_made() -> Kinematic:
    """Output 2 (x of anchor 1) is `0.5 + 2 (P - 1) / 2` on the feature `P`; every other
    output is its bias (core's `hand_made` test weights)."""
    lay = Layout(1, 2, 1)
    nf = lay.n_features
    p_feature = nf - 3
    mean, scale = np.zeros(nf, np.float32), np.ones(nf, np.float32)
    weight = np.zeros((4, nf), np.float32)
    mean[p_feature], scale[p_feature], weight[2, p_feature] = 1.0, 2.0, 2.0
    return Kinematic(lay, mean, scale, weight, np.array([0.0, 0.25, 0.5, 0.0], np.float32))


def test_predict_with_hand_made_weights():
    k = hand_made()
    obs, kf = [(0.0, 0.0), (0.0, 0.0)], [True, True]
    assert list(k.anchors(obs, kf, 3, [1.0])) == [0.0, 0.25, 2.5, 0.0]
    assert k.predict(obs, kf, 2, [1.0]).tolist() == [[0.0, 0.25], [1.0, 0.0]]
    assert k.predict(obs, kf, 4, [1.0]).tolist() == [[0.0, 0.125], [0.0, 0.25], [1.0, 0.125],
                                                     [1.0, 0.0]]
    assert k.predict(obs, kf, 0, [1.0]).shape == (0, 2)
    assert FIXED_FEATURES == 24


def test_invalid_files_are_refused():
    good = hand_made().to_bytes()
    assert Kinematic.from_bytes(good).layout == Layout(1, 2, 1)
    for cut in (0, 7, 20, len(good) - 1):
        with pytest.raises(KinematicError):
            Kinematic.from_bytes(good[:cut])
    with pytest.raises(KinematicError, match="no tensor uses"):
        Kinematic.from_bytes(good + b"\0" * 4)
    k = hand_made()
    tensors = {n: getattr(k, n) for n in ("mean", "scale", "weight", "bias")}
    arch = k.layout.architecture()
    bad_scale = dict(tensors, scale=np.where(np.arange(k.layout.n_features) == 3, 0, 1).astype(np.float32))
    cases = [
        (bad_scale, {"architecture": arch}, "positive"),
        (tensors, {"architecture": Layout(2, 2, 1).architecture()}, "shape"),
        (tensors, {}, "no architecture"),
        (tensors, {"architecture": arch, "format_version": "2"}, "format_version"),
        (tensors, {"architecture": arch.replace('"history":10', '"history":9')}, "history"),
        (dict(tensors, extra=np.zeros(1, np.float32)), {"architecture": arch}, "tensors"),
        (dict(tensors, bias=tensors["bias"].astype(np.float64)), {"architecture": arch}, "F32"),
    ]
    for t, meta, match in cases:
        with pytest.raises(KinematicError, match=match):
            Kinematic.from_bytes(st.serialize(t, meta))
    with pytest.raises(KinematicError):
        Layout.from_architecture(arch[:-1] + ',"x":1}')
    with pytest.raises(KinematicError):
        Layout(0, 1)


def test_golden_kinematic_folder(golden_root):
    """tests/golden/student-causal-kinematic: its predictor is golden_kinematic's bytes,
    kf6-shaped, and its rollout_guidance is this module's prediction from the committed
    file and the inputs' keyframe flags (which change the goals)."""
    from safetensors.numpy import load_file

    from sutureformer_train.golden import golden_kinematic

    folder = golden_root / "student-causal-kinematic"
    data = (folder / "kinematic.safetensors").read_bytes()
    assert data == golden_kinematic().to_bytes()
    model = Kinematic.from_bytes(data)
    assert model.layout == Layout(6, 12, 0)
    manifest = json.loads((folder / "model.json").read_text())
    assert (manifest["format_version"], manifest["extrapolator"]) == (2, "kinematic")
    assert "kinematic.safetensors" in manifest["files"]
    inputs = load_file(str(folder / "inputs.safetensors"))
    guidance = load_file(str(folder / "outputs.safetensors"))["rollout_guidance"]
    n_pred = int(inputs["n_pred"][0])
    for i, n in enumerate(inputs["n_obs"]):
        obs, flags = inputs["coords"][i, :n], inputs["is_keyframe"][i, :n].astype(bool)
        assert flags.any() and not flags.all()
        np.testing.assert_array_equal(model.predict(obs, flags, n_pred), guidance[i])
        other = model.predict(obs, np.zeros_like(flags), n_pred)
        assert np.abs(other - guidance[i]).max() > 1e-4
