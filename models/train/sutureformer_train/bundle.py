"""Model bundle writer (data-format.md §3) and export verification.

A bundle folder holds ``model.json`` (manifest), ``weights.safetensors`` (BatchNorm folded,
names in WEIGHTS.md), ``encoder.onnx`` and ``policy.onnx`` (ONNX contract, opset 18,
dynamo exporter, dynamic B and T). A bundle guided by the learned ``kinematic``
extrapolator also carries its weights, ``kinematic.safetensors`` (a byte copy of the
shards' full-train fit, listed in ``files`` like the others), and its manifest has
``format_version`` :data:`config.KINEMATIC_FORMAT_VERSION` (2); every other bundle keeps 1.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import logging
import warnings
from pathlib import Path

import numpy as np
import torch

from . import st
from .config import CROP_SIZE, FORMAT_VERSION, KINEMATIC_FORMAT_VERSION, Architecture, ModelSpec
from .model import SutureFormer, bundle_state, fold_batchnorm, load_bundle_state
from .shards import KINEMATIC_FILE

OPSET = 18
ENCODER_INPUTS = ["images", "coords", "mask"]
ENCODER_OUTPUTS = ["z_ctx"]
POLICY_INPUTS = ["z_ctx", "pos", "goal", "step_ratio"]
POLICY_OUTPUTS = ["logits", "magnitude"]
ACTION_NAMES = ["up", "NE", "right", "SE", "down", "SW", "left", "NW", "idle"]
BUNDLE_FILES = ["weights.safetensors", "encoder.onnx", "policy.onnx"]
#: Manifest format versions a loader of this package accepts.
FORMAT_VERSIONS = (FORMAT_VERSION, KINEMATIC_FORMAT_VERSION)

#: Upper bound of the dynamic batch dimension given to torch.export.
MAX_BATCH = 4096


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def inference_copy(model: SutureFormer) -> SutureFormer:
    """A deep copy in eval mode with BatchNorm folded: what every runtime computes."""
    m = copy.deepcopy(model).eval()
    return fold_batchnorm(m)


def example_encoder_inputs(b: int = 2, t: int = 3) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    images = torch.rand(b, t, 4, CROP_SIZE, CROP_SIZE, generator=g)
    coords = torch.rand(b, t, 2, generator=g)
    mask = torch.ones(b, t)
    mask[-1, -1] = 0.0
    return images, coords, mask


def example_policy_inputs(d_model: int, b: int = 2, step_inputs: int = 1) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    return (
        torch.randn(b, d_model, generator=g),
        torch.rand(b, 2, generator=g),
        torch.rand(b, 2, generator=g),
        torch.rand(b, step_inputs, generator=g),
    )


@contextlib.contextmanager
def _quiet():
    """Silence the exporter's progress prints and warnings (they are not errors)."""
    logging.disable(logging.WARNING)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        logging.disable(logging.NOTSET)


#: Node metadata the exporter fills with source file paths and line numbers; removed so
#: that a bundle's bytes do not depend on where the checkout lives or on line numbers.
SOURCE_LOCATION_KEYS = ("pkg.torch.onnx.stack_trace",)


def strip_source_locations(model) -> None:
    """Remove SOURCE_LOCATION_KEYS from every node (subgraphs and functions included)."""

    def graph(g) -> None:
        for node in g.node:
            keep = [p for p in node.metadata_props if p.key not in SOURCE_LOCATION_KEYS]
            del node.metadata_props[:]
            node.metadata_props.extend(keep)
            for a in node.attribute:
                if a.HasField("g"):
                    graph(a.g)
                for sub in a.graphs:
                    graph(sub)

    graph(model.graph)
    for f in model.functions:
        graph(f)


def _finish_onnx(path: Path) -> None:
    import onnx

    model = onnx.load(str(path))
    strip_source_locations(model)
    onnx.save(model, str(path))


def export_encoder(model: SutureFormer, path: Path) -> None:
    """encoder.onnx: images [B,T,4,128,128], coords [B,T,2], mask [B,T] → z_ctx [B,D]."""
    enc = model.encoder
    bdim = torch.export.Dim("B", min=1, max=MAX_BATCH)
    tdim = torch.export.Dim("T", min=1, max=model.arch.max_len)
    dyn = {"images": {0: bdim, 1: tdim}, "coords": {0: bdim, 1: tdim}, "mask": {0: bdim, 1: tdim}}
    with _quiet():
        torch.onnx.export(
            enc, example_encoder_inputs(), str(path), dynamo=True, opset_version=OPSET,
            input_names=ENCODER_INPUTS, output_names=ENCODER_OUTPUTS,
            dynamic_shapes=dyn, external_data=False, verbose=False,
        )
    _finish_onnx(path)


