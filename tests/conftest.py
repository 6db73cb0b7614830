"""Fixtures shared by every test folder: the shipped robot model and constellation, and a
small analytic policy model.

The policy fixture is a real ONNX model, run by real ONNX Runtime, that honours the contract
in docs/interfaces.md (inputs qpos, goal, depth, valid, z; output actions (N, k, 14); the
armor.* metadata). It is not a trained network (its ``armor.data`` says so): its chunk moves
linearly from qpos to the goal over k steps, plus a z-dependent bulge ``(z @ W) * sin(pi s)``
that vanishes at both ends, so different latent samples give different, predictable
candidates, and it runs in well under a millisecond, so loop tests measure the loop.
"""

from __future__ import annotations

import signal

import numpy as np
import pytest

from armor_runtime.core.contract import DIGEST_KEY, PolicyMetadata, content_digest
from armor_runtime.robot.model import ARM_JOINTS, RobotModel
from armor_runtime.sensors.constellation import load_constellation
from armor_runtime.sensors.fingerprint import content_hash

# A suite started in the background of a non-interactive shell (`make test &`, nohup, some CI
# runners) inherits SIGINT ignored, and so would every CLI it starts: the Ctrl-C tests would then
# test nothing but the ignore. The commands are meant to meet Ctrl-C as from a terminal, so the
# suite takes Python's own handler back (its children then start with the default action).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

CHUNK = 15
LATENT = 4


def make_policy_onnx(path, model_hash: str, chunk: int = CHUNK, latent_dim: int = LATENT, n_sensors: int = 40,
                     hw=(8, 8), bulge: float = 0.3, seed: int = 0):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(seed)
    s = (np.arange(1, chunk + 1) / chunk).astype(np.float32)
    ramp = s.reshape(1, chunk, 1)
    bump = np.sin(np.pi * s).reshape(1, chunk, 1).astype(np.float32)
    w = (rng.standard_normal((latent_dim, 14)) * bulge / np.sqrt(latent_dim)).astype(np.float32)
    inits = [numpy_helper.from_array(ramp, "ramp"), numpy_helper.from_array(bump, "bump"),
             numpy_helper.from_array(w, "W"), numpy_helper.from_array(np.array([1], np.int64), "ax1")]
    nodes = [
        helper.make_node("Sub", ["goal", "qpos"], ["delta"]),
        helper.make_node("Unsqueeze", ["delta", "ax1"], ["delta3"]),
        helper.make_node("Mul", ["delta3", "ramp"], ["path"]),
        helper.make_node("Unsqueeze", ["qpos", "ax1"], ["q3"]),
        helper.make_node("Add", ["q3", "path"], ["base"]),
        helper.make_node("MatMul", ["z", "W"], ["zw"]),
        helper.make_node("Unsqueeze", ["zw", "ax1"], ["zw3"]),
        helper.make_node("Mul", ["zw3", "bump"], ["side"]),
        helper.make_node("Add", ["base", "side"], ["actions"]),
    ]
    m, (h, wd) = n_sensors, hw
    graph = helper.make_graph(
        nodes, "armor_test_policy",
        [helper.make_tensor_value_info("qpos", TensorProto.FLOAT, [1, 14]),
         helper.make_tensor_value_info("goal", TensorProto.FLOAT, [1, 14]),
         helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, m, h, wd]),
         helper.make_tensor_value_info("valid", TensorProto.FLOAT, [1, m, h, wd]),
         helper.make_tensor_value_info("z", TensorProto.FLOAT, ["N", latent_dim])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["N", chunk, 14])],
        inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    meta = PolicyMetadata(hash=model_hash, joint_names=ARM_JOINTS, chunk=chunk, rate_hz=15.0, latent_dim=latent_dim,
                          layout="shared", n_sensors=m, image_hw=tuple(hw), config={"name": "analytic"},
                          data={"samples": 0, "note": "test fixture, not trained"}, version="test").to_props()
    for k, v in meta.items():
        model.metadata_props.add(key=k, value=v)
    # the loader checks the content digest (armor_runtime.core.contract), as for exported models
    model.metadata_props.add(key=DIGEST_KEY, value=content_digest(model.SerializeToString()))
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="session")
def robot():
    return RobotModel.load()


@pytest.fixture(scope="session")
def tof40(robot):
    return load_constellation(robot=robot)


@pytest.fixture(scope="session")
def model_path(tmp_path_factory, robot, tof40):
    """The analytic policy for the shipped robot and 40-ToF constellation."""
    return make_policy_onnx(tmp_path_factory.mktemp("model") / "policy.onnx", content_hash(robot, tof40))


