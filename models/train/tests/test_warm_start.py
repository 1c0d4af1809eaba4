"""Warm start (warm_start.py, the `init_bundle` preset value): a run that starts from a
bundle computes that bundle's function before its first step, in eval mode exactly and in
training mode on frames with the measured statistics; the record names the bundle."""

import copy
import dataclasses
import json

import pytest
import torch

from sutureformer_train.batches import open_split, prepare_split
from sutureformer_train.model import SutureFormer, fold_batchnorm
from sutureformer_train.trainer import Learner, TrainError, train, warm_start_frames
from sutureformer_train.validation import validate
from sutureformer_train.warm_start import WarmStartError, load_folded, warm_start

from test_train import tiny_config

QUIET = lambda *_: None  # noqa: E731


def folded_source(arch, seed=1):
    """A folded model whose BatchNorms are far from their initial values."""
    torch.manual_seed(seed)
    src = SutureFormer(arch, 0.05, dropout=0.0)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for conv in src.encoder.cnn:
            c = conv.bn.num_features
            conv.bn.running_mean.copy_(torch.randn(c, generator=g) * 0.3)
            conv.bn.running_var.copy_(torch.rand(c, generator=g) * 1.5 + 0.5)
            conv.bn.weight.copy_(torch.rand(c, generator=g) + 0.5)
            conv.bn.bias.copy_(torch.randn(c, generator=g) * 0.2)
    return fold_batchnorm(src).eval()


def inputs(b=2, t=3, seed=4):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(b, t, 4, 128, 128, generator=g), torch.rand(b, t, 2, generator=g),
            torch.ones(b, t))


def test_warm_started_model_computes_the_bundles_function():
    arch = tiny_config().architecture()
    folded = folded_source(arch)
    torch.manual_seed(2)
    run = SutureFormer(arch, 0.05, dropout=0.0)
    critic_before = copy.deepcopy(run.critic1.state_dict())
    frames = torch.rand(12, 4, 128, 128, generator=torch.Generator().manual_seed(3))
    warm_start(run, folded, frames)
    images, coords, mask = inputs()
    with torch.no_grad():
        run.eval()
        assert torch.allclose(run.encoder(images, coords, mask), folded.encoder(images, coords, mask),
                              atol=1e-5, rtol=1e-5)
        # training mode: BatchNorm normalises by the batch's own statistics, which on the
        # statistics frames are the ones the warm start measured
        run.train()
        gap = lambda f: float((run.encoder.frame_features(f) - folded.encoder.frame_features(f)).abs().max())  # noqa: E731
        assert gap(frames) < 1e-6
        # ... and on frames of other statistics it does not (measured: 3e-8 against 4e-4;
        # a random CNN's pooled features hardly depend on uniform noise)
        other = frames[:2].clone()
        other[:, 0] = 0.0
        other[:, 1] *= 3.0
        assert gap(other) > 1e-4
    for k, v in folded.policy.state_dict().items():
        assert torch.equal(run.policy.state_dict()[k], v), k
    for k, v in critic_before.items():  # critics are not in a bundle: they stay fresh
        assert torch.equal(run.critic1.state_dict()[k], v), k


def test_warm_start_rejects_another_architecture_and_too_few_frames():
    arch = tiny_config().architecture()
    folded = folded_source(arch)
    wider = dataclasses.replace(arch, d_ff=arch.d_ff * 2)
    with pytest.raises(WarmStartError, match="d_ff"):
        warm_start(SutureFormer(wider, 0.05), folded, torch.rand(4, 4, 128, 128))
    with pytest.raises(WarmStartError, match=">= 2 frames"):
        warm_start(SutureFormer(arch, 0.05), folded, torch.rand(1, 4, 128, 128))


@pytest.fixture(scope="module")
def source_bundle(tiny_tensors, tmp_path_factory):
    out = tmp_path_factory.mktemp("warm") / "source"
    train(tiny_config(epochs=1), tiny_tensors, out, log=QUIET)
    return out / "bundle"


def test_learner_warm_start_scores_the_bundles_validation(tiny_tensors, source_bundle):
    cfg = tiny_config(init_bundle=str(source_bundle))
    train_set = prepare_split(open_split(tiny_tensors, cfg, "train"), cfg)
    val_set = prepare_split(open_split(tiny_tensors, cfg, "val"), cfg)
    folded, info = load_folded(source_bundle)
    learner = Learner(cfg, torch.device("cpu"))
    fresh = validate(learner.eval_model(), val_set, cfg, torch.device("cpu"))["ade"]
    learner.warm_start(folded, warm_start_frames(train_set, cfg, cfg.extrapolator))
    got = validate(learner.eval_model(), val_set, cfg, torch.device("cpu"))["ade"]
    want = validate(folded, val_set, cfg, torch.device("cpu"))["ade"]
    assert got == pytest.approx(want, abs=1e-3) and abs(fresh - want) > 1e-2
    man = json.loads((source_bundle / "model.json").read_text())
    assert info["weights_sha256"] == man["files"]["weights.safetensors"]["sha256"]


def test_warm_started_run_records_its_bundle_and_refuses_a_bad_one(tiny_tensors, source_bundle, tmp_path):
    lines = []
    train(tiny_config(epochs=1, init_bundle=str(source_bundle)), tiny_tensors, tmp_path / "run",
          log=lines.append)
    assert any(line.startswith("warm start from") for line in lines)
    record = json.loads((tmp_path / "run" / "bundle" / "model.json").read_text())["training"]
    src = json.loads((source_bundle / "model.json").read_text())
    assert record["init"]["weights_sha256"] == src["files"]["weights.safetensors"]["sha256"]
    assert record["config"]["init_bundle"] == str(source_bundle)
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in source_bundle.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    w = bytearray((bad / "weights.safetensors").read_bytes())
    w[-1] ^= 1
    (bad / "weights.safetensors").write_bytes(bytes(w))
    with pytest.raises(TrainError, match="init bundle"):
        train(tiny_config(epochs=1, init_bundle=str(bad)), tiny_tensors, tmp_path / "run2", log=QUIET)
