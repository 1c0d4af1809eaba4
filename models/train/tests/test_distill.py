"""Distillation (method.md §9) on a tiny teacher, the student budgets, and the exported
student streamed by the native runtime (``sutureformer stream-check``)."""

import dataclasses
import json
import subprocess

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file

from conftest import _run, sutureformer_binary
from sutureformer_train import budget as bud
from sutureformer_train.bundle import write_bundle
from sutureformer_train.config import STUDENT, TEACHER, Architecture, ModelSpec
from sutureformer_train.distill import (
    DistillError,
    check_aligned,
    distill,
    evaluate_kl,
    kl_teacher_student,
    load_distill_config,
    load_teacher,
    resolve_student,
    teacher_targets,
)
from sutureformer_train.batches import open_split, prepare_split
from sutureformer_train.model import SutureFormer
from sutureformer_train.reference import kept_frames
from sutureformer_train.trainconfig import ConfigError, load_config
from sutureformer_train.trainer import build_model

#: Tiny widths (as test_train's) for the teacher and the student.
TINY_ARCH = {"base": "student", "cnn_channels": [4, 4, 4, 8, 8, 16, 16], "cnn_feat": 32,
             "coord_hidden": 16, "coord_out": 8, "d_model": 16, "n_heads": 4, "d_ff": 32,
             "n_layers": 2, "step_dim": 8, "dir_hidden": [32, 16], "mag_hidden": [16, 8],
             "critic_hidden": 16}
#: The student: causal, observation stride 3 (the teacher: window, stride 2).
STUDENT_SET = {"arch": TINY_ARCH, "obs_stride": 3, "threads": 1, "epochs": 3, "batch_size": 1,
               "lr_encoder": 1e-2, "lr_actor": 1e-2, "lr_magnitude": 1e-2, "dropout": 0.0}


@pytest.fixture(scope="module")
def tensors(tiny_dataset):
    """Teacher shards (kf6 window, stride 2) and student shards (kf6 causal, stride 3)."""
    out = tiny_dataset.parent / "tensors-distill"
    b = sutureformer_binary()
    for mode, stride in (("window", 2), ("causal", 3)):
        _run(b, ["prepare", "--data", str(tiny_dataset), "--setting", "kf6", "--out", str(out),
                 "--split", "train,val", "--guidance", mode, "--obs-stride", str(stride)])
    return out


@pytest.fixture(scope="module")
def teacher_bundle(tmp_path_factory):
    """A seeded tiny window-mode teacher (stride 2, hold guidance) whose last direction
    layer is scaled by 8, so that its policy is far from uniform and differs per state."""
    arch = Architecture.from_dict({**dataclasses.asdict(STUDENT), **TINY_ARCH})
    torch.manual_seed(7)
    model = SutureFormer(arch, 0.05)
    with torch.no_grad():
        last = model.policy.dir_head.l2
        last.weight.mul_(8.0)
        last.bias.copy_(torch.linspace(-2.0, 2.0, 9))
    spec = ModelSpec.for_setting(arch, "kf6", "window", extrapolator="hold", obs_stride=2)
    folder = tmp_path_factory.mktemp("teacher") / "bundle"
    write_bundle(model, spec, folder, "tiny-teacher", {"generator": "test_distill.py"})
    return folder


def tiny_config(teacher, **kw):
    # The tiny teacher has the student's sizes, so the 1/8 cost budget cannot hold.
    return load_distill_config("student-kf6", {"teacher": str(teacher), "enforce_budget": False, **kw},
                               STUDENT_SET)


def test_kl_is_the_textbook_value():
    t = torch.log(torch.tensor([[0.5, 0.25, 0.25]]))
    s = torch.log(torch.tensor([[0.25, 0.5, 0.25]]))
    want = 0.5 * np.log(2.0) + 0.25 * np.log(0.5)
    assert float(kl_teacher_student(t, s)) == pytest.approx(want, abs=1e-7)
    assert float(kl_teacher_student(t, t)) == pytest.approx(0.0, abs=1e-7)


