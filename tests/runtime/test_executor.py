"""The executor: closed-loop pace with the straight-line expert, velocity limits, the chunk's path kept."""

import numpy as np
import pytest

from armor_runtime.core.joints import JointHistory
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning.executor import KINDS, Executor, anchored
from armor_runtime.planning.safety import Safety
from armor_runtime.planning.tick import Runtime
from armor_runtime.service.config import config_from_dict
from armor_runtime.service.loop import virtual_joint_state

DT = 1 / 15
K = 15


def _line(q, goal, k=K):
    return q + (np.arange(1, k + 1) / k)[:, None] * (goal - q)


def _pairs(robot, n, seed=0, sigma=0.4):
    rng = np.random.default_rng(seed)
    span = robot.upper - robot.lower
    out = []
    for _ in range(n):
        q0 = robot.lower + span * rng.uniform(0.35, 0.65, 14)
        out.append((q0, np.clip(q0 + rng.normal(0, sigma, 14), robot.lower, robot.upper)))
    return out


def _run(safety, ex, q0, goal, ticks=45):
    q, out = q0.copy(), []
    for i in range(ticks):
        traj, adopted = ex.shape(_line(q, goal), q, i * DT)
        pos, vel, _ = safety.clamp(traj, q, DT)
        ex.sent(i * DT, pos, vel, adopted)
        q = pos[0].copy()
        out.append(q)
    return np.array(out)


def _reach_index(robot, traj, goal, tol=0.02):
    err = np.linalg.norm(robot.hand_positions(traj) - robot.hand_positions(goal)[None], axis=-1).max(1)
    hit = np.flatnonzero(err <= tol)
    return int(hit[0]) if hit.size else None


def test_retime_reaches_the_goal_within_1_3x_of_the_open_loop_chunk_and_replan_does_not(robot):
    safety = Safety(robot)
    ratios = {"retime": [], "replan": []}
    for q0, goal in _pairs(robot, 12):
        i_open = _reach_index(robot, _line(q0, goal), goal)
        for kind in ratios:
            i = _reach_index(robot, _run(safety, Executor(kind, DT, safety.vmax, K), q0, goal), goal)
            ratios[kind].append(np.inf if i is None else (i + 1) / (i_open + 1))
    assert max(ratios["retime"]) <= 1.3
    assert min(ratios["replan"]) > 1.3  # the crawl the executor removes (the check can fail)


@pytest.mark.parametrize("kind", KINDS)
def test_no_executor_exceeds_the_velocity_limits(robot, kind):
    """A tight limit (5 % of the URDF's) and far goals, so the limits bind on every executor."""
    safety = Safety(robot, velocity_scale=0.05)
    ex = Executor(kind, DT, safety.vmax, K)
    for q0, goal in _pairs(robot, 4, seed=1, sigma=0.8):
        run = _run(safety, ex, q0, goal, ticks=30)
        speed = np.abs(np.diff(np.vstack([q0, run]), axis=0)) / DT
        assert (speed <= safety.vmax * (1 + 1e-9)).all()
        assert (speed >= 0.9 * safety.vmax).any()  # the limit was reached, so it really bound
        ex.stopped()


def test_retime_alone_keeps_the_limits_and_the_chunks_path(robot):
    safety = Safety(robot, velocity_scale=0.2)
    ex = Executor("retime", DT, safety.vmax, K)
    q0, goal = _pairs(robot, 1, seed=2, sigma=0.8)[0]
    chunk = _line(q0, goal)
    fast = safety.vmax * 3.0  # the previous command was fast: the carried speed must still be capped
    out = ex.retime(chunk, q0, fast)
    step = np.abs(np.diff(np.vstack([q0, out]), axis=0))
    assert (step <= safety.vmax * DT * (1 + 1e-9)).all()
    # every point lies on the straight chunk, in order, never beyond its end
    d = goal - q0
    s = (out - q0) @ d / (d @ d)
    np.testing.assert_allclose(q0 + s[:, None] * d, out, atol=1e-9)
    assert np.all(np.diff(s) >= -1e-12) and s.max() <= 1 + 1e-12


def test_retime_stops_at_a_short_chunks_end_however_fast_it_was_going(robot):
    """An emergency-stop chunk (it ends 3 cm of joint travel ahead) is not overrun at speed."""
    safety = Safety(robot)
    ex = Executor("retime", DT, safety.vmax, K)
    q0 = np.zeros(14)
    stop = q0.copy()
    stop[0] = -0.03
    chunk = np.repeat(stop[None], K, 0)
    v = np.zeros(14)
    v[0] = -1.5  # rad/s toward it
    out = ex.retime(chunk, q0, v)
    assert out[:, 0].min() >= -0.03 - 1e-12
    np.testing.assert_allclose(out[-1], stop, atol=1e-9)


def test_ensemble_weights_the_oldest_chunk_most(robot):
    safety = Safety(robot)
    ex = Executor("ensemble", DT, safety.vmax, K, ensemble_m=1.0)
    a = np.zeros((K, 14))
    b = np.ones((K, 14))
    ex.shape(a, np.zeros(14), 0.0)
    out, _ = ex.shape(b, np.zeros(14), DT)
    w_old, w_new = 1.0, np.exp(-1.0)
    np.testing.assert_allclose(out[: K - 1], w_new / (w_old + w_new))  # both chunks cover these steps
    np.testing.assert_allclose(out[K - 1], 1.0)  # only the newest covers the last


