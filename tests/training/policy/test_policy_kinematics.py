"""The network's own forward kinematics (sensor poses and zone points from qpos) agrees with
the runtime's (robot/model.py, sensors/constellation.py, sensors/optics.py), and a sensor-pose model exports."""

import numpy as np
import pytest
import torch
from policy_fixtures import write_dataset

from armor_runtime.core.errors import InputError
from armor_runtime.planning.policy import PolicyModel
from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import EXO_CONSTELLATION, load_constellation
from armor_runtime.sensors.optics import depth_to_points, points_to_base
from armor_train.cli import main
from armor_train.policy.configuration_act import preset
from armor_train.policy.export import export
from armor_train.policy.kinematics import SensorKinematics
from armor_train.policy.modeling_act import ACTPolicy
from armor_train.policy.train import load_checkpoint


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


@pytest.mark.parametrize("rig, hw", [("tof", (8, 8)), ("exo", (45, 80))])
def test_torch_fk_matches_the_runtime(robot, rig, hw):
    c = load_constellation(EXO_CONSTELLATION, robot) if rig == "exo" else load_constellation(robot=robot)
    k = SensorKinematics(len(c), hw)
    k.set_from(robot, c, hw)
    q = np.random.default_rng(3).uniform(robot.lower, robot.upper, (16, 14))
    r_ref, t_ref = c.sensor_poses(robot, q)
    r, t = k(torch.tensor(q, dtype=torch.float32))
    assert np.abs(r.numpy() - r_ref).max() < 1e-5 and np.abs(t.numpy() - t_ref).max() < 1e-5
    if rig == "exo":
        return  # the cameras are fixed: no arm joint moves them
    # a wrong joint would move an arm sensor by centimetres: the check can fail
    q2 = q.copy()
    q2[:, 3] += 0.3
    assert np.abs(k(torch.tensor(q2, dtype=torch.float32))[1].numpy() - t_ref).max() > 0.01


def test_zone_points_match_the_runtime_optics(robot):
    c = load_constellation(robot=robot)
    k = SensorKinematics(len(c), (8, 8))
    k.set_from(robot, c, (8, 8))
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, (2, 14))
    depth = rng.uniform(0.1, 2.0, (2, 40, 8, 8))
    r, t = c.sensor_poses(robot, q)
    ref = points_to_base(depth_to_points(depth.reshape(2, 40, 64), c.uniform_optics.ray_directions()), r, t)
    got = k.points(torch.tensor(depth, dtype=torch.float32), *k(torch.tensor(q, dtype=torch.float32)))
    assert np.abs(got.numpy().reshape(2, 40, 3, 64).transpose(0, 1, 3, 2) - ref).max() < 1e-5


def test_constellation_must_match_the_policy(robot):
    k = SensorKinematics(4, (8, 8))
    with pytest.raises(InputError, match="40 sensors, the policy has 4"):
        k.set_from(robot, load_constellation(robot=robot), (8, 8))


def test_pose_tokens_depend_on_the_joints():
    """With sensor_pose the same images read differently at other joints (the network knows
    where each sensor is); the paper's variant cannot tell."""
    robot = RobotModel.load()
    c = load_constellation(robot=robot)
    out = {}
    for pose in (False, True):
        torch.manual_seed(0)
        p = ACTPolicy(preset("tiny", n_sensors=40, sensor_encoder="mlp", sensor_pose=pose)).eval()
        p.set_kinematics(robot, c)
        depth = torch.rand(1, 40, 8, 8) + 0.5
        valid = torch.ones_like(depth)
        q = torch.zeros(2, 14)
        q[1, 3] = 0.8
        with torch.no_grad():
            kin = p.kinematics(q) if p.kinematics is not None else None
            out[pose] = p.sensor_tokens(depth.expand(2, -1, -1, -1), valid.expand(2, -1, -1, -1), kin)
    assert torch.allclose(out[False][0], out[False][1])
    assert (out[True][0] - out[True][1]).abs().max() > 1e-3


@pytest.mark.parametrize("extra", [[], ["--set", "path_clearance=true", "--set", "path_push_head=true"],
                                   ["--set", "path_clearance=true", "--set", "path_push_head=true",
                                    "--set", "path_bend_steps=3", "--set", "straight_residual=true"]],
                         ids=["pose", "path-clearance-and-push-head", "bent-path-residual"])
def test_sensor_pose_model_trains_exports_and_loads(tmp_path, real_hash, extra):
    """40-sensor data with the real hash: the FK model trains, exports with parity and loads in
    the runtime (its FK buffers, and the path clearance's sphere covers, travel in the ONNX file)."""
    write_dataset(tmp_path / "d", 40, kind="reach", hash_=real_hash, n_tof=40)
    assert main(["train", str(tmp_path / "d"), "--out", str(tmp_path / "run"), "--config", "tiny", "--epochs", "1",
                 "--quiet", "--set", "sensor_encoder=mlp", "--set", "sensor_pose=true", "--set", "zone_points=true",
                 "--set", "layout=shared", *extra]) == 0
    policy, _ = load_checkpoint(tmp_path / "run" / "last.pt")
    assert float(policy.kinematics.ready) == 1.0
    assert (policy.path is not None) == bool(extra)
    r = export(tmp_path / "run" / "last.pt", tmp_path / "m.onnx", expected_hash=real_hash)
    assert max(r["parity"].values()) <= 1e-4
    m = PolicyModel.load(tmp_path / "m.onnx", expected_hash=real_hash, intra_op_threads=1,
                         providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.5, 0.5, 14)
    depth = rng.uniform(0.2, 2.0, (40, 64)).astype(np.float32)
    goal = q + 0.2  # a line that moves, so the path clearance has somewhere to look
    out = m.run(q, goal, depth, depth > 0.3, np.zeros((2, 32)))
    with torch.no_grad():
        ref = policy(torch.tensor(q, dtype=torch.float32)[None], torch.tensor(goal, dtype=torch.float32)[None],
                     torch.tensor(depth).reshape(1, 40, 8, 8), torch.tensor(depth > 0.3).float().reshape(1, 40, 8, 8),
                     torch.zeros(2, 32))
    assert np.abs(out - ref.numpy()).max() < 1e-4


def test_pose_model_refuses_data_of_another_constellation(tmp_path, capsys):
    write_dataset(tmp_path / "d", 24, kind="reach", n_tof=40)  # hash sha256:0000...: no real rig
    assert main(["train", str(tmp_path / "d"), "--out", str(tmp_path / "run"), "--config", "tiny", "--quiet",
                 "--set", "sensor_pose=true"]) == 2
    assert "--constellation" in capsys.readouterr().err
