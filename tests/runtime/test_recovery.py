"""Recovery from "every candidate collides": a scripted dead end in the MuJoCo simulator.

The left hand's straight joint-space path from the demo's start pose to an "arm out" goal runs
through a 5 cm ball (the start and the goal are 9 and 11 cm clear of it). The fixture policy is
the straight-line expert with small latent bulges, so every candidate it proposes hits the
ball: without recovery the runtime holds for good; with it, it holds, then takes a checked way
out and reaches the goal without a single contact. The sensors are the simulated 40 ToF
zones, rendered at the pose the ideal servo is at each tick.
"""

import logging

import numpy as np
import pytest

from armor_runtime.core.joints import JointHistory
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning.ranker import exact_costs
from armor_runtime.planning.tick import Runtime
from armor_runtime.service.config import config_from_dict
from armor_runtime.service.loop import virtual_joint_state

pytest.importorskip("mujoco")

from armor_train.demo.course import pose, start_pose  # noqa: E402
from armor_train.sim.scene import Obstacle, Scene  # noqa: E402
from armor_train.sim.simulator import Simulator  # noqa: E402

DT = 1 / 15
GOAL = pose(left_shoulder_roll=0.9, left_elbow_pitch=-0.6, right_shoulder_pitch=-0.4, right_shoulder_roll=-0.2,
            right_elbow_pitch=-0.9)


@pytest.fixture(scope="module")
def dead_end(robot, tof40):
    q0 = start_pose()
    line = q0 + np.linspace(0, 1, 21)[:, None] * (GOAL - q0)
    ball = robot.hand_positions(line)[10, 0]  # the left hand half-way along the straight path
    sim = Simulator(robot, tof40, exo=False)
    sim.set_scene(Scene((Obstacle("sphere", tuple(ball), (1.0, 0.0, 0.0, 0.0), (0.05,)),)))
    return sim, q0


def _drive(sim, robot, model_path, q0, recovery: dict, ticks: int, check_clear=False, refine: dict | None = None):
    """Drive the runtime through the scene; refinement (issue #27) is off unless ``refine`` says, so
    the dead end these tests are about stays one (tests/runtime/test_refine.py drives it on)."""
    rt = Runtime.from_config(config_from_dict({"planner": {"model": str(model_path), "candidates": 6,
                                                           "latent_scale": 0.1}, "recovery": recovery,
                                               "refine": refine or {"enabled": False}}),
                             check_deadline=False)
    hist, last, t_last, q_last = JointHistory(), None, 0.0, q0.copy()
    log = {"contacts": 0, "modes": [], "reached": None, "reasons": []}
    for i in range(ticks):
        t = 10.0 + i * DT
        q = virtual_joint_state(last, t_last, q_last, t)
        hist.add(t, q)
        sim.set_joints(q)
        log["contacts"] += bool(sim.contacts())
        err = np.linalg.norm(robot.hand_positions(q) - robot.hand_positions(GOAL), axis=-1).max()
        if err <= 0.05:
            log["reached"] = i
            break
        depth, valid = sim.tof_depth(np.random.default_rng(i))
        snap = Snapshot(t, depth, valid, np.full(40, t), np.zeros(40), np.zeros(40, bool), i)
        res = rt.tick(snap, hist, GOAL, t, clock=lambda: 0.0)
        cmd = res.command
        if check_clear and not cmd.hold:  # nothing that moves has a pose with SDF <= 0 in its tick's cloud
            _, sdf = exact_costs(robot.sphere_centers(cmd.positions)[None], robot.spheres.radius, res.cloud.points)
            assert sdf[0] > 0, (i, rt.mode)
        log["modes"].append(rt.mode)
        log["reasons"].append(cmd.reason)
        last, t_last, q_last = cmd, t, q
    return rt, log


def test_without_recovery_the_dead_end_holds_for_good(dead_end, robot, model_path):
    sim, q0 = dead_end
    rt, log = _drive(sim, robot, model_path, q0, {"enabled": False}, 45)
    assert log["reached"] is None and set(log["modes"]) == {"hold"}
    assert all(r.startswith("every candidate collides") for r in log["reasons"])


def test_recovery_gets_out_of_the_dead_end_without_touching_anything(dead_end, robot, model_path, caplog):
    sim, q0 = dead_end
    with caplog.at_level(logging.WARNING, logger="armor.control.recovery"):
        # 16 s: with the hand fitted to the real meshes (issue #18) the way out takes longer than the 8 s
        # it took round the smaller estimated hand
        rt, log = _drive(sim, robot, model_path, q0, {"after_s": 0.5}, 240, check_clear=True)
    assert log["reached"] is not None, log["modes"][-10:]
    assert log["contacts"] == 0
    modes = log["modes"]
    first_move = next(i for i, m in enumerate(modes) if m != "hold")
    assert first_move >= int(0.5 / DT) - 1  # it held first, for after_s
    assert "recovery in" in log["reasons"][0]  # and said when it would try a way out
    used = [m for m in modes if m.startswith("recovery:")]
    assert used, modes
    assert any("recovery: " + used[0].split(":")[1] in r.message for r in caplog.records)  # the log names it
    st = rt.status()["recovery"]
    assert st["dead_ends"] >= 1 and sum(st["ticks_by_strategy"].values()) == len(used)


def test_a_safety_rule_still_holds_within_one_tick_during_recovery(dead_end, robot, model_path):
    sim, q0 = dead_end
    rt, log = _drive(sim, robot, model_path, q0, {"after_s": 0.0}, 12)
    assert any(m.startswith("recovery:") for m in log["modes"])
    hist = JointHistory()
    hist.add(20.0, q0)
    depth, valid = sim.tof_depth(np.random.default_rng(0))
    stale = Snapshot(20.0, depth, valid, np.full(40, 20.0), np.zeros(40), np.ones(40, bool), 99)
    cmd = rt.tick(stale, hist, GOAL, 20.0, clock=lambda: 0.0).command
    assert cmd.hold and "sensors stale" in cmd.reason and cmd.positions.shape == (1, 14)
    cmd = rt.tick(stale, hist, GOAL, 20.5, clock=lambda: 0.0).command  # joint state 0.5 s old
    assert cmd.hold and "joint state is" in cmd.reason
    cmd = rt.tick(stale, hist, None, 20.0, clock=lambda: 0.0).command
    assert cmd.hold and cmd.reason == "no goal"


def test_a_new_goal_restarts_the_dead_ends_wait(robot, model_path):
    from armor_runtime.planning.recovery import Recovery

    rec = Recovery(None, None, robot, robot.lower, robot.upper, after_s=0.5)
    assert not rec.due(1.0, GOAL) and not rec.due(1.3, GOAL)
    assert rec.due(1.5, GOAL)
    other = GOAL.copy()
    other[0] += 0.1
    assert not rec.due(1.6, other) and rec.stuck_since == 1.6
    assert rec.due(2.1, other) and rec.episodes == 2