def test_budget_figures_and_the_presets():
    # Hand-counted: the teacher's convolutions (method.md §5) and the default student's.
    assert bud.conv_macs(TEACHER) == 283_115_520
    assert bud.conv_macs(STUDENT) == 18_874_368
    model = SutureFormer(TEACHER, 0.05)
    n = sum(v.numel() for k, v in {**model.encoder.state_dict(), **model.policy.state_dict()}.items()
            if ".bn." not in k) + sum(c.weight.shape[0] for c in model.encoder.cnn)  # folded biases
    assert bud.weight_values(TEACHER) == n == 2_935_946
    for name in ("student-kf6", "student-kf3"):
        cfg = load_distill_config(name)
        s = cfg.student_config()
        assert s.guidance_mode == "causal" and cfg.teacher.startswith(("models/teacher-", "models/paper-", "models/bc-regress-"))
        # Against the bundled teacher's sizes (the ours-* presets), not the reference's.
        teacher_arch = load_config(name.replace("student", "ours")).architecture()  # = paper-kf6's
        b = bud.budget(s.architecture(), s.obs_stride, teacher=teacher_arch)
        assert b.teacher_frame_macs == bud.frame_macs(STUDENT)
        assert b.violations() == [], b.violations()
        assert b.frame_macs_ratio <= 1 / 8 and b.weight_bytes <= 1_000_000
        assert b.stream_bytes <= 512_000
    with pytest.raises(ConfigError, match="over budget"):
        load_distill_config("student-kf6", student_overrides={"arch": "student"})
    with pytest.raises(ConfigError, match="causal"):
        load_distill_config("student-kf6", student_overrides={"guidance_mode": "window"})
    with pytest.raises(ConfigError, match="lambda_kl"):
        load_distill_config("student-kf6", {"lambda_kl": "big"})


def test_teacher_targets_and_alignment(tensors, teacher_bundle):
    cfg = tiny_config(teacher_bundle)
    teacher = load_teacher(teacher_bundle)
    assert (teacher.spec.guidance_mode, teacher.spec.obs_stride) == ("window", 2)
    scfg = resolve_student(cfg, teacher)
    assert scfg.extrapolator == "hold" and scfg.training_guidance == "matched:hold"
    tcfg = dataclasses.replace(scfg, guidance_mode="window", obs_stride=2)
    s = prepare_split(open_split(tensors, scfg, "train"), scfg)
    t = prepare_split(open_split(tensors, tcfg, "train"), tcfg)
    check_aligned(s, t, "hold")
    tt = teacher_targets(teacher, t, tcfg, torch.device("cpu"))
    # Rollout states: q_0 is the last observed point; q_{k+1} = clamp(q_k + m_k d_k).
    from sutureformer_train.reference import ACTION_VECTORS
    for i in range(len(t.data)):
        a, b = t.offsets[i], t.offsets[i + 1]
        q, lg, m = tt.roll_pos[a:b], tt.roll_logits[a:b], tt.roll_mag[a:b]
        np.testing.assert_array_equal(q[0], t.data.obs(i, "obs_coords")[-1])
        pi = torch.softmax(torch.from_numpy(lg), -1).numpy()
        step = np.clip(q[:-1] + m[:-1] * (pi[:-1] @ ACTION_VECTORS), 0.0, 1.0)
        np.testing.assert_allclose(q[1:], step, atol=1e-6)
        np.testing.assert_array_equal(tt.logits[a], tt.roll_logits[a])  # k = 0: same state
    assert np.abs(tt.logits).max() > 1.0  # a peaked teacher
    other = prepare_split(open_split(tensors, scfg, "val"), scfg)
    with pytest.raises(DistillError, match="differs|trajectories"):
        check_aligned(other, t, "hold")


