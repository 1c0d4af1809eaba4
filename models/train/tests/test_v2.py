"""Ours, version 2 (method.md §8.3): the training fixes as preset values, on the tiny
dataset of conftest (synth + prepare by the Rust binary) and on hand-made inputs."""

import copy
import dataclasses
import hashlib
import json
import math
import shutil

import numpy as np
import onnx
import pytest
import torch
from safetensors.numpy import load_file, save_file

from sutureformer_train.batches import encode, make_batch, open_split, prepare_split
from sutureformer_train.bundle import compare_bundle, verify_manifest, write_bundle
from sutureformer_train.config import HORIZON_SCALE, Architecture, ModelSpec
from sutureformer_train.golden import GOLDEN_ARCHS, golden_model
from sutureformer_train.model import SutureFormer, step_input
from sutureformer_train.reference import ACTION_VECTORS, expert_action
from sutureformer_train.shards import SplitData, map_safetensors
from sutureformer_train.trainconfig import ConfigError, load_config
from sutureformer_train.trainer import (
    Learner,
    TrainError,
    rollout_relabel,
    rollout_transitions,
    step_error,
    train,
)
from sutureformer_train.validation import rollout_ragged, validate

from test_train import TINY, TINY_ARCH, tiny_config

QUIET = lambda *_: None  # noqa: E731


@pytest.fixture(scope="module")
def splits(tiny_tensors):
    cfg = tiny_config()
    return cfg, prepare_split(open_split(tiny_tensors, cfg, "train"), cfg), \
        prepare_split(open_split(tiny_tensors, cfg, "val"), cfg)


def tiny2(ablations=(), **kw):
    """`ours2-kf6` at tiny sizes (its coord_freqs 8 kept) on the stride-2 test shards."""
    return load_config("ours2-kf6", list(ablations), {**TINY, "arch": {**TINY_ARCH, "coord_freqs": 8}, **kw})


# ----------------------------------------------------------------------------- presets


def test_ours2_presets_and_their_keys():
    for setting, name in (("kf6", "ours2-kf6"), ("kf3", "ours2-kf3")):
        c, ours = load_config(name), load_config(f"ours-{setting}")
        assert c.setting == setting
        assert (c.training_guidance, c.extrapolator) == ("matched:kinematic", "kinematic")
        assert (c.step_loss, c.lambda_step) == ("pixel", 0.1)
        assert (c.guidance_noise_fraction, c.coord_jitter) == (0.0, 0.0004)
        assert c.arch["coord_freqs"] == 8 and c.architecture().coord_in == 32
        assert "step_inputs" not in c.arch and c.architecture().step_inputs == 1
        assert (c.ema_decay, c.rollout_share, c.regress_detach) == (0.999, 0.5, True)
        changed = {k for k, v in c.to_dict().items() if ours.to_dict()[k] != v}
        assert changed == {"name", "preset", "description", "training_guidance", "extrapolator",
                           "step_loss", "guidance_noise_fraction", "coord_jitter", "arch",
                           "ema_decay", "rollout_share"}
        for ab, keys in (("bc", {"policy_loss"}), ("no-cql", {"alpha_cql"}), ("no-vision", {"vision"}),
                         ("bc-regress", {"objective", "rollout_share"})):
            over = load_config(name, [ab])
            diff = {k for k, v in over.to_dict().items() if c.to_dict()[k] != v}
            assert diff == {"name", "preset"} | keys, ab
    # The defaults keep today's recipe: the paper / reference / ours presets are unchanged.
    for name in ("paper", "reference-kf6", "reference-kf3", "ours-kf6", "ours-kf3", "paper-kf6"):
        c = load_config(name)
        assert (c.step_loss, c.ema_decay, c.rollout_share) == ("magnitude", 0.0, 0.0), name
        assert c.regress_detach is True and "step_inputs" not in c.arch


