"""`select`: which epoch a run exports, and the refusal to choose an epoch on validation
trajectories the run also trains on (the final retraining on train + val patients)."""
import json
import subprocess
from pathlib import Path

import pytest
from safetensors.numpy import load_file

from conftest import sutureformer_binary
from sutureformer_train.bundle import verify_manifest
from sutureformer_train.trainconfig import ConfigError, load_config
from sutureformer_train.trainer import TrainError, train
from test_train import TINY


def tiny(**kw):
    return load_config("ours-kf6", [], {**TINY, **kw})


@pytest.fixture(scope="module")
def val_in_train_tensors(tiny_dataset, tmp_path_factory) -> Path:
    """Shards of the tiny dataset prepared with the val patient in train as well
    (`prepare --splits`): train = 2 patients (4 trajectories), val = 1 of them (2)."""
    split = json.loads((tiny_dataset / "dataset.json").read_text())["split"]
    both = {**split, "train": split["train"] + split["val"]}
    root = tmp_path_factory.mktemp("val-in-train")
    (root / "split.json").write_text(json.dumps(both))
    out = root / "tensors"
    r = subprocess.run([str(sutureformer_binary()), "prepare", "--data", str(tiny_dataset),
                        "--splits", str(root / "split.json"), "--setting", "kf6", "--out", str(out),
                        "--split", "train,val", "--obs-stride", "2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out


def test_select_takes_best_or_last_only():
    assert tiny().select == "best" and tiny(select="last").select == "last"
    with pytest.raises(ConfigError, match="select"):
        tiny(select="first")


def test_last_exports_the_final_epoch(tiny_tensors, tmp_path):
    """`last` with validation every epoch exports the same bytes as `best` validating only
    after the final epoch (so that the final epoch is the only candidate): validation
    draws nothing from the random stream, so the two runs train identically."""
    last = tmp_path / "last"
    only_final = tmp_path / "only-final"
    s = train(tiny(select="last", epochs=3), tiny_tensors, last, log=lambda *_: None)
    train(tiny(epochs=3, validate_every=4), tiny_tensors, only_final, log=lambda *_: None)
    assert s["selected_epoch"] == 3 and s["epochs_run"] == 3
    rows = (last / "log.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[-1].split(",")[rows[0].split(",").index("val_ade")] != ""
    assert (last / "bundle" / "weights.safetensors").read_bytes() == \
        (only_final / "bundle" / "weights.safetensors").read_bytes()
    rec = verify_manifest(last / "bundle")["training"]
    assert rec["select"] == "last" and "val_in_train" not in rec
    assert rec["validation"]["ade"] == pytest.approx(s["selected_val_ade"], abs=0)
    # A run with the default leaves the record as before (no `select` key).
    assert "select" not in verify_manifest(only_final / "bundle")["training"]


def test_validation_in_train_needs_last(val_in_train_tensors, tmp_path):
    with pytest.raises(TrainError, match=r'share 2 trajectories \(first 0.*select = "last"'):
        train(tiny(epochs=1), val_in_train_tensors, tmp_path / "best", log=lambda *_: None)
    s = train(tiny(epochs=1, select="last"), val_in_train_tensors, tmp_path / "last",
              log=lambda *_: None)
    rec = verify_manifest(tmp_path / "last" / "bundle")["training"]
    assert s["selected_epoch"] == 1
    assert rec["val_in_train"] == 2 and rec["data"]["train"]["trajectories"] == 4
    assert set(load_file(str(tmp_path / "last" / "bundle" / "weights.safetensors")))
