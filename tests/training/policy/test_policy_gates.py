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
from armor_train.policy.gates import gate_measures, gate_verdict, looking_gap, progress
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


class LookingExpertPolicy(ExpertPolicy):
    """A perfect imitator that finds its row by what it sees: the stored expert chunk of the row with
    these images, and the straight line when every image is invalid (blinded)."""

    def forward(self, qpos, goal, depth, valid, z):
        d = (depth.flatten(1)[:, None] - self.ds.depth.flatten(1)[None]).abs().sum(-1)
        chunks = self.ds.actions[d.argmin(1)]
        s = torch.arange(1, chunks.shape[1] + 1, dtype=qpos.dtype) / chunks.shape[1]
        line = qpos[:, None] + s[None, :, None] * (goal - qpos)[:, None]
        blind = valid.flatten(1).sum(1) == 0
        return torch.where(blind[:, None, None], line.to(chunks.dtype), chunks)


@pytest.fixture(scope="module")
def val(tmp_path_factory):
    out = tmp_path_factory.mktemp("gates")
    run(out, 150, 77, DatagenConfig(mix=(1.0, 0.0, 0.0)), workers=2, progress=False)
    return PolicyDataset(out, "train", limit=40)


def test_the_gates_tell_the_expert_from_the_straight_line(val):
    robot = RobotModel.load()
    g = gate_measures(LookingExpertPolicy(val, 32), val, robot, limit=40)
    assert g["rows"] >= 30
    assert g["straight"]["collide"] >= 0.5 and g["straight"]["admitted"] <= 0.4
    assert g["straight"]["progress"] == pytest.approx(1.0)
    assert g["policy"]["collide"] == 0.0 and g["policy"]["admitted"] >= 0.9
    assert g["policy"]["progress"] == pytest.approx(1.0, abs=1e-5)
    assert g["policy"]["clear_progressing"] == pytest.approx(1.0)
    # blinded it is the straight line, so it keeps only the line's collision-free successes
    assert g["blind"]["clear_progressing"] == pytest.approx(g["straight"]["clear_progressing"])
    assert g["looking_gap"] == pytest.approx(1.0 - g["straight"]["clear_progressing"])
    # another scene's images give another row's chunk, which does not start here
    assert g["shuffled"]["clear_progressing"] < 0.5
    verdict = gate_verdict(g, gate="A")
    assert all(ok for _, _, ok in verdict.values())


def test_a_policy_that_ignores_its_images_has_no_looking_gap(val):
    """The qpos-matched expert clears every scene, but it does so blinded too: gate A's blind gap
    counts what the images are worth, not how good the chunks are."""
    g = gate_measures(ExpertPolicy(val, 32), val, RobotModel.load(), limit=40)
    assert g["policy"]["clear_progressing"] == pytest.approx(1.0)
    assert g["blind"] == g["policy"] and g["looking_gap"] == pytest.approx(0.0)
    verdict = gate_verdict(g, gate="A")
    assert not verdict["blind_gap"][2]
    assert all(ok for name, (_, _, ok) in verdict.items() if name != "blind_gap")


def test_looking_gap():
    figures = {"policy": {"clear_progressing": 0.8}, "blind": {"clear_progressing": 0.2}}
    assert looking_gap(figures) == pytest.approx(0.75)
    assert looking_gap({"policy": {"clear_progressing": 0.0}, "blind": {"clear_progressing": 0.0}}) == 0.0


def test_an_untrained_policy_fails_the_gates(val):
    torch.manual_seed(0)
    cfg = preset("tiny", n_sensors=40, chunk=val.attrs["chunk"])
    policy = ACTPolicy(cfg)
    policy.set_stats(compute_stats(val, cfg.predict_delta))
    g = gate_measures(policy, val, RobotModel.load(), limit=40)
    assert not all(ok for _, _, ok in gate_verdict(g, "A").values())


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


def test_the_training_log_carries_the_looking_gap(val):
    """``train`` logs what ``measure --gates`` reports: the collision-free successes seeing and blinded
    and the gap between them, the figures gate A is judged on."""
    from armor_train.policy.train import LOG_FIELDS, TrainOptions, gate_figures

    robot = RobotModel.load()
    policy = LookingExpertPolicy(val, 32)
    row = gate_figures(policy, val, robot, TrainOptions(data="", out="", gate_rows=40), {})
    g = gate_measures(policy, val, robot, limit=40)
    assert row["val_clear_progressing"] == pytest.approx(g["policy"]["clear_progressing"])
    assert row["blind_clear_progressing"] == pytest.approx(g["blind"]["clear_progressing"])
    assert row["looking_gap"] == pytest.approx(g["looking_gap"]) and row["looking_gap"] > 0.25
    assert set(row) <= set(LOG_FIELDS)


def test_the_card_shows_each_chunk_and_what_each_gate_missed():
    from armor_train.policy.card import gate_lines

    row = {"collide": 0.29, "admitted": 0.635, "progress": 0.998, "admitted_progressing": 0.635,
           "clear_progressing": 0.71}
    g = {"rows": 200, "policy": row, "blind": {**row, "collide": 0.92, "clear_progressing": 0.08},
         "shuffled": {**row, "clear_progressing": 0.36}, "straight": {**row, "clear_progressing": 0.08}}
    g["looking_gap"], g["imitation_gap"] = looking_gap(g), -0.22
    g["gate_A"] = {k: {"value": v, "target": t, "met": ok} for k, (v, t, ok) in gate_verdict(g, "A").items()}
    g["gate_B"] = {k: {"value": v, "target": t, "met": ok} for k, (v, t, ok) in gate_verdict(g, "B").items()}
    text = "\n".join(gate_lines(g))
    assert "| shuffled | 29.0 % | 63.5 % | 1.00 | 36.0 % |" in text
    assert "Blind gap (the collision-free successes blinding loses): 88.7 %" in text and "-22.0 %" in text
    assert "Gate A: collide 0.29 (met, target 0.3)" in text
    assert "Gate B: collide 0.29 (missed, target 0.15); admitted 0.635 (missed, target 0.7)" in text