def test_new_keys_are_validated():
    bad = {"step_loss": "meters", "lambda_step": -1.0, "ema_decay": 1.0, "rollout_share": 1.5,
           "coord_jitter": -0.1, "guidance_noise_std": -0.02}
    for k, v in bad.items():
        with pytest.raises(ConfigError, match=k):
            load_config("ours-kf6", overrides={k: v})
    with pytest.raises(ConfigError, match="must be true or false"):
        load_config("ours-kf6", overrides={"regress_detach": 1})
    with pytest.raises(ConfigError, match="step_inputs"):
        load_config("ours-kf6", overrides={"arch": {"base": "student", "step_inputs": 2}})
    with pytest.raises(ConfigError, match="rollout_share"):
        load_config("ours-kf6", ["bc-regress"], {"rollout_share": 0.5})
    with pytest.raises(ConfigError, match="extrapolator must be 'kinematic'"):
        load_config("ours-kf6", overrides={"training_guidance": "matched:kinematic"})
    c = load_config("ours-kf6", overrides={"arch": {"base": "student", "step_inputs": 3},
                                           "regress_detach": False, "ema_decay": 0.5})
    assert c.arch["step_inputs"] == 3 and c.regress_detach is False and c.ema_decay == 0.5


# ----------------------------------------------------------------------------- step input


def test_step_input_values():
    k = torch.arange(4)
    one = step_input(k, 4, 1)
    assert one.dtype == torch.float32 and one.shape == (4, 1)
    assert one[:, 0].tolist() == [0.0, 0.25, 0.5, 0.75]
    # The same f32 values as the method's k / n_pred in numpy f32 (what batches stored).
    n = 7
    np.testing.assert_array_equal(step_input(torch.arange(n), n, 1)[:, 0].numpy(),
                                  np.arange(n, dtype=np.float32) / np.float32(n))
    three = step_input(k, 4, 3)
    assert three.shape == (4, 3) and HORIZON_SCALE == 64.0
    np.testing.assert_array_equal(three.numpy(), [[0, 0.25, 1 / 16], [0.25, 0.5, 1 / 16],
                                                  [0.5, 0.75, 1 / 16], [0.75, 1.0, 1 / 16]])
    # Broadcasting: one k against a batch of horizons (validation's ragged rollout).
    ragged = step_input(2, torch.tensor([4, 8, 32]), 3)
    np.testing.assert_allclose(ragged.numpy(), [[0.5, 0.75, 4 / 64], [0.25, 0.375, 8 / 64],
                                                [2 / 32, 3 / 32, 0.5]], rtol=0, atol=0)
    with pytest.raises(ValueError, match="step_inputs"):
        step_input(k, 4, 2)


def test_step_inputs_3_batches_model_and_export(splits, tmp_path):
    cfg, train_set, val_set = splits
    cfg3 = dataclasses.replace(cfg, arch={**cfg.arch, "step_inputs": 3}).resolved()
    assert cfg3.arch["step_inputs"] == 3
    d = train_set.data
    batch = make_batch(train_set, np.array([0, 1]), cfg3, None, 0.0, "hold")
    n0 = d.trajectories[0].n_pred
    assert batch.ratio.shape == (batch.row.shape[0], 3)
    f = np.float32
    np.testing.assert_array_equal(batch.ratio[:3].numpy(),
                                  [[f(k) / f(n0), f(k + 1) / f(n0), f(n0) / f(64)] for k in range(3)])
    learner = Learner(cfg3, torch.device("cpu"))
    assert learner.model.policy.step.weight.shape == (cfg3.arch["step_dim"], 3)
    out = learner.step(batch, np.random.default_rng(0))
    assert all(math.isfinite(v) for v in out.values())
    assert math.isfinite(validate(learner.model, val_set, cfg3, torch.device("cpu"))["ade"])
    # Export: policy.onnx's step_ratio is [B,3]; nothing else of the contract changes.
    arch = dataclasses.replace(GOLDEN_ARCHS["student"], step_inputs=3)
    torch.manual_seed(0)
    model = SutureFormer(arch, 0.05)
    assert "step_inputs" not in GOLDEN_ARCHS["student"].to_dict()
    assert arch.to_dict()["step_inputs"] == 3 and json.loads(arch.to_json())["step_inputs"] == 3
    man = write_bundle(model, ModelSpec.for_setting(arch, "kf6", "window"), tmp_path, "s3", {})
    assert man["architecture"]["step_inputs"] == 3
    assert man["onnx"]["policy"]["inputs"] == ["z_ctx", "pos", "goal", "step_ratio"]
    graph = onnx.load(str(tmp_path / "policy.onnx")).graph
    dims = {i.name: [d.dim_value or d.dim_param for d in i.type.tensor_type.shape.dim] for i in graph.input}
    assert dims["step_ratio"][1] == 3 and dims["pos"][1] == 2 and dims["z_ctx"][1] == arch.d_model
    assert load_file(str(tmp_path / "weights.safetensors"))["step.weight"].shape == (arch.step_dim, 3)
    g = torch.Generator().manual_seed(3)
    enc_in = (torch.rand(2, 3, 4, 128, 128, generator=g), torch.rand(2, 3, 2, generator=g), torch.ones(2, 3))
    pol_in = (torch.randn(4, arch.d_model, generator=g), torch.rand(4, 2, generator=g),
              torch.rand(4, 2, generator=g), step_input(torch.arange(4), 4, 3))
    for backend, outs in compare_bundle(tmp_path, model, enc_in, pol_in, use_tract=False).items():
        for name, err in outs.items():
            assert err["max_rel"] < 1e-4, (backend, name, err)


