"""Checkpoint -> ONNX with the interfaces.md contract, metadata, and a parity check.

The exported graph is ``ACTPolicy.forward`` itself, in eval mode, with no wrapper module: the
module the exporter is given is the one the parity check runs (set back to eval after the
export, which may restore the training flag), so what is checked is what was exported. The
default is torch 2.13's dynamo exporter at opset 18 (needs ``onnxscript``); ``legacy``
uses the TorchScript exporter at opset 17. Both give a dynamic candidate axis N on ``z``.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from armor_runtime.core.contract import (
    CONFIG_KEY,
    DIGEST_KEY,
    INPUT_NAMES,
    LATENT_NAME,
    OUTPUT_NAME,
    REQUIRED_METADATA,
    PolicyMetadata,
    content_digest,
)
from armor_runtime.core.errors import InputError

from .. import __version__
from .modeling_act import ACTPolicy
from .train import load_checkpoint

PARITY_N = (1, 8, 32)
PARITY_TOL = 1e-4


def example_inputs(policy: ACTPolicy, n: int, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Plausible inputs in physical units: joints near the data mean, depth within the
    data's range with about 30 % invalid zones, standard-normal z ``(n, Zdim)``."""
    cfg = policy.cfg
    g = torch.Generator().manual_seed(seed)
    qpos = policy.qpos_mean + policy.qpos_std * torch.randn(1, cfg.n_joints, generator=g)
    goal = policy.qpos_mean + policy.qpos_std * torch.randn(1, cfg.n_joints, generator=g)
    shape = (1, cfg.n_sensors, *cfg.image_hw)
    valid = (torch.rand(shape, generator=g) > 0.3).float()
    depth = (policy.depth_mean + policy.depth_std * torch.randn(shape, generator=g)).clamp_min(0.02) * valid
    z = torch.randn(n, cfg.latent_dim, generator=g)
    return qpos, goal, depth, valid, z


def policy_metadata(ck: dict, weights: str = "fp32") -> PolicyMetadata:
    """What the exported file will say about itself (docs/interfaces.md, Policy model)."""
    cfg = ck["config"]
    return PolicyMetadata(
        hash=ck["hash"], trained_hash=ck.get("trained_hash", ""), joint_names=tuple(ck["joint_names"]),
        chunk=int(cfg["chunk"]), rate_hz=float(ck["rate_hz"]), latent_dim=int(cfg["latent_dim"]),
        layout=cfg["layout"], n_sensors=int(cfg["n_sensors"]), image_hw=tuple(int(v) for v in cfg["image_hw"]),
        config=cfg, data={**ck["data"], "steps": ck["step"], "epochs": ck.get("epochs_done", ck["epoch"] + 1),
                          "final": ck.get("last", {})},
        version=__version__, sensor=ck.get("sensor", "tof"), weights=weights)


# Exporter chatter that is expected and harmless for this graph (no torchvision ops; DETR's
# attention splits are not constant-folded), silenced so the command's output stays readable.
_QUIET_LOGGERS = ("onnxscript.optimizer._constant_folding", "torch.onnx._internal.exporter._registration")


@contextlib.contextmanager
def _quiet_exporter():
    loggers = [logging.getLogger(n) for n in _QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def _export_graph(policy: ACTPolicy, path: Path, legacy: bool) -> None:
    args = example_inputs(policy, 2)
    if legacy:
        with _quiet_exporter(), warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            torch.onnx.export(policy, args, str(path), dynamo=False, opset_version=17,
                              input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME],
                              dynamic_axes={LATENT_NAME: {0: "N"}, OUTPUT_NAME: {0: "N"}})
        return
    n = torch.export.Dim("N", min=1, max=4096)
    with _quiet_exporter():
        prog = torch.onnx.export(policy, args, dynamo=True, opset_version=18,
                                 input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME],
                                 dynamic_shapes={k: {0: n} if k == LATENT_NAME else None for k in INPUT_NAMES},
                                 verbose=False)
    prog.save(str(path), external_data=False)


# Tensors at least this large are rounded to float16 with ``weights="fp16"`` (norm statistics,
# biases and embeddings of a few hundred numbers stay float32; they cost nothing).
FP16_MIN_NUMEL = 1024


