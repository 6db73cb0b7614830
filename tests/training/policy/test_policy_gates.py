"""The v2 gate figures (policy/gates.py) on real generator-v5 rows: the straight line, which the
blockers cross, collides in MuJoCo and is refused by the runtime; the expert's own chunk, fed through
the same measures, is clear, admitted and reaches its goal. So the gates can tell the two apart."""

import numpy as np
import pytest
import torch

from armor_runtime.robot.model import RobotModel
from armor_train.datagen import DatagenConfig, run
from armor_train.policy.configuration_act import preset
from armor_train.policy.data import PolicyDataset, compute_stats
from armor_train.policy.gates import gate_measures, gate_verdict, progress
from armor_train.policy.modeling_act import ACTPolicy


class ExpertPolicy(torch.nn.Module):
    """Stands in for a perfect imitator: returns each row's stored expert chunk (matched by qpos)."""

    def __init__(self, ds: PolicyDataset, latent_dim: int):
        super().__init__()
        self.ds = ds
        self.cfg = preset("tiny", latent_dim=latent_dim)
        self.dummy = torch.nn.Parameter(torch.zeros(1))

    def forward(self, qpos, goal, depth, valid, z):
        d = (qpos[:, None] - self.ds.qpos[None]).abs().sum(-1)
        return self.ds.actions[d.argmin(1)]


@pytest.fixture(scope="module")
def val(tmp_path_factory):
    out = tmp_path_factory.mktemp("gates")
    run(out, 150, 77, DatagenConfig(mix=(1.0, 0.0, 0.0)), workers=2, progress=False)
    return PolicyDataset(out, "train", limit=40)


def test_the_gates_tell_the_expert_from_the_straight_line(val):
    robot = RobotModel.load()
    g = gate_measures(ExpertPolicy(val, 32), val, robot, limit=40)
    assert g["rows"] >= 30
    assert g["straight"]["collide"] >= 0.5 and g["straight"]["admitted"] <= 0.4
    assert g["straight"]["progress"] == pytest.approx(1.0)
    assert g["policy"]["collide"] == 0.0 and g["policy"]["admitted"] >= 0.9
    assert g["policy"]["progress"] == pytest.approx(1.0, abs=1e-5)
    verdict = gate_verdict(g, blind_gap=0.3, gate="A")
    assert all(ok for _, _, ok in verdict.values())
    assert not gate_verdict(g, blind_gap=0.0, gate="A")["blind_gap"][2]


def test_an_untrained_policy_fails_the_gates(val):
    torch.manual_seed(0)
    cfg = preset("tiny", n_sensors=40, chunk=val.attrs["chunk"])
    policy = ACTPolicy(cfg)
    policy.set_stats(compute_stats(val, cfg.predict_delta))
    g = gate_measures(policy, val, RobotModel.load(), limit=40)
    assert not all(ok for _, _, ok in gate_verdict(g, 0.0, "A").values())


@pytest.mark.parametrize("bend, kind, gain", [(0, "push", 0.3), (8, "bent", 1.0)])
def test_the_pushed_line_baseline(val, bend, kind, gain):
    """Gain 0 is the straight line itself; a gain along the path clearance's push (or along the bent
    path's displacement) moves it off the blockers the line crosses (fewer of its chunks collide)."""
    from armor_runtime.sensors.constellation import load_constellation

    robot = RobotModel.load()
    cfg = preset("tiny", n_sensors=40, chunk=val.attrs["chunk"], sensor_encoder="mlp", layout="shared",
                 path_clearance=True, path_bend_steps=bend)
    policy = ACTPolicy(cfg)
    policy.set_kinematics(robot, load_constellation(robot=robot))
    policy.set_stats(compute_stats(val, cfg.predict_delta))
    g = gate_measures(policy, val, robot, limit=40, push_gains=(0.0, gain))
    assert g[f"{kind}_0"] == pytest.approx(g["straight"], abs=1e-6)  # float32 against float64
    assert g[f"{kind}_{gain:g}"]["collide"] < g["straight"]["collide"]
    assert g[f"{kind}_{gain:g}"]["admitted"] > g["straight"]["admitted"]


def test_progress():
    q0, goal = np.zeros((2, 3)), np.ones((2, 3))
    chunks = np.stack([np.full((4, 3), 0.5), np.ones((4, 3))])
    np.testing.assert_allclose(progress(q0, goal, chunks), [0.5, 1.0])