# ----------------------------------------------------------------------------- step loss


def test_step_error_by_hand():
    big = torch.full((2, 9), -1e4)
    big[0, 2] = 0.0                      # right: d = (1, 0)
    big[1] = 0.0                         # uniform: d = mean of the action table = (0, 0)
    mag = torch.tensor([[0.01], [0.03]])
    pos = torch.tensor([[0.5, 0.5], [0.2, 0.4]])
    target = torch.tensor([[0.52, 0.5], [0.21, 0.38]])
    scale = torch.tensor([[1263.0, 901.0], [319.0, 239.0]])
    got = step_error(big, mag, pos, target, scale)
    want = [(0.51 - 0.52) ** 2 * 1263 ** 2, (0.01 * 319) ** 2 + (0.02 * 239) ** 2]
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-4)


def test_pixel_step_loss_is_trained(splits):
    """`step_loss = pixel`: the logged step loss is the mean pixel step error of the batch's
    transitions, the actor loss is λ_BC CE + λ_step step (no λ_mag term), and the magnitude
    head and the encoder move. Under `magnitude` the step loss is logged, not trained."""
    cfg, train_set, _ = splits
    d = train_set.data
    for mode in ("pixel", "magnitude"):
        c = dataclasses.replace(tiny_config(["bc"], step_loss=mode, lambda_step=0.25), dropout=0.0)
        learner = Learner(c, torch.device("cpu"))
        batch = make_batch(train_set, np.array([0, 1]), c, None, 0.0, "hold")
        np.testing.assert_array_equal(batch.scale[0].numpy(), d.frame_scale(0))
        with torch.no_grad():
            m = copy.deepcopy(learner.model).train()  # batch statistics, as the step sees them
            s = m.policy.state(encode(m, batch)[batch.row], batch.pos, batch.goal, batch.ratio)
            logits, mag = m.policy.heads(s)
            want_step = float(step_error(logits, mag, batch.pos, batch.target, batch.scale).mean())
            ce = float(torch.nn.functional.cross_entropy(logits, batch.action))
            mse = float(torch.nn.functional.mse_loss(mag, batch.mag))
        mag_head = [p.clone() for p in learner.model.policy.mag_head.parameters()]
        enc = learner.model.encoder.obs_proj.weight.clone()
        out = learner.step(batch, np.random.default_rng(0))
        assert out["step_loss"] == pytest.approx(want_step, rel=1e-4)
        assert out["mag_loss"] == pytest.approx(mse, rel=1e-4)
        extra = 0.25 * want_step if mode == "pixel" else 100.0 * mse
        assert out["actor_loss"] == pytest.approx(c.lambda_bc * ce + extra, rel=1e-4)
        assert not torch.equal(enc, learner.model.encoder.obs_proj.weight)
        moved = any(not torch.equal(a, b) for a, b in zip(mag_head, learner.model.policy.mag_head.parameters()))
        assert moved


# ----------------------------------------------------------------------------- augmentation


def test_no_guidance_noise_and_small_jitter(splits):
    cfg, train_set, _ = splits
    c = dataclasses.replace(cfg, guidance_noise_fraction=0.0, coord_jitter=0.0004,
                            temporal_dropout=0.0)
    plain = make_batch(train_set, np.array([0, 1]), c, None, 0.0, "hold")
    for seed in range(5):
        aug = make_batch(train_set, np.array([0, 1]), c, np.random.default_rng(seed), 0.0, "hold")
        assert torch.equal(aug.goal, plain.goal)  # no noise at all
        jitter = (aug.coords - plain.coords)[plain.mask > 0]
        assert 0 < jitter.abs().max() < 0.003 and jitter.std() < 0.0008