def test_commit_keeps_its_chunk_for_commit_steps_then_takes_the_new_one(robot):
    safety = Safety(robot)
    ex = Executor("commit", DT, safety.vmax, K, commit_steps=3)
    first = _line(np.zeros(14), np.full(14, 0.3))
    traj, adopted = ex.shape(first, np.zeros(14), 0.0)
    assert adopted
    pos, vel, _ = safety.clamp(traj, np.zeros(14), DT)
    ex.sent(0.0, pos, vel, adopted)
    other = np.full((K, 14), -0.1)
    for j in (1, 2):
        traj, adopted = ex.shape(other, pos[j - 1], j * DT)
        assert not adopted
        np.testing.assert_allclose(traj[0], pos[j])
    traj, adopted = ex.shape(other, pos[2], 3 * DT)
    assert adopted and traj is not None and np.allclose(traj, other)


def test_runtime_tick_carries_the_executor_and_reaches_the_goal_at_the_chunks_pace(model_path, robot, tof40):
    """Closed loop through Runtime.tick (the analytic fixture policy is the straight-line expert
    for z = 0), the robot an ideal servo at the commands' points: the goal is reached within
    1.3x of one chunk, with the default executor; the old behaviour does not get there."""
    goal = np.zeros(14)
    goal[[0, 7]] = -0.6
    goal[[3, 10]] = -0.5
    q0 = np.zeros(14)
    i_open = _reach_index(robot, _line(q0, goal), goal)
    ticks = {}
    for kind in ("retime", "replan"):
        rt = Runtime.from_config(config_from_dict({"planner": {"model": str(model_path), "candidates": 1},
                                                   "executor": {"kind": kind}}), check_deadline=False)
        hist, q, last, t_last, q_last, poses = JointHistory(), q0.copy(), None, 0.0, q0.copy(), []
        depth = np.zeros((40, 64), np.float32)
        for i in range(40):
            t = 10.0 + i * DT
            q = virtual_joint_state(last, t_last, q_last, t)
            hist.add(t, q)
            poses.append(q)
            snap = Snapshot(t, depth, np.zeros((40, 64), bool), np.full(40, t), np.zeros(40), np.zeros(40, bool), i)
            cmd = rt.tick(snap, hist, goal, t, clock=lambda: 0.0).command
            assert not cmd.hold
            speed = np.abs(np.diff(np.vstack([q, cmd.positions]), axis=0)) / DT
            assert (speed <= rt.safety.vmax * (1 + 1e-9)).all()
            last, t_last, q_last = cmd, t, q
        i_closed = _reach_index(robot, np.array(poses), goal)
        ticks[kind] = np.inf if i_closed is None else i_closed  # poses[i] is the pose after i ticks
        assert rt.status()["executor"] == kind
    assert ticks["retime"] <= 1.3 * (i_open + 1)
    assert ticks["replan"] > 1.3 * (i_open + 1)


def _guessing(q, goal, offset, k=K):
    """A chunk whose first pose is off the current pose sideways by ``offset`` (fading out by its
    end), as the policy's is: it sees no velocity and guesses one (executor.py, ``anchor``)."""
    return _line(q, goal, k) + (1.0 - np.arange(k) / (k - 1))[:, None] * offset


def test_anchoring_keeps_retime_at_the_chunks_pace_when_the_first_pose_is_a_sideways_guess(robot):
    """Without anchoring, retime runs the first segment (the guess) every tick and falls behind
    the open-loop chunk by more than 1.3x; anchored, it keeps the pace and the chunk's last pose."""
    safety = Safety(robot)
    ratios = {True: [], False: []}
    rng = np.random.default_rng(4)
    for q0, goal in _pairs(robot, 8, seed=3):
        side = rng.standard_normal(14)
        way = goal - q0
        side -= (side @ way) / (way @ way) * way
        offset = 0.065 * side / np.linalg.norm(side)  # the shipped policy's first-pose offset (docs/runtime.md)
        i_open = _reach_index(robot, _line(q0, goal), goal)
        for anchor in ratios:
            ex = Executor("retime", DT, safety.vmax, K, anchor=anchor)
            q, out = q0.copy(), []
            for i in range(45):
                traj, adopted = ex.shape(_guessing(q, goal, offset), q, i * DT)
                pos, vel, _ = safety.clamp(traj, q, DT)
                ex.sent(i * DT, pos, vel, adopted)
                q = pos[0].copy()
                out.append(q)
            i = _reach_index(robot, np.array(out), goal)
            ratios[anchor].append(np.inf if i is None else (i + 1) / (i_open + 1))
    assert max(ratios[True]) <= 1.3
    assert np.median(ratios[False]) > 1.3  # the stall anchoring removes (the check can fail)


def test_an_anchored_chunk_starts_at_the_current_pose_and_ends_at_its_own_last_pose():
    rng = np.random.default_rng(5)
    q = rng.standard_normal(14)
    chunk = rng.standard_normal((K, 14))
    out = anchored(chunk, q)
    np.testing.assert_allclose(out[0], q)
    np.testing.assert_allclose(out[-1], chunk[-1])
    # the motion within the chunk is kept but for the offset spread evenly over its steps
    np.testing.assert_allclose(np.diff(out, axis=0) - np.diff(chunk, axis=0),
                               np.repeat(((chunk[0] - q) / (K - 1))[None], K - 1, 0))
