"""The tick: plan, rank, check, command; every hold case with its reason; limits; the planner's latents."""

import logging

import numpy as np
import pytest

from armor_runtime.core.joints import JointHistory
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning.safety import Safety
from armor_runtime.planning.tick import Runtime
from armor_runtime.robot.model import ARM_JOINTS
from armor_runtime.service.config import config_from_dict
from armor_runtime.service.loop import virtual_joint_state

GOAL = np.zeros(14)
GOAL[[0, 7]] = -1.0  # both shoulders pitch forward: the hands travel from x = 0 to x = 0.41 m


def _wall_snapshot(robot, tof40, x, t=10.0, stale=0):
    """Every zone that sees the plane x = const (in front of the robot) reports it, at the zero pose."""
    q = np.zeros(14)
    r, tr = tof40.sensor_poses(robot, q)
    rays = np.stack([s.optics.ray_directions() for s in tof40.sensors])
    dirs = np.einsum("mij,mzj->mzi", r, rays)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (x - tr[:, 0])[:, None] / dirs[..., 0]
    valid = np.isfinite(lam) & (lam > 0.02) & (lam < 4.0)
    st = np.zeros(40, bool)
    st[:stale] = True
    ft = np.full(40, t - 0.03)
    return Snapshot(t, np.where(valid, lam, 0).astype(np.float32), valid, ft, t - ft, st, seq=3)


@pytest.fixture(scope="module")
def runtime(model_path):
    cfg = config_from_dict({"planner": {"model": str(model_path), "candidates": 6, "latent_scale": 0.5},
                            "safety": {"max_stale_sensors": 4}})
    return Runtime.from_config(cfg)


def _frozen() -> float:
    """A clock that never advances: these tests are about decisions, not speed (bench_tick is)."""
    return 0.0


def _history(t=10.0):
    q = np.zeros(14)
    h = JointHistory()
    h.add(t - 0.5, q)
    h.add(t, q)
    return h


def test_moves_toward_the_goal_past_a_far_wall(runtime, robot, tof40):
    snap = _wall_snapshot(robot, tof40, 1.5)
    res = runtime.tick(snap, _history(), GOAL, now=10.0, clock=_frozen)
    cmd = res.command
    assert not cmd.hold and cmd.reason == "" and cmd.t_plan == snap.t
    assert cmd.positions.shape == (15, 14) and 0 <= cmd.candidate < 6
    assert len(res.cloud) > 100 and res.ranking.winner == cmd.candidate
    np.testing.assert_allclose(cmd.positions[-1], GOAL, atol=1e-5)  # the fixture's chunks end at the goal
    assert np.all(np.abs(cmd.velocities) <= robot.velocity_limit + 1e-9)
    assert set(res.times) == {"assemble", "perceive", "infer", "rank"}
    assert runtime.tick(snap, _history(), GOAL, now=10.0).times["rank"] > 0  # a real clock times stages
    assert cmd.to_json(ARM_JOINTS)["joint_names"][0] == "left_shoulder_pitch_joint"


def _hold_case(name, runtime, robot, tof40):
    snap = _wall_snapshot(robot, tof40, 1.5)
    hist, goal, now, clock = _history(), GOAL, 10.0, None
    if name == "no joint state":
        hist = JointHistory()
    elif name == "old joint state":
        now = 11.0
    elif name == "no goal":
        goal = None
    elif name == "goal not finite":
        goal = np.full(14, np.nan)
    elif name == "goal outside limits":
        goal = GOAL.copy()
        goal[3] = 5.0
    elif name == "too many stale sensors":
        snap = _wall_snapshot(robot, tof40, 1.5, stale=5)
    elif name == "every candidate collides":
        snap = _wall_snapshot(robot, tof40, 0.25)  # the hands must pass through it
    elif name == "missed deadline":
        ticks = iter(np.arange(0, 10, 0.05))
        clock = lambda: float(next(ticks))  # noqa: E731 - a clock 50 ms per reading
    return runtime.tick(snap, hist, goal, now, clock=clock or _frozen)


@pytest.mark.parametrize("name, words", [
    ("no joint state", "no joint state"), ("old joint state", "joint state is 1.000 s old"),
    ("no goal", "no goal"), ("goal not finite", "finite"), ("goal outside limits", "left_elbow_pitch_joint"),
    ("too many stale sensors", "5 sensors stale (limit 4)"), ("every candidate collides", "every candidate collides"),
    ("missed deadline", "deadline 66.7 ms"),
])
def test_each_hold_case_holds_with_its_reason_logged(runtime, robot, tof40, caplog, name, words):
    caplog.set_level(logging.WARNING, "armor.control")
    runtime.last_hold_reason = ""
    holds = runtime.holds
    cmd = _hold_case(name, runtime, robot, tof40).command
    assert cmd.hold and words in cmd.reason and runtime.holds == holds + 1
    assert f"hold: {cmd.reason}" in caplog.text
    assert np.all(cmd.velocities == 0) and cmd.candidate == -1
    if name == "no joint state":
        assert cmd.positions.shape == (0, 14)
    else:
        np.testing.assert_array_equal(cmd.positions, np.zeros((1, 14)))  # the current pose