def round_weights_fp16(policy: ACTPolicy) -> None:
    """Round every parameter of at least FP16_MIN_NUMEL elements to the nearest float16 value
    (kept as float32), so the model can be stored in half the bytes without changing what
    it computes: the exported graph then equals this rounded model, not an approximation."""
    with torch.no_grad():
        for prm in policy.parameters():
            if prm.numel() >= FP16_MIN_NUMEL:
                prm.copy_(prm.half().float())


def store_fp16(model: onnx.ModelProto) -> int:
    """Store float32 initializers that float16 represents exactly as float16, each followed by
    a Cast back to float32 (ONNX Runtime folds the Casts at load: compute stays float32).
    Returns how many tensors were converted."""
    from onnx import helper, numpy_helper

    graph = model.graph
    casts, keep = [], []
    converted = 0
    for init in graph.initializer:
        if init.data_type == onnx.TensorProto.FLOAT and np.prod(init.dims) >= FP16_MIN_NUMEL:
            w = numpy_helper.to_array(init)
            h = w.astype(np.float16)
            if np.array_equal(h.astype(np.float32), w):
                stored = numpy_helper.from_array(h, name=init.name + "__fp16")
                keep.append(stored)
                casts.append(helper.make_node("Cast", [stored.name], [init.name], to=onnx.TensorProto.FLOAT,
                                              name=init.name + "__cast"))
                converted += 1
                continue
        keep.append(init)
    del graph.initializer[:]
    graph.initializer.extend(keep)
    nodes = list(graph.node)
    del graph.node[:]
    graph.node.extend(casts + nodes)
    return converted


def write_with_digest(model: onnx.ModelProto, meta: dict[str, str], path: Path) -> dict[str, str]:
    """Save ``model`` with ``meta`` plus ``armor.digest`` over the bytes as stored (the digest
    leaves the metadata out, so writing it changes nothing it covers; checked on the file)."""
    del model.metadata_props[:]
    for k, v in meta.items():
        model.metadata_props.add(key=k, value=v)
    blob = model.SerializeToString()
    meta = {**meta, DIGEST_KEY: content_digest(blob)}
    model.metadata_props.add(key=DIGEST_KEY, value=meta[DIGEST_KEY])
    blob = model.SerializeToString()
    if content_digest(blob) != meta[DIGEST_KEY]:
        raise RuntimeError("the content digest changed when the metadata was written")
    missing = [k for k in REQUIRED_METADATA if k not in meta]
    if missing:
        raise RuntimeError(f"export metadata lacks {missing}")
    path.write_bytes(blob)
    return meta