# ----------------------------------------------------------------------------- EMA


def test_ema_after_two_updates_by_hand(splits):
    cfg, train_set, _ = splits
    c = dataclasses.replace(cfg, ema_decay=0.15)  # warm-up rates: min(0.15, 1/10), min(0.15, 2/11)
    learner = Learner(c, torch.device("cpu"))
    batch = make_batch(train_set, np.array([0, 1]), c, None, 0.0, "hold")
    assert learner.eval_model() is learner.ema.model and learner.ema.rate() == 0.1
    snaps = [copy.deepcopy(learner.model.state_dict())]
    for _ in range(2):
        learner.step(batch, np.random.default_rng(0))
        snaps.append(copy.deepcopy(learner.model.state_dict()))
    assert learner.ema.updates == 2 and learner.ema.rate() == 0.15
    d0, d1 = 0.1, 0.15
    ema = learner.ema.model.state_dict()
    n_avg = 0
    for k, v in ema.items():
        t0, t1, t2 = (s[k] for s in snaps)
        if v.dtype.is_floating_point and k.startswith(("encoder.", "policy.")):
            want = d1 * (d0 * t0.double() + (1 - d0) * t1.double()) + (1 - d1) * t2.double()
            torch.testing.assert_close(v.double(), want, rtol=1e-6, atol=1e-7, msg=k)
            n_avg += 1
        else:  # integer buffers and the critics: copies of the model
            assert torch.equal(v, t2), k
    assert any(k.endswith("running_var") for k in ema) and n_avg > 20
    assert not torch.equal(ema["policy.mag_head.l0.weight"], snaps[2]["policy.mag_head.l0.weight"])


# ----------------------------------------------------------------------------- bc-regress


def test_regress_detach_stops_the_gradient_through_later_states(splits):
    """With the position detached at the state encoders, the only path from p_0 to a later
    p_k is the additive chain: d p_k / d p_0 = I exactly (no clamping here); without it the
    coordinate encoders of the later states add their derivatives. The heads and the
    coordinate encoders still get gradient, and the loss value does not change."""
    cfg, train_set, _ = splits
    c = dataclasses.replace(load_config("ours-kf6", ["bc-regress"], TINY), dropout=0.0)
    model = Learner(c, torch.device("cpu")).model.eval()
    batch = make_batch(train_set, np.array([0, 1]), c, None, 0.0, "hold")
    with torch.no_grad():
        z = encode(model, batch)
    first = torch.nonzero(batch.ratio[:, 0] == 0).squeeze(1)
    later = first + 3  # k = 3 of each trajectory
    assert (batch.pos[first] > 0.2).all() and (batch.pos[first] < 0.8).all()  # 4 steps of <= 0.05: no clamp
    grads = {}
    for detach in (True, False):
        b = dataclasses.replace(batch, pos=batch.pos.clone().requires_grad_())
        model.zero_grad()
        visited = rollout_transitions(model.policy, z, b, detach=detach)
        visited[later, 0].sum().backward()
        grads[detach] = b.pos.grad[first].clone()
        if detach:
            assert model.policy.mag_head.l0.weight.grad.abs().sum() > 0
            assert model.policy.dir_head.l0.weight.grad.abs().sum() > 0
            assert model.policy.coord_pos.l0.weight.grad.abs().sum() > 0
    assert torch.equal(grads[True], torch.tensor([[1.0, 0.0], [1.0, 0.0]]))
    assert (grads[False] - grads[True]).abs().max() > 1e-4
    # The loss is the same either way (the forward is unchanged); the update is not.
    out = {}
    for detach in (True, False):
        learner = Learner(dataclasses.replace(c, regress_detach=detach), torch.device("cpu"))
        out[detach] = (learner.step(batch, np.random.default_rng(0))["regress_loss"],
                       learner.model.policy.coord_pos.l0.weight.grad.clone())
    assert out[True][0] == out[False][0]
    assert (out[True][1] - out[False][1]).abs().max() > 1e-6 * out[True][1].abs().max()


# ----------------------------------------------------------------------------- rollout states


