"""The trainer on a tiny dataset made by the Rust binary (synth + prepare; see conftest)."""

import copy
import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from sutureformer_train import cql
from sutureformer_train.bundle import verify_manifest
from sutureformer_train.distill import load_distill_config
from sutureformer_train.reference import ACTION_VECTORS, rollout
from sutureformer_train.shards import ShardError, SplitData, map_safetensors
from sutureformer_train.trainconfig import (
    ABLATION_DIR,
    PRESET_DIR,
    ConfigError,
    TrainConfig,
    config_from_dict,
    load_config,
    preset_values,
)
from sutureformer_train.batches import buckets_batches, encode, make_batch, open_split, prepare_split
from sutureformer_train.trainer import Learner, train
from sutureformer_train.validation import rollout_ragged

#: The golden student widths: a run of a few epochs takes seconds on 2 cores.
TINY_ARCH = {"base": "student", "cnn_channels": [4, 4, 4, 8, 8, 16, 16], "cnn_feat": 32,
             "coord_hidden": 16, "coord_out": 8, "d_model": 16, "n_heads": 4, "d_ff": 32,
             "n_layers": 2, "step_dim": 8, "dir_hidden": [32, 16], "mag_hidden": [16, 8],
             "critic_hidden": 16}
#: `ours-kf6` (matched:hold) at tiny sizes on the stride-2 test shards.
TINY = {"arch": TINY_ARCH, "obs_stride": 2, "threads": 1, "epochs": 2, "batch_size": 1}


def tiny_config(ablations=(), **kw) -> TrainConfig:
    return load_config("ours-kf6", list(ablations), {**TINY, **kw})


@pytest.fixture(scope="module")
def splits(tiny_tensors):
    cfg = tiny_config()
    return cfg, prepare_split(open_split(tiny_tensors, cfg, "train"), cfg), \
        prepare_split(open_split(tiny_tensors, cfg, "val"), cfg)


# ----------------------------------------------------------------------------- configuration


def test_presets_carry_the_method_tables():
    want = {  # method.md §8 table
        "reference-kf6": (100, 1e-4, 3e-4, 3e-4, 3e-4, 0.95, 0.2, 0.5, 0.3),
        "reference-kf3": (200, 2e-4, 1e-4, 3e-4, 5e-4, 0.93, 0.3, 0.005, 0.5),
        "paper": (100, 1e-4, 3e-4, 3e-4, 3e-4, 0.95, 0.2, 0.01, 1.0),
    }
    keys = ("epochs", "lr_encoder", "lr_actor", "lr_critic", "lr_magnitude", "gamma", "alpha",
            "alpha_cql", "lambda_bc")
    for name, values in want.items():
        c = load_config(name)
        assert tuple(getattr(c, k) for k in keys) == values, name
        assert c.training_guidance == "oracle" and c.arch["d_model"] == 256 and c.obs_stride == 1
        assert c.batch_size == 8 and c.buckets == 10 and c.n_step == 3 and c.tau == 0.005
        assert c.lambda_mag == 100 and c.policy_subset == 2048 and c.grad_clip == 1.0
    kf3 = load_config("reference-kf3")
    assert (kf3.temporal_dropout, kf3.delta_max) == (0.1, 0.07)
    paper_kf3 = load_config("paper", overrides={"setting": "kf3"})
    assert (paper_kf3.temporal_dropout, paper_kf3.delta_max) == (0.1, 0.07)  # setting constants
    for name in ("ours-kf6", "ours-kf3"):
        c = load_config(name)
        assert c.guidance_kind == "matched" and c.matched_extrapolator == c.extrapolator
        assert c.device == "cpu" and c.obs_stride > 1 and c.arch["d_model"] < 256