def export_policy(model: SutureFormer, path: Path) -> None:
    """policy.onnx: z_ctx [B,D], pos [B,2], goal [B,2], step_ratio [B,S] → logits, magnitude
    (S = arch.step_inputs: 1 in the method's contract, 3 with the horizon in the state)."""
    bdim = torch.export.Dim("B", min=1, max=MAX_BATCH)
    dyn = {"z_ctx": {0: bdim}, "pos": {0: bdim}, "goal": {0: bdim}, "step_ratio": {0: bdim}}
    example = example_policy_inputs(model.arch.d_model, step_inputs=model.arch.step_inputs)
    with _quiet():
        torch.onnx.export(
            model.policy, example, str(path), dynamo=True,
            opset_version=OPSET, input_names=POLICY_INPUTS, output_names=POLICY_OUTPUTS,
            dynamic_shapes=dyn, external_data=False, verbose=False,
        )
    _finish_onnx(path)


def write_weights(model: SutureFormer, path: Path, spec: ModelSpec | None = None) -> None:
    """weights.safetensors: folded f32 tensors; __metadata__ repeats the architecture and,
    given the spec, the guidance mode and observation stride the runtime must use."""
    tensors = bundle_state(model)
    meta = {
        "format": "sutureformer",
        "format_version": str(FORMAT_VERSION),
        "architecture": model.arch.to_json(),
    }
    if spec is not None:
        meta["guidance_mode"] = spec.guidance_mode
        meta["obs_stride"] = str(spec.obs_stride)
    st.write(path, tensors, meta)


def format_version(spec: ModelSpec) -> int:
    """2 for a bundle guided by `kinematic` (it carries the predictor's weights), else 1."""
    return KINEMATIC_FORMAT_VERSION if spec.extrapolator == "kinematic" else FORMAT_VERSION


def kinematic_source(folders) -> Path:
    """The one ``kinematic.safetensors`` of ``folders`` (the train and val split folders,
    and any other holder such as a teacher bundle): every folder must have it and every
    copy must be byte-identical (one fit guides training, validation and deployment)."""
    folders = [Path(f) for f in folders]
    if not folders:
        raise ValueError("a kinematic-guided bundle needs the split folders holding "
                         f"{KINEMATIC_FILE} (none given)")
    missing = [str(f / KINEMATIC_FILE) for f in folders if not (f / KINEMATIC_FILE).is_file()]
    if missing:
        raise ValueError(f"kinematic guidance: {', '.join(missing)} missing (sutureformer "
                         "prepare --kinematic copies the weights beside the shards)")
    first = folders[0] / KINEMATIC_FILE
    data = first.read_bytes()
    for f in folders[1:]:
        if (f / KINEMATIC_FILE).read_bytes() != data:
            raise ValueError(f"kinematic guidance: {f / KINEMATIC_FILE} differs from {first}; "
                             "the splits were prepared with different kinematic weights")
    return first


def manifest(spec: ModelSpec, name: str, training: dict, evaluation: dict, files: dict) -> dict:
    return {
        "format_version": format_version(spec),
        "name": name,
        "architecture": spec.arch.to_dict(),
        "crop_size": spec.crop_size,
        "guidance_mode": spec.guidance_mode,
        "obs_stride": spec.obs_stride,
        "delta_max": spec.delta_max,
        "setting": spec.setting,
        "extrapolator": spec.extrapolator,
        "actions": ACTION_NAMES,
        "onnx": {
            "opset": OPSET,
            "encoder": {"file": "encoder.onnx", "inputs": ENCODER_INPUTS, "outputs": ENCODER_OUTPUTS},
            "policy": {"file": "policy.onnx", "inputs": POLICY_INPUTS, "outputs": POLICY_OUTPUTS},
        },
        "training": training,
        "evaluation": evaluation,
        "files": files,
    }


def write_bundle(
    model: SutureFormer,
    spec: ModelSpec,
    out_dir: Path,
    name: str,
    training: dict,
    evaluation: dict | None = None,
    kinematic_from=(),
) -> dict:
    """Write a full bundle for `model` (any weights; it is copied, folded, set to eval).
    A `kinematic` spec copies ``kinematic.safetensors`` from the folders
    ``kinematic_from`` (see :func:`kinematic_source`; refused when missing or different);
    other specs ignore them."""
    if spec.arch != model.arch:
        raise ValueError("spec.arch differs from the model's architecture")
    if spec.delta_max != model.policy.delta_max:
        raise ValueError("spec.delta_max differs from the model's delta_max")
    kin = kinematic_source(kinematic_from) if spec.extrapolator == "kinematic" else None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    m = inference_copy(model)
    write_weights(m, out_dir / "weights.safetensors", spec)
    export_encoder(m, out_dir / "encoder.onnx")
    export_policy(m, out_dir / "policy.onnx")
    names = list(BUNDLE_FILES)
    if kin is not None:
        (out_dir / KINEMATIC_FILE).write_bytes(kin.read_bytes())
        names.append(KINEMATIC_FILE)
    files = {f: {"sha256": sha256(out_dir / f), "bytes": (out_dir / f).stat().st_size} for f in names}
    man = manifest(spec, name, training, evaluation or {}, files)
    (out_dir / "model.json").write_text(json.dumps(man, indent=2) + "\n")
    return man