def test_expert_action_is_cores_rule(splits):
    _, train_set, _ = splits
    d = train_set.data
    for i in range(len(d)):
        gt = np.array(d.pred(i, "pred_coords"), np.float32)
        pos = np.concatenate([np.array(d.obs(i, "obs_coords"))[-1:], gt[:-1]])
        a, m = expert_action(torch.from_numpy(gt) - torch.from_numpy(pos))
        np.testing.assert_array_equal(a.numpy(), np.asarray(d.pred(i, "expert_action")))
        np.testing.assert_allclose(m[:, 0].numpy(), np.asarray(d.pred(i, "expert_mag")), rtol=1e-6)
    cases = {(0.01, 0.0): 2, (0.0, -0.01): 0, (1e-7, 0.0): 8, (-0.01, -0.01): 7, (0.003, 0.004): 3,
             (-0.02, 0.001): 6, (0.0, 0.0): 8}
    a, m = expert_action(torch.tensor(list(cases)))
    assert a.tolist() == list(cases.values())
    np.testing.assert_allclose(m[:, 0].numpy(), [math.hypot(*c) for c in cases], rtol=1e-6)


def test_rollout_states_are_relabelled_toward_their_targets(splits):
    cfg, train_set, _ = splits
    c = dataclasses.replace(cfg, rollout_share=1.0, dropout=0.0)
    d = train_set.data
    rows = np.array([0, 1])
    drawn = make_batch(train_set, rows, c, np.random.default_rng(0), 0.0, "hold")
    assert torch.equal(drawn.relabel, drawn.ratio[:, 0] > 0)  # share 1: every k >= 1
    none = make_batch(train_set, rows, dataclasses.replace(c, rollout_share=0.0),
                      np.random.default_rng(0), 0.0, "hold")
    assert not none.relabel.any()
    batch = make_batch(train_set, rows, c, None, 0.0, "hold")
    batch = dataclasses.replace(batch, relabel=batch.ratio[:, 0] > 0)
    learner = Learner(c, torch.device("cpu"))
    model = learner.model.eval()
    with torch.no_grad():
        z = encode(model, batch)
    pos, action, mag = rollout_relabel(model.policy, z, batch)
    # q_k is the §6 rollout's position before step k (validation's rollout, same guidance).
    n_pred = torch.tensor([t.n_pred for t in d.trajectories])
    g = torch.zeros(2, int(n_pred.max()), 2)
    k = torch.cat([torch.arange(int(n)) for n in n_pred])
    g[batch.row, k] = batch.goal
    first = torch.nonzero(k == 0).squeeze(1)
    ragged = rollout_ragged(model.policy, z, batch.pos[first], g, n_pred)
    for b in range(2):
        idx = torch.nonzero(batch.row == b).squeeze(1)
        torch.testing.assert_close(pos[idx[1:]], ragged[b, : len(idx) - 1], rtol=0, atol=1e-6)
        assert torch.equal(pos[idx[0]], batch.pos[idx[0]])
    # Relabelled: the compass direction of largest cosine toward p*_k, magnitude |p*_k - q_k|.
    delta = (batch.target - pos).numpy().astype(np.float64)
    norm = np.linalg.norm(delta, axis=1)
    cos = delta @ ACTION_VECTORS[:8].T.astype(np.float64) / norm[:, None]
    want = np.where(norm < 1e-6, 8, cos.argmax(1))
    assert (want[batch.relabel.numpy()] == action.numpy()[batch.relabel.numpy()]).all()
    np.testing.assert_allclose(mag[:, 0].numpy(), norm, rtol=1e-5)
    keep = ~batch.relabel
    assert torch.equal(action[keep], batch.action[keep]) and torch.equal(mag[keep], batch.mag[keep])
    assert (pos[batch.relabel] - batch.pos[batch.relabel]).abs().max() > 1e-4  # the policy drifted
    # One update: the critics train on the teacher-forced transitions only (identical to a
    # run without rollout states), the actor's losses see the relabelled ones.
    results = {}
    for share, b in ((1.0, batch), (0.0, dataclasses.replace(batch, relabel=torch.zeros_like(batch.relabel)))):
        torch.manual_seed(0)
        lr = Learner(dataclasses.replace(c, rollout_share=share), torch.device("cpu"))
        torch.manual_seed(0)
        out = lr.step(b, np.random.default_rng(0))
        results[share] = (out, copy.deepcopy(lr.model.state_dict()))
    (o1, s1), (o0, s0) = results[1.0], results[0.0]
    assert o1["critic_loss"] == o0["critic_loss"] and o1["bc_loss"] != o0["bc_loss"]
    for key, v in s1.items():
        if key.startswith("critic"):
            assert torch.equal(v, s0[key]), key
    assert not torch.equal(s1["policy.dir_head.l0.weight"], s0["policy.dir_head.l0.weight"])