def test_ablations_are_one_value_changes_of_ours():
    names = sorted(p.stem for p in ABLATION_DIR.glob("*.toml"))
    assert names == ["bc", "bc-regress", "no-cql", "no-vision"]
    for base in ("ours-kf6", "ours-kf3", "ours2-kf6", "ours2-kf3"):
        ours = load_config(base).to_dict()
        for ab in names:
            changed = {k for k, v in load_config(base, [ab]).to_dict().items() if ours[k] != v}
            # bc-regress also turns rollout states off (it trains on its own rollouts): a
            # change only where the base has them (ours2-*).
            regress = {"objective"} | ({"rollout_share"} if ours["rollout_share"] > 0 else set())
            assert changed - {"name", "preset"} == {
                "bc": {"policy_loss"}, "bc-regress": regress, "no-cql": {"alpha_cql"},
                "no-vision": {"vision"}}[ab]
    assert load_config("ours-kf6", ["no-cql"]).alpha_cql == 0.0
    assert load_config("ours-kf6", ["no-cql"]).preset == "ours-kf6+no-cql"


def test_config_errors_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'lr'"):
        load_config("ours-kf6", overrides={"lr": 1.0})
    with pytest.raises(ConfigError, match="setting"):
        load_config("ours-kf6", overrides={"temporal_dropout": 0.5})
    with pytest.raises(ConfigError, match="kinematic"):
        load_config("ours-kf6", overrides={"training_guidance": "matched:kinematic",
                                           "extrapolator": "quadratic"})
    with pytest.raises(ConfigError, match="extrapolator must be 'circle'"):
        load_config("ours-kf6", overrides={"training_guidance": "matched:circle"})
    with pytest.raises(ConfigError, match="must be a number"):
        load_config("ours-kf6", overrides={"gamma": "high"})
    with pytest.raises(ConfigError, match="no file"):
        load_config("nonexistent")
    bad = tmp_path / "loop.toml"
    bad.write_text(f'extends = "{bad}"\n')
    with pytest.raises(ConfigError, match="extends itself"):
        preset_values(str(bad))
    c = tiny_config()
    assert config_from_dict(json.loads(json.dumps(c.to_dict()))).to_dict() == c.to_dict()
    assert {p.stem for p in PRESET_DIR.glob("*.toml")} == {
        "paper", "paper-kf6", "paper-kf3", "reference-kf6", "reference-kf3", "ours-kf6",
        "ours-kf3", "ours2-kf6", "ours2-kf3", "student-regress-kf6", "student2-kf3", "student2-kf6"}
    # paper-kf6: the paper's recipe at ours-kf6's sizes and budget, nothing else.
    paper, ours, ref = (load_config(n).to_dict() for n in ("paper-kf6", "ours-kf6", "paper"))
    for k in ("arch", "obs_stride", "epochs", "threads", "device", "batch_size"):
        assert paper[k] == ours[k], k
    for k in ("training_guidance", "extrapolator", "alpha_cql", "lambda_bc", "lr_encoder", "gamma"):
        assert paper[k] == ref[k], k
    # paper-kf3 likewise at ours-kf3's, on the kf3 setting (its constants come with it).
    paper3, ours3 = (load_config(n).to_dict() for n in ("paper-kf3", "ours-kf3"))
    for k in ("arch", "obs_stride", "epochs", "threads", "device", "batch_size", "setting",
              "delta_max", "temporal_dropout"):
        assert paper3[k] == ours3[k], k
    for k in ("training_guidance", "extrapolator", "alpha_cql", "lambda_bc", "lr_encoder", "gamma"):
        assert paper3[k] == ref[k], k
    # The bundled kf6 student: the distillation preset's sizes and mode, ours2's guidance,
    # the regression objective without rollout states.
    st, dist = load_config("student-regress-kf6"), load_distill_config("student-kf6").student_config()
    assert st.arch == dist.arch and (st.guidance_mode, st.obs_stride) == (dist.guidance_mode, dist.obs_stride)
    assert (st.objective, st.rollout_share, st.training_guidance) == ("regress", 0.0, "matched:kinematic")
    # The bundled kf3 student: the kf3 distillation preset's sizes and mode (with ours2's
    # coordinate frequencies), trained by ours2-kf3's recipe.
    st3, dist3 = load_config("student2-kf3"), load_distill_config("student-kf3").student_config()
    ours2 = load_config("ours2-kf3")
    assert (st3.guidance_mode, st3.obs_stride) == (dist3.guidance_mode, dist3.obs_stride)
    a3, d3 = st3.architecture(), dist3.architecture()
    assert (a3.cnn_channels, a3.d_model, a3.n_layers) == (d3.cnn_channels, d3.d_model, d3.n_layers)
    assert a3.coord_freqs == ours2.architecture().coord_freqs == 8
    # ... with the horizon in the state (kf3 validation 52.41 -> 50.92), which the teacher
    # recipe does not use.
    assert a3.step_inputs == 3 and ours2.architecture().step_inputs == 1
    for k in ("objective", "rollout_share", "training_guidance", "step_loss", "ema_decay", "setting"):
        assert getattr(st3, k) == getattr(ours2, k), k
    # The bundled kf6 student likewise: kf6 distillation sizes, ours2-kf6's recipe.
    st6, ours6 = load_config("student2-kf6"), load_config("ours2-kf6")
    a6, d6 = st6.architecture(), dist.architecture()
    assert (st6.guidance_mode, st6.obs_stride) == (dist.guidance_mode, dist.obs_stride)
    assert (a6.cnn_channels, a6.d_model, a6.n_layers, a6.coord_freqs) == (d6.cnn_channels, d6.d_model, d6.n_layers, 8)
    for k in ("objective", "rollout_share", "training_guidance", "step_loss", "ema_decay", "setting"):
        assert getattr(st6, k) == getattr(ours6, k), k