def test_a_wall_closer_than_the_clearance_margin_is_a_dead_end_that_says_so(model_path, robot, tof40):
    """``[ranker] clearance_m``: candidates that pass a wall but come within the margin do not
    move the robot; the hold reason names the margin (the same wall without one is passed)."""
    snap = _wall_snapshot(robot, tof40, 0.6)  # the hands stop at x = 0.41 m: clear, by less than 0.3 m

    def tick(margin):
        cfg = config_from_dict({"planner": {"model": str(model_path), "candidates": 6, "latent_scale": 0.5},
                                "ranker": {"clearance_m": margin}, "refine": {"enabled": False}})  # the hold itself
        return Runtime.from_config(cfg).tick(snap, _history(), GOAL, 10.0, clock=_frozen)

    near = tick(0.3)
    assert near.command.hold and near.command.reason.startswith("every candidate collides or comes within 0.300 m")
    assert (near.ranking.min_sdf > 0).all() and not near.ranking.collided.any()
    far = tick(0.0)
    assert not far.command.hold and far.ranking.winner is not None


def test_a_dead_end_that_also_misses_its_deadline_counts_one_hold(runtime, robot, tof40):
    """One tick sends one command: a dead end's hold replaced by the deadline's hold is one hold, not two
    (the demo's hold share and the service status count commands sent)."""
    snap = _wall_snapshot(robot, tof40, 0.25)  # every candidate collides
    ticks = iter(np.arange(0, 10, 0.05))
    holds = runtime.holds
    cmd = runtime.tick(snap, _history(), GOAL, 10.0, clock=lambda: float(next(ticks))).command
    assert cmd.hold and "deadline" in cmd.reason
    assert runtime.holds == holds + 1


def test_commands_are_clamped_to_joint_and_velocity_limits(robot):
    safety = Safety(robot, velocity_scale=0.5, joint_margin_rad=0.1)
    traj = np.zeros((5, 14))
    traj[:, 3] = 10.0  # far beyond the elbow's upper limit
    traj[:, 0] = np.linspace(-0.1, -3.0, 5)  # and faster than the shoulder may go
    pos, vel, clamped = safety.clamp(traj, np.zeros(14), dt=1 / 15)
    assert clamped
    assert pos[:, 3].max() <= robot.upper[3] - 0.1 + 1e-12
    assert np.all(np.abs(vel) <= 0.5 * robot.velocity_limit + 1e-9)
    np.testing.assert_allclose(pos[0, 0], -0.1)  # within the step limit: unchanged
    np.testing.assert_allclose(np.diff(pos[:, 3]) * 15, 0.5 * robot.velocity_limit[3])  # ramps at the limit
    ok, _, unchanged = safety.clamp(np.zeros((3, 14)), np.zeros(14), 1 / 15)
    assert not unchanged and np.all(ok == 0)


def test_latents_start_at_zero_and_are_seeded_by_the_snapshot(runtime):
    p = runtime.planner
    z = p.latents(5)
    assert z.shape == (6, 4) and np.all(z[0] == 0) and np.abs(z[1:]).sum() > 0
    np.testing.assert_array_equal(z, p.latents(5))
    assert not np.array_equal(z, p.latents(6))


def test_virtual_servo_follows_a_command(runtime, robot, tof40):
    cmd = runtime.tick(_wall_snapshot(robot, tof40, 1.5), _history(), GOAL, now=10.0, clock=_frozen).command
    q0 = np.zeros(14)
    np.testing.assert_allclose(virtual_joint_state(cmd, 1.0, q0, 1.0), q0)
    np.testing.assert_allclose(virtual_joint_state(cmd, 1.0, q0, 1.0 + 2 * cmd.dt), cmd.positions[1])
    np.testing.assert_allclose(virtual_joint_state(cmd, 1.0, q0, 99.0), cmd.positions[-1])


@pytest.mark.parametrize("seen", [False, True])
def test_a_policy_that_returns_nan_never_moves_the_robot(model_path, robot, tof40, monkeypatch, seen):
    """A model exported wrongly can return NaN for some inputs (one did, for views with nothing near).
    A NaN candidate is never chosen; when every candidate is NaN the tick holds and says why, and
    whatever is about to be sent is checked to be finite first."""
    cfg = config_from_dict({"planner": {"model": str(model_path), "candidates": 6, "latent_scale": 0.5}})
    rt = Runtime.from_config(cfg)
    plan = rt.planner.plan
    snap = _wall_snapshot(robot, tof40, 1.5)
    if not seen:
        snap = Snapshot(snap.t, np.zeros_like(snap.depth_m), np.zeros_like(snap.valid), snap.frame_time,
                        snap.age_s, snap.stale, seq=snap.seq)

    def some_nan(q, goal, s):
        c = plan(q, goal, s)
        c[:-1, 4, 2] = np.nan
        return c

    monkeypatch.setattr(rt.planner, "plan", some_nan)
    res = rt.tick(snap, _history(), GOAL, now=10.0, clock=_frozen)
    assert not res.command.hold and res.command.candidate == 5 and np.isfinite(res.command.positions).all()

    monkeypatch.setattr(rt.planner, "plan", lambda q, goal, s: np.full_like(plan(q, goal, s), np.nan))
    res = rt.tick(snap, _history(), GOAL, now=10.0, clock=_frozen)
    assert res.command.hold and "non-finite joint values for all 6 candidates" in res.command.reason
    assert np.isfinite(res.command.positions).all() and res.refined is None

    # the gate every sent trajectory passes (plan, refinement, recovery), fed one directly
    cmd = rt._move(np.full((15, 14), np.nan), 0, snap.t, np.zeros(14), res.cloud, "plan")
    assert cmd.hold and cmd.reason == "the trajectory to send has non-finite joint values"
    assert np.isfinite(cmd.positions).all()