# ----------------------------------------------------------------------------- kinematic


KIN_RECORD = {"weights": "kinematic.safetensors", "lambda": 1.0, "folds": 2,
              "fold_rule": "test", "fold_patients": [["p0"], ["p1"]], "fold_lambdas": [1.0, 1.0],
              "fold_val_ade": [1.0, 2.0], "fold_sha256": ["0", "1"]}


def kinematic_tensors(src_root, out_root, weights: bytes, offset=0.001):
    """Copies of the tiny train and val shards with a fake `guidance_kinematic` (the hold
    guidance moved by `offset`), its record in the metadata and the weights file beside
    index.json — what `prepare --kinematic` writes."""
    rec = {**KIN_RECORD, "weights_sha256": hashlib.sha256(weights).hexdigest()}
    for split in ("train", "val"):
        src, dst = src_root / "kf6-window" / split, out_root / "kf6-window" / split
        shutil.copytree(src, dst)
        for shard in sorted(dst.glob("shard-*.safetensors")):
            tensors, meta = map_safetensors(shard)
            tensors = {k: np.array(v) for k, v in tensors.items()}
            sm = json.loads(meta["sutureformer"])
            sm["kinematic"] = rec
            hold = tensors["guidance_hold"]
            tensors["guidance_kinematic"] = np.clip(hold + np.float32(offset), 0, 1).astype(np.float32)
            shard.unlink()
            save_file(tensors, str(shard), metadata={**meta, "sutureformer": json.dumps(sm)})
        (dst / "kinematic.safetensors").write_bytes(weights)
    return out_root


@pytest.fixture(scope="module")
def kin_weights(tmp_path_factory):
    path = tmp_path_factory.mktemp("kw") / "k.safetensors"
    save_file({"weight": np.arange(12, dtype=np.float32).reshape(3, 4)}, str(path),
              metadata={"setting": "kf6"})
    return path.read_bytes()


def test_kinematic_guidance_and_bundle(tiny_tensors, kin_weights, tmp_path):
    root = kinematic_tensors(tiny_tensors, tmp_path / "tensors", kin_weights)
    cfg = tiny2(epochs=1)
    data = SplitData(root / "kf6-window" / "train")
    assert data.has_guidance("kinematic") and data.kinematic_record["folds"] == 2
    p = prepare_split(data, cfg)
    batch = make_batch(p, np.array([0]), cfg, None, 0.0, "kinematic")
    np.testing.assert_array_equal(batch.goal.numpy(), data.pred(0, "guidance_kinematic"))
    summary = train(cfg, root, tmp_path / "run", log=QUIET)
    bundle = tmp_path / "run" / "bundle"
    man = verify_manifest(bundle)
    assert man["format_version"] == 2 and man["extrapolator"] == "kinematic"
    assert (bundle / "kinematic.safetensors").read_bytes() == kin_weights
    assert man["files"]["kinematic.safetensors"] == {
        "sha256": hashlib.sha256(kin_weights).hexdigest(), "bytes": len(kin_weights)}
    assert set(man["files"]) == {"weights.safetensors", "encoder.onnx", "policy.onnx",
                                 "kinematic.safetensors"}
    assert man["training"]["training_guidance"] == "matched:kinematic"
    assert man["training"]["data"]["train"]["kinematic"]["folds"] == 2
    assert man["architecture"]["coord_freqs"] == 8 and man["architecture"]["coord_in"] == 32
    w = load_file(str(bundle / "weights.safetensors"))
    assert w["coord_pos.l0.weight"].shape == (TINY_ARCH["coord_hidden"], 32)
    assert math.isfinite(summary["best_val_ade"])
    (bundle / "kinematic.safetensors").write_bytes(kin_weights + b"\0")
    with pytest.raises(ValueError, match="SHA-256"):
        verify_manifest(bundle)
    # Other bundles keep format 1 and list no kinematic file.
    torch.manual_seed(0)
    plain = write_bundle(golden_model("student"), ModelSpec.for_setting(GOLDEN_ARCHS["student"], "kf3", "window"),
                         tmp_path / "plain", "plain", {}, kinematic_from=[root / "kf6-window" / "train"])
    assert plain["format_version"] == 1 and "kinematic.safetensors" not in plain["files"]