def test_distillation_lowers_the_kl_and_resumes_exactly(tensors, teacher_bundle, tmp_path):
    cfg = tiny_config(teacher_bundle)
    teacher = load_teacher(teacher_bundle)
    scfg = resolve_student(cfg, teacher)
    tcfg = dataclasses.replace(scfg, guidance_mode="window", obs_stride=2)
    cpu = torch.device("cpu")
    train_s = prepare_split(open_split(tensors, scfg, "train"), scfg)
    train_t = prepare_split(open_split(tensors, tcfg, "train"), tcfg)
    tt = teacher_targets(teacher, train_t, tcfg, cpu)
    before = evaluate_kl(build_model(scfg), train_s, tt, cfg, scfg, cpu)
    summary = distill(cfg, tensors, tmp_path / "run", log=lambda *_: None, export=False)
    assert summary["epochs_run"] == 3
    ck = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    student = build_model(scfg)
    student.load_state_dict(ck["student"])
    after = evaluate_kl(student, train_s, tt, cfg, scfg, cpu)
    print(f"train KL before {before['kl']:.4f}, after 3 epochs {after['kl']:.4f}")
    assert after["kl"] < 0.7 * before["kl"], (before, after)
    assert after["loss"] < before["loss"]
    log = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert log[0].startswith("epoch,steps") and len(log) == 4
    assert json.loads((tmp_path / "run" / "config.json").read_text())["teacher"] == str(teacher_bundle)
    # Interrupted after one epoch and resumed: the same student, bit for bit.
    assert distill(cfg, tensors, tmp_path / "r2", stop_after=1, log=lambda *_: None,
                   export=False) == {"stopped_after": 1}
    distill(None, tensors, tmp_path / "r2", resume=True, log=lambda *_: None, export=False)
    ck2 = torch.load(tmp_path / "r2" / "checkpoint.pt", weights_only=False)
    for k, v in ck["student"].items():
        assert torch.equal(v, ck2["student"][k]), k
    with pytest.raises(DistillError, match="already holds a run"):
        distill(cfg, tensors, tmp_path / "run", log=lambda *_: None)