def verify_manifest(bundle_dir: Path) -> dict:
    """Load model.json and check format version (1, or 2 for a kinematic-guided bundle,
    which must list its ``kinematic.safetensors``) and file hashes; return the manifest."""
    bundle_dir = Path(bundle_dir)
    man = json.loads((bundle_dir / "model.json").read_text())
    if man["format_version"] not in FORMAT_VERSIONS:
        raise ValueError(f"format_version {man['format_version']} not in {FORMAT_VERSIONS}")
    kinematic = man.get("extrapolator") == "kinematic"
    if kinematic and man["format_version"] != KINEMATIC_FORMAT_VERSION:
        raise ValueError(f"a kinematic-guided bundle has format_version {KINEMATIC_FORMAT_VERSION}")
    if kinematic and KINEMATIC_FILE not in man["files"]:
        raise ValueError(f"a kinematic-guided bundle must list {KINEMATIC_FILE} in its files")
    for f, info in man["files"].items():
        if sha256(bundle_dir / f) != info["sha256"]:
            raise ValueError(f"{bundle_dir / f}: SHA-256 mismatch")
    return man


#: The repository root, against which a relative bundle path that does not exist as given
#: is resolved (`bundle_path`).
REPO_ROOT = Path(__file__).resolve().parents[3]


def bundle_path(path: str | Path) -> Path:
    """``path`` as given if it exists or is absolute, else relative to the repository root
    (so presets can name ``models/<bundle>`` from any working directory)."""
    p = Path(path)
    return REPO_ROOT / p if not p.is_absolute() and not p.exists() else p


def load_bundle_model(bundle_dir: Path) -> tuple[SutureFormer, dict]:
    """A bundle folder as a folded model (dropout off) and its manifest, the hashes checked
    by `verify_manifest` first. Errors (ValueError, OSError, KeyError) name the file."""
    from safetensors.torch import load_file

    bundle_dir = Path(bundle_dir)
    man = verify_manifest(bundle_dir)
    model = SutureFormer(Architecture.from_dict(man["architecture"]), float(man["delta_max"]),
                         dropout=0.0)
    weights = bundle_dir / "weights.safetensors"
    try:
        load_bundle_state(model, load_file(str(weights)))
    except (KeyError, RuntimeError) as e:
        raise ValueError(f"{weights}: {e}") from e
    return model, man


def errors(got: np.ndarray, ref: np.ndarray) -> dict:
    """max_abs = max |got-ref|; max_rel = max_abs / max |ref| (norm-wise relative error)."""
    got = np.asarray(got, np.float64)
    ref = np.asarray(ref, np.float64)
    if got.shape != ref.shape:
        raise ValueError(f"shape {got.shape} != {ref.shape}")
    abs_err = float(np.max(np.abs(got - ref))) if ref.size else 0.0
    scale = float(np.max(np.abs(ref))) if ref.size else 0.0
    return {"max_abs": abs_err, "max_rel": abs_err / max(scale, 1e-30)}


def run_onnxruntime(path: Path, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    return sess.run(None, feeds)


def run_tract(path: Path, inputs: list[np.ndarray]) -> list[np.ndarray]:
    import tract

    runnable = tract.onnx().load(str(path)).into_model().into_runnable()
    return [o.to_numpy() for o in runnable.run(inputs)]


def tract_available() -> bool:
    try:
        import tract  # noqa: F401
    except ImportError:
        return False
    return True


def compare_bundle(bundle_dir: Path, model: SutureFormer, enc_in, pol_in, use_tract: bool = True) -> dict:
    """Run the bundle's ONNX graphs (onnxruntime, and tract if installed) on the given inputs
    and compare with `model` (folded, eval). Returns {backend: {output: errors}}."""
    bundle_dir = Path(bundle_dir)
    m = inference_copy(model)
    with torch.no_grad():
        z_ref = m.encoder(*enc_in).numpy()
        logits_ref, mag_ref = (t.numpy() for t in m.policy(*pol_in))
    enc_np = [t.numpy() for t in enc_in]
    pol_np = [t.numpy() for t in pol_in]
    result = {}
    backends = {"onnxruntime": lambda p, xs, names: run_onnxruntime(p, dict(zip(names, xs)))}
    if use_tract and tract_available():
        backends["tract"] = lambda p, xs, names: run_tract(p, xs)
    for name, run in backends.items():
        (z,) = run(bundle_dir / "encoder.onnx", enc_np, ENCODER_INPUTS)
        logits, mag = run(bundle_dir / "policy.onnx", pol_np, POLICY_INPUTS)
        result[name] = {
            "z_ctx": errors(z, z_ref),
            "logits": errors(logits, logits_ref),
            "magnitude": errors(mag, mag_ref),
        }
    return result