@pytest.fixture(scope="session")
def shipped_model_mismatch():
    """The function below, for tests that need a shipped model to run."""
    return _shipped_model_mismatch


def _shipped_model_mismatch(path, constellation_path=None) -> str | None:
    """Why the shipped model at ``path`` cannot run on the shipped robot (its hash differs), or None.

    The robot+constellation hash covers the collision spheres, so a geometry change (issue #18:
    collision geometry fitted to Fourier's meshes) leaves a shipped model stale until it is
    retrained. The runtime keeps refusing such a model; tests that need a *running* shipped
    model skip with this reason instead of weakening that check.
    """
    from armor_runtime.planning.policy import PolicyModel

    robot = RobotModel.load()
    expected = content_hash(robot, load_constellation(constellation_path, robot) if constellation_path
                            else load_constellation(robot=robot))
    got = PolicyModel.load(path, warmup=0).info.hash
    if got == expected:
        return None
    return (f"{path.name} was trained for robot+constellation {got}, the shipped files hash to {expected} "
            f"(collision geometry refitted to Fourier's meshes); retrain and ship the model")


@pytest.fixture(scope="session")
def exo_model_path(tmp_path_factory, robot):
    """The analytic policy for the shipped four-D435 rig (80 x 45 images per camera).

    The evaluation refuses a model made for another rig (content hash), and the shipped exo
    model predates the current camera placement (docs/evaluation.md); tests of the evaluation's
    machinery need a model whose hash matches, not a good one.
    """
    from armor_runtime.sensors.constellation import EXO_CONSTELLATION

    exo = load_constellation(EXO_CONSTELLATION, robot)
    return make_policy_onnx(tmp_path_factory.mktemp("exo_model") / "exo.onnx", content_hash(robot, exo),
                            n_sensors=len(exo), hw=(45, 80))


@pytest.fixture(scope="session")
def recording(tmp_path_factory, robot, tof40):
    """1.5 s of all 40 sensors at 15 Hz: a room about 1.2 m away, nearer objects (0.8 m) in some zones,
    board 9 unplugged after 1 s (its sensors go stale). Used by the replay and the live-view tests."""
    path = tmp_path_factory.mktemp("rec") / "room.mcap"
    from armor_runtime.ingest import protocol
    from armor_runtime.ingest.recording import RecordingWriter

    w = RecordingWriter(path, {"constellation_hash": content_hash(robot, tof40), "constellation_name": tof40.name})
    rng = np.random.default_rng(1)
    t0 = 1_000_000_000_000
    for b in range(10):
        w.write((t0, f"/dev/ttyACM{b}", "opened"))
    for i in range(23):
        for s in tof40.sensors:
            if s.board == 9 and i > 15:
                continue
            t_ns = t0 + int(i * 1e9 / 15) + s.slot * 1_000_000 + 3_000_000
            d = (1200 + rng.integers(-40, 40, 64)).astype(np.int16)
            d[rng.random(64) < 0.1] = 800
            st = np.where(rng.random(64) < 0.05, 255, 5).astype(np.uint8)
            w.write((t_ns, f"/dev/ttyACM{s.board}",
                     protocol.encode_range(s.board, s.slot, i, i * 66_667 + s.slot * 1000, d, st)))
    w.close()
    return path


@pytest.fixture(scope="session")
def tiny(robot, tmp_path_factory):
    """Three 4x4 sensors on two boards (board 7 slots 1 and 3, board 2 slot 0) at 10 Hz."""
    path = tmp_path_factory.mktemp("const") / "tiny.toml"
    rows = [(0, 7, 1), (1, 2, 0), (2, 7, 3)]
    text = ['[constellation]\nname = "tiny"\n',
            '[optics.tof4]\nkind = "tof"\nresolution = [4, 4]\nfov_deg = [45.0, 45.0]\n'
            'range_m = [0.02, 4.0]\nrate_hz = 10.0\n']
    for sid, board, slot in rows:
        text.append(f'[[sensor]]\nid = {sid}\nboard = {board}\nslot = {slot}\nlink = "left_upper_arm_yaw_link"\n'
                    'xyz = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\noptics = "tof4"\n')
    path.write_text("\n".join(text))
    return load_constellation(path, robot)


@pytest.fixture
def public_dir():
    """A folder an unprivileged user can reach (pytest's own tmp folders are root-only, 0700)."""
    import os
    import shutil
    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp(prefix="armor-tests-", dir="/tmp"))
    os.chmod(d, 0o755)
    yield d
    shutil.rmtree(d, ignore_errors=True)