def test_kinematic_weights_must_agree(tiny_tensors, kin_weights, tmp_path):
    cfg = tiny2(epochs=1)
    root = kinematic_tensors(tiny_tensors, tmp_path / "a", kin_weights)
    (root / "kf6-window" / "val" / "kinematic.safetensors").write_bytes(kin_weights + b"\0")
    with pytest.raises(TrainError, match="SHA-256"):  # differs from the shards' record
        train(cfg, root, tmp_path / "run-a", log=QUIET, export=False)
    root = kinematic_tensors(tiny_tensors, tmp_path / "b", kin_weights)
    (root / "kf6-window" / "val" / "kinematic.safetensors").unlink()
    with pytest.raises(TrainError, match="missing"):
        train(cfg, root, tmp_path / "run-b", log=QUIET, export=False)
    # Without a record, two different copies are still refused.
    model = golden_model("student")
    spec = ModelSpec.for_setting(GOLDEN_ARCHS["student"], "kf3", "window", extrapolator="kinematic")
    (tmp_path / "x").mkdir()
    (tmp_path / "y").mkdir()
    (tmp_path / "x" / "kinematic.safetensors").write_bytes(kin_weights)
    (tmp_path / "y" / "kinematic.safetensors").write_bytes(kin_weights[:-1])
    with pytest.raises(ValueError, match="differs"):
        write_bundle(model, spec, tmp_path / "out", "k", {}, kinematic_from=[tmp_path / "x", tmp_path / "y"])
    with pytest.raises(ValueError, match="none given"):
        write_bundle(model, spec, tmp_path / "out", "k", {})
    # Shards without kinematic guidance cannot train matched:kinematic.
    with pytest.raises(TrainError, match="no kinematic guidance"):
        train(cfg, tiny_tensors, tmp_path / "run-c", log=QUIET, export=False)
    assert Architecture().to_dict().get("step_inputs") is None


def test_real_prepare_kinematic_bundle_runs_in_rust(tmp_path):
    """With the CLI's own `baseline --save-weights` and `prepare --kinematic`: the shards'
    record names the weights' SHA-256, the trained ours2 bundle (format 2, 8 coordinate
    frequencies, kinematic.safetensors) loads in the Rust runtime, and its keyframe ADE on
    val there equals the trainer's validation ADE."""
    import subprocess

    from conftest import _run, sutureformer_binary

    b = sutureformer_binary()
    if "--kinematic" not in subprocess.run([str(b), "prepare", "--help"], capture_output=True,
                                           text=True).stdout:
        pytest.skip(f"{b} predates `prepare --kinematic`")
    data, weights, tensors = tmp_path / "data", tmp_path / "k.safetensors", tmp_path / "tensors"
    _run(b, ["synth", "--out", str(data), "--patients", "6", "--trajectories-per-patient", "2"])
    _run(b, ["baseline", "--data", str(data), "--setting", "kf6", "--method", "kinematic",
             "--split", "val", "--out", str(tmp_path / "k.json"), "--save-weights", str(weights)])
    _run(b, ["prepare", "--data", str(data), "--setting", "kf6", "--out", str(tensors), "--split",
             "train,val", "--obs-stride", "2", "--kinematic", str(weights)])
    split = SplitData(tensors / "kf6-window" / "train")
    sha = hashlib.sha256(weights.read_bytes()).hexdigest()
    assert split.kinematic_record["weights_sha256"] == sha and split.has_guidance("kinematic")
    summary = train(tiny2(epochs=1), tensors, tmp_path / "run", log=QUIET)
    man = verify_manifest(tmp_path / "run" / "bundle")
    assert man["format_version"] == 2 and man["files"]["kinematic.safetensors"]["sha256"] == sha
    r = subprocess.run([str(b), "eval", "--data", str(data), "--setting", "kf6", "--split", "val",
                        "--methods", str(tmp_path / "run" / "bundle"), "--format", "json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    ade = json.loads(r.stdout)[str(tmp_path / "run" / "bundle")]["keyframe"]["ade"]
    assert ade == pytest.approx(summary["best_val_ade"], rel=1e-5)