def test_student_bundle_streams_bit_identically(tensors, teacher_bundle, tmp_path):
    cfg = tiny_config(teacher_bundle, description="one epoch, exported")
    cfg.student = {**cfg.student, "epochs": 1}
    summary = distill(cfg, tensors, tmp_path / "run", log=lambda *_: None)
    folder = tmp_path / "run" / "bundle"
    man = json.loads((folder / "model.json").read_text())
    assert summary["bundle"] == str(folder)
    assert (man["guidance_mode"], man["obs_stride"], man["extrapolator"]) == ("causal", 3, "hold")
    assert man["training"]["teacher"]["guidance_mode"] == "window"
    assert man["training"]["generator"] == "models/train/distill.py"
    # An observation of 11 frames (every video frame: the stride is the runtime's) with the
    # PyTorch z_ctx of every prefix; the native stream must equal its full recompute bit for
    # bit and PyTorch to 1e-4.
    student = load_teacher(folder).model  # the bundle's weights, folded, eval mode
    g = torch.Generator().manual_seed(3)
    t_len = 11
    images = torch.rand(1, t_len, 4, 128, 128, generator=g)
    coords = 0.3 + 0.4 * torch.rand(1, t_len, 2, generator=g)
    z = []
    with torch.no_grad():
        for n in range(1, t_len + 1):
            mask = torch.zeros(1, n)
            mask[0, kept_frames(n, 3)] = 1.0
            z.append(student.encoder(images[:, :n], coords[:, :n], mask)[0])
    inputs = tmp_path / "inputs.safetensors"
    save_file({"images": images[0].numpy(), "coords": coords[0].numpy(),
               "z_frames": torch.stack(z).numpy()}, str(inputs))
    r = subprocess.run([str(sutureformer_binary()), "stream-check", "--model", str(folder),
                        "--inputs", str(inputs)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["bit_identical"] and rep["mismatched_frames"] == [] and rep["frames"] == t_len
    assert rep["max_abs_stream_vs_encode"] == 0.0 and rep["reference_max_rel"] < 1e-4
    # The budget formulas of budget.py equal the native runtime's own sizes.
    arch = student.arch
    assert rep["stream_bytes"] == 4 * bud.stream_values(arch, 256, 3)
    assert rep["weight_bytes"] == 4 * bud.weight_values(arch)
    assert rep["conv_macs"] == bud.conv_macs(arch)
    assert man["training"]["budget"]["stream_bytes"] == rep["stream_bytes"]
    # A wrong reference fails the check.
    save_file({"images": images[0].numpy(), "coords": coords[0].numpy(),
               "z_frames": torch.stack(z).numpy() + 0.5}, str(inputs))
    r = subprocess.run([str(sutureformer_binary()), "stream-check", "--model", str(folder),
                        "--inputs", str(inputs)], capture_output=True, text=True)
    assert r.returncode != 0 and "reference" in r.stderr


def test_preset_student_sizes_from_the_native_runtime(tmp_path):
    """The kf6 preset's student (random weights) as a bundle: core's own figures meet the
    budgets, equal budget.py's, and the stream equals its full recompute."""
    cfg = load_distill_config("student-kf6")
    scfg = cfg.student_config()
    model = build_model(scfg)
    spec = ModelSpec.for_setting(model.arch, "kf6", "causal", extrapolator="hold", obs_stride=3)
    write_bundle(model.eval(), spec, tmp_path / "b", "student-kf6-random", {})
    g = torch.Generator().manual_seed(5)
    inputs = tmp_path / "inputs.safetensors"
    save_file({"images": torch.rand(7, 4, 128, 128, generator=g).numpy(),
               "coords": torch.rand(7, 2, generator=g).numpy()}, str(inputs))
    r = subprocess.run([str(sutureformer_binary()), "stream-check", "--model", str(tmp_path / "b"),
                        "--inputs", str(inputs), "--budget-frames", "256"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    print("native figures of the student-kf6 preset:", rep)
    b = bud.budget(model.arch, 3)
    assert rep["bit_identical"]
    assert (rep["stream_bytes"], rep["weight_bytes"], rep["conv_macs"]) == (
        b.stream_bytes, b.weight_bytes, b.conv_macs)
    assert rep["stream_bytes"] <= 512_000 and rep["weight_bytes"] <= 1_000_000


def test_teacher_from_a_trainer_checkpoint(tmp_path):
    """A train.py checkpoint (best model absent: the last one) loads as a folded, frozen
    teacher that computes what the trained model computes in eval mode."""
    from sutureformer_train.trainconfig import load_config
    tcfg = load_config("ours-kf6", [], {"arch": TINY_ARCH, "obs_stride": 2, "threads": 1})
    model = build_model(tcfg)
    with torch.no_grad():  # non-trivial BatchNorm statistics, so folding matters
        for conv in model.encoder.cnn:
            conv.bn.running_mean.uniform_(-0.3, 0.3)
            conv.bn.running_var.uniform_(0.5, 2.0)
    path = tmp_path / "checkpoint.pt"
    torch.save({"format": 1, "config": tcfg.to_dict(), "epoch": 4,
                "learner": {"model": model.state_dict()}, "best": {"model": None}}, path)
    teacher = load_teacher(path)
    assert teacher.info["kind"] == "checkpoint" and teacher.info["epoch"] == 4
    assert (teacher.spec.guidance_mode, teacher.spec.obs_stride, teacher.spec.extrapolator) == (
        "window", 2, "hold")
    g = torch.Generator().manual_seed(2)
    images, coords = torch.rand(1, 3, 4, 128, 128, generator=g), torch.rand(1, 3, 2, generator=g)
    mask = torch.ones(1, 3)
    with torch.no_grad():
        want = model.eval().encoder(images, coords, mask)
        got = teacher.model.encoder(images, coords, mask)
    assert float((got - want).abs().max()) < 1e-5
    assert not any(p.requires_grad for p in teacher.model.parameters())
    with pytest.raises(DistillError, match="neither"):
        load_teacher(tmp_path / "absent")


def test_cli_prints_the_configuration_and_budget():
    import sys
    from pathlib import Path
    script = Path(__file__).resolve().parents[1] / "distill.py"
    r = subprocess.run([sys.executable, str(script), "--preset", "student-kf3", "--print-config"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["config"]["student"]["setting"] == "kf3" and out["budget"]["stream_bytes"] <= 512_000
    r = subprocess.run([sys.executable, str(script), "--preset", "student-kf3",
                        "--student-set", "arch=\"teacher\"", "--print-config"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "over budget" in r.stderr


def test_distillation_refuses_validation_in_train(tiny_dataset, teacher_bundle, tmp_path):
    """Shards prepared with the val patient in train as well (`prepare --splits`): the
    trainer then needs select = "last"; distillation, which always chooses its epoch on
    validation, refuses them before training."""
    split = json.loads((tiny_dataset / "dataset.json").read_text())["split"]
    (tmp_path / "split.json").write_text(json.dumps({**split, "train": split["train"] + split["val"]}))
    out = tmp_path / "tensors"
    b = sutureformer_binary()
    for mode, stride in (("window", 2), ("causal", 3)):
        _run(b, ["prepare", "--data", str(tiny_dataset), "--splits", str(tmp_path / "split.json"),
                 "--setting", "kf6", "--out", str(out), "--split", "train,val", "--guidance", mode,
                 "--obs-stride", str(stride)])
    with pytest.raises(DistillError, match=r"share 2 trajectories \(first 0.*read training data"):
        distill(tiny_config(teacher_bundle), out, tmp_path / "run", log=lambda *_: None)
    assert not (tmp_path / "run" / "checkpoint.pt").exists()