# ----------------------------------------------------------------------------- data


def test_shard_reader(splits, tiny_tensors, tiny_tensors_dense, tmp_path):
    cfg, train_set, _ = splits
    d = train_set.data
    assert len(d) == 2 and d.setting == "kf6" and d.obs_stride == 2
    dense = SplitData(tiny_tensors_dense / "kf6-window" / "train")
    for i, t in enumerate(d.trajectories):
        assert isinstance(d.obs(i, "obs_crops"), np.memmap)  # mapped, not read
        assert d.obs(i, "obs_crops").shape == (t.n_obs, 4, 128, 128)
        # Frames 0, 2, 4, ... and always the last observed frame, with their frame index.
        n_full = dense.trajectories[i].n_obs
        want = sorted(set(range(0, n_full, 2)) | {n_full - 1})
        np.testing.assert_array_equal(d.frame_index(i), want)
        np.testing.assert_array_equal(dense.frame_index(i), np.arange(n_full))
        np.testing.assert_array_equal(d.obs(i, "obs_coords"), dense.obs(i, "obs_coords")[want])
        np.testing.assert_array_equal(d.obs(i, "obs_crops")[1], dense.obs(i, "obs_crops")[2])
        # Guidance tensors: quadratic is the default test guidance; hold repeats the last point.
        np.testing.assert_array_equal(d.guidance(i, "quadratic"), d.pred(i, "test_guidance"))
        np.testing.assert_array_equal(d.guidance(i, "hold"),
                                      np.repeat(d.obs(i, "obs_coords")[-1:], t.n_pred, axis=0))
        assert d.pred(i, "done")[-1] == 1 and d.pred(i, "done")[:-1].sum() == 0
    assert all(d.has_guidance(e) for e in ("hold", "constant-velocity", "quadratic", "circle"))
    with pytest.raises(ShardError, match="guidance_kinematic"):
        d.guidance(0, "kinematic")
    # Broken files are errors naming the file.
    src = tiny_tensors / "kf6-window" / "train"
    broken = tmp_path / "train"
    shutil.copytree(src, broken)
    shard = broken / "shard-00000.safetensors"
    shard.write_bytes(shard.read_bytes()[:5000])
    with pytest.raises(ShardError, match="shard-00000"):
        SplitData(broken)
    shard.write_bytes(b"\xff" * 16)
    with pytest.raises(ShardError, match="header"):
        map_safetensors(shard)
    with pytest.raises(ShardError, match="index.json"):
        SplitData(tmp_path / "nowhere")


