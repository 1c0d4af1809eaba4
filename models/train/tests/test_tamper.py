"""Tamper refusal in the Python loader (issue 19, item 3): a bundle with one flipped
byte in any file its manifest lists is refused by ``verify_manifest`` (which the
distillation teacher loader uses too), with an error naming the file."""

import json
import shutil
from pathlib import Path

import pytest

from sutureformer_train.bundle import verify_manifest
from sutureformer_train.distill import DistillError, load_teacher

GOLDEN = Path(__file__).resolve().parents[3] / "tests" / "golden"
BUNDLES = [d for d in ("student-causal", "student-causal-kinematic") if (GOLDEN / d / "model.json").is_file()]
CASES = [(b, f) for b in BUNDLES for f in json.loads((GOLDEN / b / "model.json").read_text())["files"]]


@pytest.mark.parametrize("bundle,file", CASES, ids=[f"{b}/{f}" for b, f in CASES])
def test_one_flipped_byte_is_refused_naming_the_file(bundle, file, tmp_path):
    d = tmp_path / bundle
    shutil.copytree(GOLDEN / bundle, d)
    verify_manifest(d)  # intact: accepted
    data = bytearray((d / file).read_bytes())
    data[len(data) // 2] ^= 0x01
    (d / file).write_bytes(bytes(data))
    with pytest.raises(ValueError, match=f"{file}: SHA-256 mismatch"):
        verify_manifest(d)
    with pytest.raises(DistillError, match=file):
        load_teacher(d)


def test_the_cases_cover_both_manifest_versions():
    assert BUNDLES == ["student-causal", "student-causal-kinematic"]
    assert sum(b == "student-causal-kinematic" and f == "kinematic.safetensors" for b, f in CASES) == 1