def stamp_digest(path: str | Path) -> str:
    """Add ``armor.digest`` to a model exported before digests existed (its other metadata and
    its graph unchanged); returns the digest. For models whose provenance is known: the
    digest then guards the file from here on, it does not vouch for its past."""
    path = Path(path)
    model = onnx.load(str(path))
    meta = {p.key: p.value for p in model.metadata_props if p.key != DIGEST_KEY}
    if CONFIG_KEY not in meta:
        raise InputError(f"{path}: not an ARMOR policy model (no {CONFIG_KEY} metadata)")
    tmp = path.with_name(path.name + ".tmp")
    try:
        meta = write_with_digest(model, meta, tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return meta[DIGEST_KEY]


def parity(policy: ACTPolicy, path: Path, ns=PARITY_N) -> dict[int, float]:
    """Max |ORT - torch| over the output for each N (torch in eval mode, CPU provider), on the example
    view and on a blinded one (every zone invalid): a graph can differ from torch only where nothing
    is seen (the path clearance's 0 / 0 once did), and NaN counts as a failed check."""
    if any(m.training for m in policy.modules()):
        raise RuntimeError("parity check needs the policy in eval mode")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    errs = {}
    for n in ns:
        q, g, depth, valid, z = example_inputs(policy, n, seed=100 + n)
        worst = []
        for args in ((q, g, depth, valid, z), (q, g, torch.zeros_like(depth), torch.zeros_like(valid), z)):
            with torch.inference_mode():
                ref = policy(*args).numpy()
            got = sess.run([OUTPUT_NAME], {k: v.numpy() for k, v in zip(INPUT_NAMES, args)})[0]
            if got.shape != ref.shape:
                raise RuntimeError(f"N={n}: ONNX output shape {got.shape} != torch {ref.shape}")
            worst.append(np.max(np.abs(got - ref)))
        errs[n] = float(np.max(worst))  # NaN stays NaN, and fails the check
    return errs


def retarget_hash(trained_hash: str, trained_robot, target_robot, constellation) -> str:
    """The target's hash for a model whose data were made with other *collision geometry* only.

    The policy sees joints and depth images: its inputs depend on the kinematics, the joint limits
    and the constellation, not on the collision primitives and spheres (those shape the expert
    data's clearances and the runtime's ranker). A refit of the collision geometry after the data
    were generated therefore keeps the policy valid for the new robot file; this checks that this
    is all that changed (``trained_robot`` + ``constellation`` give the checkpoint's hash, and its
    joints equal the target's) and returns the hash to stamp. Anything else is an InputError.
    """
    from armor_runtime.sensors.fingerprint import content_hash

    got = content_hash(trained_robot, constellation)
    if got != trained_hash:
        raise InputError(f"--trained-geometry gives hash {got}, but the checkpoint was trained for {trained_hash}")
    if trained_robot.canonical()["joints"] != target_robot.canonical()["joints"]:
        raise InputError("--trained-geometry: the kinematics or joint limits differ from the target robot's, "
                         "not only the collision geometry: retrain on data made for the target robot")
    return content_hash(target_robot, constellation)


def export(checkpoint: str | Path, out: str | Path, legacy: bool = False, expected_hash: str | None = None,
           check: bool = True, weights: str = "fp32", stamp_hash: str | None = None) -> dict:
    """Write the ONNX model; returns ``{"path", "parity": {N: err}, "metadata", "bytes"}``.

    ``weights="fp16"`` rounds the large weights to float16 values first and stores them as
    float16 (about half the file; compute stays float32; parity is against the rounded model).

    Raises InputError if ``expected_hash`` (the target robot + constellation) differs from the
    hash the training data was generated for, or if parity exceeds 1e-4. ``stamp_hash`` (from
    :func:`retarget_hash`) replaces the data's hash in the metadata; the data's stays beside it as
    ``armor.trained_hash``.
    """
    if weights not in ("fp32", "fp16"):
        raise InputError(f"weights must be fp32 or fp16, got {weights!r}")
    policy, ck = load_checkpoint(checkpoint)
    if weights == "fp16":
        round_weights_fp16(policy)
    if stamp_hash is not None:
        ck = {**ck, "trained_hash": ck["hash"], "hash": stamp_hash}
    if expected_hash is not None and expected_hash != ck["hash"]:
        raise InputError(f"{checkpoint}: trained for hash {ck['hash']}, but the target robot + constellation "
                         f"hash is {expected_hash}")
    if policy.kinematics is not None and float(policy.kinematics.ready) != 1.0:
        raise InputError(f"{checkpoint}: the sensor-pose model has no kinematics (trained without "
                         "set_kinematics); it would plan from identity sensor poses")
    policy.eval()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    try:
        _export_graph(policy, tmp, legacy)
        policy.eval()  # the exporter may restore train mode; parity needs eval
        model = onnx.load(str(tmp))
        meta = policy_metadata(ck, weights).to_props()
        if weights == "fp16":
            store_fp16(model)
        model.doc_string = f"ARMOR policy ({ck['config']['name']}, layout {ck['config']['layout']})"
        onnx.checker.check_model(model)
        meta = write_with_digest(model, meta, tmp)
        errs = parity(policy, tmp) if check else {}
        bad = {n: e for n, e in errs.items() if not e <= PARITY_TOL}
        if bad:
            raise InputError(f"{checkpoint}: ONNX Runtime differs from PyTorch by {bad} (> {PARITY_TOL}); not written")
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)  # an interrupted or refused export leaves no partial file
    return {"path": str(out), "parity": errs, "metadata": meta, "bytes": out.stat().st_size}