def test_buckets_cover_every_trajectory_once():
    lengths = np.array([5, 3, 9, 9, 1, 7, 2, 8, 4, 6, 10, 11, 3, 3, 12, 40, 2, 5, 7, 1, 30, 9, 9])
    rng = np.random.default_rng(0)
    batches = buckets_batches(lengths, 10, 3, rng)
    flat = np.concatenate(batches)
    assert sorted(flat.tolist()) == list(range(len(lengths)))
    assert all(1 <= len(b) <= 3 for b in batches)
    order = np.argsort(lengths, kind="stable")
    size = len(lengths) // 10
    bucket_of = {int(j): k // size for k, j in enumerate(order)}
    assert all(len({bucket_of[int(j)] for j in b}) == 1 for b in batches)  # one bucket each
    # The incomplete last batch of a bucket is kept: 11 buckets of 2 (+1 of 1) at size 3.
    assert len(batches) == 12
    again = buckets_batches(lengths, 10, 3, np.random.default_rng(0))
    assert all(np.array_equal(a, b) for a, b in zip(batches, again))


def test_batch_and_augmentations(splits):
    cfg, train_set, _ = splits
    d = train_set.data
    rows = np.array([0, 1])
    plain = make_batch(train_set, rows, cfg, None, 0.0, "hold")
    n = [t.n_obs for t in d.trajectories]
    assert plain.frames.shape[0] == sum(n) and plain.mask.sum() == sum(n)
    assert plain.pos.shape[0] == sum(t.n_pred for t in d.trajectories)
    # Transition k = 0 starts at the last observed point, k >= 1 at GT frame s+k.
    p0 = np.asarray(d.obs(0, "obs_coords")[-1])
    np.testing.assert_array_equal(plain.pos[0].numpy(), p0)
    np.testing.assert_array_equal(plain.goal[0].numpy(), p0)  # hold guidance
    assert torch.equal(plain.frame_index[0, : n[0]], torch.from_numpy(d.frame_index(0)))
    np.testing.assert_array_equal(plain.pos[1:d.trajectories[0].n_pred].numpy(),
                                  np.asarray(d.pred(0, "pred_coords"))[:-1])
    assert torch.equal(plain.ratio[:3, 0], torch.tensor([0.0, 1.0, 2.0]) / d.trajectories[0].n_pred)
    # Augmented: every sample drops one interior frame (p = 1), positions keep their rows.
    aug_cfg = dataclasses.replace(cfg, temporal_dropout=1.0, guidance_noise_fraction=1.0)
    aug = make_batch(train_set, rows, aug_cfg, np.random.default_rng(1), 0.0, "hold")
    assert aug.mask.sum() == sum(n) - 2
    for b in range(2):  # one interior frame gone; the others keep their frame index
        fi, full = aug.frame_index[b, : n[b] - 1].numpy(), d.frame_index(b)
        assert any(np.array_equal(fi, np.delete(full, j)) for j in range(1, n[b] - 1))
    np.testing.assert_array_equal(aug.pos[0].numpy(), p0)  # start point: not jittered
    jitter = (aug.coords[0, 0] - plain.coords[0, 0]).abs().max()
    assert 0 < jitter < 0.02
    guid = plain.goal.numpy()
    assert 0 < np.abs(aug.goal.numpy() - guid).max() < 0.2 and aug.goal.min() >= 0 and aug.goal.max() <= 1
    rgb_shift = aug.frames[0, :3] - plain.frames[0, :3]
    assert rgb_shift.abs().max() <= 0.1 + 1e-6 and torch.equal(aug.frames[0, 3], plain.frames[0, 3])
    # Oracle guidance is the target point itself.
    oracle = make_batch(train_set, rows, cfg, None, 1.0, "oracle")
    np.testing.assert_array_equal(oracle.goal[: d.trajectories[0].n_pred].numpy(),
                                  np.asarray(d.pred(0, "pred_coords")))


# ----------------------------------------------------------------------------- learning


def test_packed_encoder_equals_the_exported_forward(splits):
    """encode() (CNN on packed valid frames) = ObservationEncoder.forward on padded input."""
    cfg, train_set, _ = splits
    learner = Learner(cfg, torch.device("cpu"))
    model = learner.model.eval()
    batch = make_batch(train_set, np.array([0, 1]), cfg, None, 0.0, "hold")
    b, t = batch.mask.shape
    images = torch.zeros(b * t, 4, 128, 128)
    images[batch.pack_index] = batch.frames
    with torch.no_grad():
        z_pack = encode(model, batch)
        z_pad = model.encoder(images.reshape(b, t, 4, 128, 128), batch.coords, batch.mask,
                              batch.frame_index)
    torch.testing.assert_close(z_pack, z_pad, rtol=1e-5, atol=1e-6)


def test_critic_target_by_hand(splits):
    """y_k = R_k + γ^J (1 - done) Σ_a π(a|s')[min Q'(s',a) - α log π(a|s')], per transition."""
    cfg, train_set, _ = splits
    learner = Learner(cfg, torch.device("cpu"))
    batch = make_batch(train_set, np.array([0, 1]), cfg, None, 0.0, "hold")
    m = learner.model.eval()
    with torch.no_grad():
        s = m.policy.state(encode(m, batch)[batch.row], batch.pos, batch.goal, batch.ratio)
        y = learner.critic_target(s, batch).double()
    rewards = np.concatenate([np.asarray(train_set.data.pred(i, "reward")) for i in range(2)])
    starts = np.cumsum([0] + [t.n_pred for t in train_set.data.trajectories])
    g, a = cfg.gamma, cfg.alpha
    for k in range(len(y)):
        end = starts[np.searchsorted(starts, k, side="right")]
        steps = min(3, end - k)
        want = sum(g ** j * float(rewards[k + j]) for j in range(steps))
        if k + 3 < end:
            with torch.no_grad():
                sn = s[k + 3: k + 4]
                pi = torch.softmax(m.policy.dir_head(sn), -1).double()[0]
                q = torch.minimum(learner.target1(sn), learner.target2(sn)).double()[0]
            want += g ** 3 * float((pi * (q - a * torch.log(pi))).sum())
        assert abs(float(y[k]) - want) < 1e-5, k


def test_a_few_steps_lower_the_losses(splits):
    cfg, train_set, _ = splits
    # Higher rates so that 12 steps show; a policy subset smaller than the batch's 84
    # transitions exercises the subset path.
    cfg = dataclasses.replace(cfg, lr_encoder=1e-3, lr_actor=3e-3, lr_critic=3e-3, lr_magnitude=3e-3,
                              policy_subset=32)
    learner = Learner(cfg, torch.device("cpu"))
    batch = make_batch(train_set, np.array([0, 1]), cfg, None, 0.0, "hold")

    @torch.no_grad()
    def losses():
        m = learner.model.eval()
        s = m.policy.state(encode(m, batch)[batch.row], batch.pos, batch.goal, batch.ratio)
        logits, mag = m.policy.heads(s)
        y = learner.critic_target(s, batch)
        td = sum(cql.critic_loss(c(s), batch.action, y, 0.0)[1] for c in (m.critic1, m.critic2))
        return (float(torch.nn.functional.cross_entropy(logits, batch.action)),
                float(torch.nn.functional.mse_loss(mag, batch.mag)), float(td))

    before = losses()
    rng = np.random.default_rng(0)
    for _ in range(12):
        out = learner.step(batch, rng)
        assert all(math.isfinite(v) for v in out.values())
    after = losses()
    assert after[0] < before[0] and after[1] < before[1] and after[2] < before[2], (before, after)


def test_regress_objective_minimises_the_rollout_error(splits):
    """`bc-regress`: the loss is the squared error of the test-time rollout (checked against
    rollout_ragged on the same inputs), and a few steps on one batch lower it."""
    cfg, train_set, _ = splits
    cfg = dataclasses.replace(load_config("ours-kf6", ["bc-regress"], TINY), lr_encoder=1e-3,
                              lr_actor=3e-3, lr_magnitude=3e-3, dropout=0.0)
    learner = Learner(cfg, torch.device("cpu"))
    batch = make_batch(train_set, np.array([0, 1]), cfg, None, 0.0, "hold")
    n_pred = torch.bincount(batch.row)

    @torch.no_grad()
    def rollout_error(train_mode=False):
        # Training mode (batch statistics) on a copy, so running statistics do not move.
        m = copy.deepcopy(learner.model).train() if train_mode else learner.model.eval()
        g = torch.zeros(2, int(n_pred.max()), 2)
        gt = torch.zeros_like(g)
        k = torch.cat([torch.arange(int(n)) for n in n_pred])
        g[batch.row, k], gt[batch.row, k] = batch.goal, batch.target
        p0 = torch.stack([batch.pos[batch.row == b][0] for b in range(2)])
        pos = rollout_ragged(m.policy, encode(m, batch), p0, g, n_pred)
        live = k.new_zeros(g.shape[:2], dtype=torch.bool)
        live[batch.row, k] = True
        return float(((pos - gt) ** 2).sum(-1)[live].sum() / batch.row.shape[0])

    expected = rollout_error(train_mode=True)  # dropout 0: what the first step measures
    before = rollout_error()
    first = learner.step(batch, np.random.default_rng(0))["regress_loss"]
    assert math.isclose(first, expected, rel_tol=1e-4), (first, expected)
    critic = [p.clone() for p in learner.model.critic1.parameters()]
    for _ in range(15):
        out = learner.step(batch, np.random.default_rng(0))
        assert set(out) == {"regress_loss"} and math.isfinite(out["regress_loss"])
    assert rollout_error() < 0.8 * before
    assert all(torch.equal(a, b) for a, b in zip(critic, learner.model.critic1.parameters()))


def test_rollout_ragged_matches_reference():
    torch.manual_seed(0)
    from sutureformer_train.golden import golden_model

    policy = golden_model("student").policy
    z = torch.randn(3, 16)
    p0 = torch.rand(3, 2)
    g = torch.rand(3, 5, 2)
    want, _, _ = rollout(policy, z, p0, g, 5)
    got = rollout_ragged(policy, z, p0, g, torch.tensor([5, 5, 5]))
    torch.testing.assert_close(got, want, rtol=0, atol=0)
    short = rollout_ragged(policy, z, p0, g, torch.tensor([5, 3, 5]))
    w3, _, _ = rollout(policy, z[1:2], p0[1:2], g[1:2, :3], 3)
    torch.testing.assert_close(short[1, :3], w3[0], rtol=0, atol=0)
    assert torch.equal(short[1, 3], short[1, 2]) and ACTION_VECTORS.shape == (9, 2)


# ----------------------------------------------------------------------------- runs


def _checkpoint(run):
    return torch.load(run / "checkpoint.pt", weights_only=False)


@pytest.mark.parametrize("ema", [0.0, 0.9], ids=["plain", "ema"])
def test_resume_equals_an_uninterrupted_run(tiny_tensors, tmp_path, ema):
    """Bit-identical resume; with `ema_decay` the EMA state (in checkpoint.pt) too, and the
    best model is the EMA model (ours v2's pixel step loss and augmentations on the
    ours-kf6 recipe: ours2 itself needs kinematic shards)."""
    v2 = {"ema_decay": ema, "step_loss": "pixel", "guidance_noise_fraction": 0.0,
          "coord_jitter": 0.0004} if ema else {}
    cfg = tiny_config(**v2)
    quiet = lambda *_: None  # noqa: E731
    full = train(cfg, tiny_tensors, tmp_path / "full", log=quiet, export=False)
    assert full["epochs_run"] == 2
    part = tmp_path / "part"
    assert train(cfg, tiny_tensors, part, stop_after=1, log=quiet, export=False) == {"stopped_after": 1}
    with pytest.raises(Exception, match="already holds a run"):
        train(cfg, tiny_tensors, part, log=quiet, export=False)
    train(None, tiny_tensors, part, resume=True, log=quiet, export=False)
    a, b = _checkpoint(tmp_path / "full"), _checkpoint(part)
    assert a["epoch"] == b["epoch"] == 2
    for key in ("model", "target1", "target2"):
        for name, v in a["learner"][key].items():
            assert torch.equal(v, b["learner"][key][name]), (key, name)
    for g in a["learner"]["opt"]:
        sa, sb = a["learner"]["opt"][g]["state"], b["learner"]["opt"][g]["state"]
        assert all(torch.equal(sa[i]["exp_avg_sq"], sb[i]["exp_avg_sq"]) for i in sa)
    if ema:
        ea, eb = a["learner"]["ema"], b["learner"]["ema"]
        assert ea["updates"] == eb["updates"] == sum(r["steps"] for r in a["log"])
        for name, v in ea["model"].items():
            assert torch.equal(v, eb["model"][name]), name
        assert not torch.equal(ea["model"]["policy.dir_head.l0.weight"],
                               a["learner"]["model"]["policy.dir_head.l0.weight"])
        if a["best"]["epoch"] == 2:  # the best model is the EMA model of its epoch
            assert all(torch.equal(v, ea["model"][k]) for k, v in a["best"]["model"].items())
    else:
        assert "ema" not in a["learner"]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert strip(a["log"]) == strip(b["log"])
    assert a["best"]["epoch"] == b["best"]["epoch"] and a["best"]["ade"] == b["best"]["ade"]
    rows = (tmp_path / "full" / "log.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,steps,seconds,lr_encoder") and len(rows) == 3
    assert "val_ade" in rows[0] and "cql_penalty" in rows[0] and "step_loss" in rows[0]
    # A different configuration cannot resume this run.
    with pytest.raises(Exception, match="configured differently"):
        train(tiny_config(seed=1, **v2), tiny_tensors, part, resume=True, log=quiet, export=False)


def _same_state(a, b, where="checkpoint"):
    """Every tensor, number and string of two (nested) checkpoint states equal, bit for
    bit; `seconds` (wall time) is the one field allowed to differ."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (where, sorted(set(a) ^ set(b)))
        for k in a:
            if k != "seconds":
                _same_state(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same_state(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, (where, a, b)


def test_a_run_killed_mid_epoch_resumes_to_the_same_bytes(tiny_tensors, tmp_path):
    """`train.py` killed (SIGKILL) in the middle of an epoch, between two periodic
    checkpoints, then `--resume`d: the final checkpoint — weights, target critics, the
    whole optimiser state, the EMA state, the best model and the log — equals an
    uninterrupted run's, bit for bit, and so does the bundle's weights file."""
    import signal
    import subprocess
    import sys
    import time

    preset = tmp_path / "tiny.toml"
    arch = ", ".join(f"{k} = {json.dumps(v)}" for k, v in TINY_ARCH.items())
    preset.write_text(
        'extends = "ours-kf6"\n'
        f"arch = {{ {arch} }}\n"
        "obs_stride = 2\nthreads = 1\nbatch_size = 1\nepochs = 5\ncheckpoint_every = 3\n"
        'ema_decay = 0.9\nstep_loss = "pixel"\nguidance_noise_fraction = 0.0\ncoord_jitter = 0.0004\n')
    script = Path(__file__).resolve().parents[1] / "train.py"

    def cmd(out, *extra):
        return [sys.executable, str(script), "--preset", str(preset), "--data", str(tiny_tensors),
                "--out", str(out), *extra]

    full = tmp_path / "full"
    subprocess.run(cmd(full), check=True, capture_output=True)
    part = tmp_path / "part"
    proc = subprocess.Popen(cmd(part), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log_csv = part / "log.csv"
    deadline = time.monotonic() + 600
    # Epoch 4 is logged (the last checkpoint is epoch 3's): kill during epoch 5.
    while not (log_csv.is_file() and len(log_csv.read_text().splitlines()) >= 1 + 4):
        assert proc.poll() is None, "the run ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    ck = _checkpoint(part)
    assert ck["epoch"] == 3, "killed between checkpoints: the resume point is epoch 3's"
    assert not (part / "summary.json").exists() and not (part / "bundle").exists()
    subprocess.run(cmd(part, "--resume"), check=True, capture_output=True)
    a, b = _checkpoint(full), _checkpoint(part)
    assert a["epoch"] == b["epoch"] == 5
    _same_state(a["learner"], b["learner"], "learner")
    assert "ema" in a["learner"] and a["learner"]["ema"]["updates"] > 0
    _same_state(a["best"], b["best"], "best")
    _same_state(a["log"], b["log"], "log")
    summary = lambda run: {k: v for k, v in json.loads((run / "summary.json").read_text()).items()  # noqa: E731
                           if k != "bundle"}
    assert summary(full) == summary(part)
    assert (full / "bundle" / "weights.safetensors").read_bytes() == \
        (part / "bundle" / "weights.safetensors").read_bytes()


def test_no_vision_bundle_records_its_config(tiny_tensors, tmp_path):
    """One exported run: model.json's training record is the resolved configuration, the
    manifest carries the observation stride, and the no-vision bundle's first convolution
    ignores RGB."""
    cfg = tiny_config(["no-vision"], epochs=1)
    train(cfg, tiny_tensors, tmp_path / "run", log=lambda *_: None)
    man = verify_manifest(tmp_path / "run" / "bundle")
    rec = man["training"]
    assert rec["config"] == json.loads(json.dumps(cfg.to_dict()))
    assert rec["preset"] == "ours-kf6+no-vision" and rec["vision"] is False
    assert rec["training_guidance"] == "matched:hold" and rec["best_epoch"] == 1
    assert rec["data"]["train"]["trajectories"] == 2 and math.isfinite(rec["validation"]["ade"])
    assert man["extrapolator"] == "hold" and man["setting"] == "kf6" and man["delta_max"] == 0.05
    assert man["obs_stride"] == 2 and man["guidance_mode"] == "window"
    w = load_file(str(tmp_path / "run" / "bundle" / "weights.safetensors"))["cnn.0.weight"]
    assert np.abs(w[:, :3]).max() == 0 and np.abs(w[:, 3]).max() > 0


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"


def test_ddp_two_processes_equal_one(tiny_tensors, tmp_path):
    """torchrun --nproc_per_node=2 (gloo, CPU) equals the one-process run with the same
    global batch: each process takes one of the batch's two trajectories; BatchNorm
    statistics, loss means and gradients are global. Dropout 0: masks are per process."""
    import subprocess
    import sys
    from pathlib import Path

    over = {**TINY, "batch_size": 2, "buckets": 1, "dropout": 0.0}
    one = train(load_config("ours-kf6", [], over), tiny_tensors, tmp_path / "one",
                log=lambda *_: None, export=False)
    script = Path(__file__).resolve().parents[1] / "train.py"
    sets = [a for k, v in over.items() for a in ("--set", f"{k}={_toml(v)}")]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           str(script), "--preset", "ours-kf6", *sets, "--data", str(tiny_tensors),
           "--out", str(tmp_path / "two"), "--no-export"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-4000:]
    assert json.loads((tmp_path / "two" / "config.json").read_text()) == \
        json.loads((tmp_path / "one" / "config.json").read_text())
    a, b = _checkpoint(tmp_path / "one"), _checkpoint(tmp_path / "two")
    assert a["epoch"] == b["epoch"] == 2 and [r["steps"] for r in b["log"]] == [1, 1]
    for key in ("model", "target1", "target2"):
        for name, v in a["learner"][key].items():
            w = b["learner"][key][name]
            if v.dtype.is_floating_point:
                torch.testing.assert_close(w, v, rtol=1e-4, atol=1e-5, msg=f"{key}.{name}")
            else:
                assert torch.equal(v, w), name
    for ra, rb in zip(a["log"], b["log"]):
        for k in ("critic_loss", "bc_loss", "mag_loss", "policy_loss", "val_ade", "val_fd"):
            assert abs(ra[k] - rb[k]) <= 1e-5 * max(1.0, abs(ra[k])), (k, ra[k], rb[k])
    assert one["best_val_ade"] == pytest.approx(b["best"]["ade"], rel=1e-5)
