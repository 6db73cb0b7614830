"""The refinement stage (issue #27): analytic gradients, limits and clearance of what it returns,
a dead end it solves, its time budget, and a runtime with ``[refine]`` off that is the runtime
without the stage."""

import json

import numpy as np
import pytest

from armor_runtime.cli import main
from armor_runtime.planning import costkernel
from armor_runtime.planning.ranker import Ranker, exact_costs
from armor_runtime.planning.refine import RefineConfig, Refiner, clearance_cost, precondition, project

pytest.importorskip("mujoco")

from armor_train.demo.course import pose, start_pose  # noqa: E402

DT = 1 / 15
GOAL = pose(left_shoulder_roll=0.9, left_elbow_pitch=-0.6, right_shoulder_pitch=-0.4, right_shoulder_roll=-0.2,
            right_elbow_pitch=-0.9)


def _ball_cloud(centre, radius=0.05, n=200, seed=0):
    u = np.random.default_rng(seed).standard_normal((n, 3))
    return np.asarray(centre) + radius * u / np.linalg.norm(u, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def scene(robot):
    """The straight line's left hand passes through the middle of a 5 cm ball (test_recovery's dead end)."""
    q0 = start_pose()
    line = q0 + np.linspace(0, 1, 21)[:, None] * (GOAL - q0)
    return q0, _ball_cloud(robot.hand_positions(line)[10, 0])


@pytest.fixture(scope="module")
def refiner(robot):
    ranker = Ranker(robot, "auto", clearance_m=0.02)
    return Refiner(robot, ranker, robot.lower, robot.upper, robot.velocity_limit, DT)


def _line(q0, goal, k=15):
    return q0 + (np.arange(1, k + 1) / k)[:, None] * (goal - q0)


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=pytest.mark.skipif(
    not costkernel.AVAILABLE, reason="numba not installed"))])
def test_the_clearance_gradient_matches_finite_differences(refiner, scene, compiled):
    q0, pts = scene
    x = np.stack([_line(q0, GOAL), _line(q0, GOAL) + 0.05])  # (2, 15, 14): both touch the ball
    cost, grad, low = clearance_cost(refiner.sj, x, pts, 0.05, compiled=compiled)
    assert (cost > 0).all() and (low < 0).any()
    fd = np.zeros_like(x)
    h = 1e-6
    for idx in np.ndindex(x.shape):
        xp, xm = x.copy(), x.copy()
        xp[idx] += h
        xm[idx] -= h
        fd[idx] = (clearance_cost(refiner.sj, xp, pts, 0.05, False, compiled)[0][idx[0]]
                   - clearance_cost(refiner.sj, xm, pts, 0.05, False, compiled)[0][idx[0]]) / (2 * h)
    assert np.abs(grad).max() > 0.1
    np.testing.assert_allclose(grad, fd, atol=1e-6 * np.abs(grad).max() + 1e-8)
    # the moving spheres' smallest SDF is the ranker's (the fixed bodies are far from the ball)
    _, exact = exact_costs(refiner.robot.sphere_centers(x), refiner.robot.spheres.radius, pts)
    np.testing.assert_allclose(low, exact, atol=1e-9)


def test_the_compiled_and_numpy_paths_agree(refiner, scene):
    if not costkernel.AVAILABLE:
        pytest.skip("numba not installed")
    q0, pts = scene
    x = refiner.seeds(q0, GOAL, 15, pts, 0.0)[0]
    a, b = (clearance_cost(refiner.sj, x, pts, 0.05, compiled=c) for c in (False, True))
    for u, v in zip(a, b):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12)


def test_the_preconditioner_is_the_inverse_smoothness_metric():
    k = 6
    kmat = np.eye(k) - np.eye(k, k=-1)  # first difference from a fixed start
    g = np.random.default_rng(1).standard_normal((1, k, 3))
    np.testing.assert_allclose(precondition(g)[0], np.linalg.solve(kmat.T @ kmat, g[0]), atol=1e-12)


def test_projection_keeps_joint_and_velocity_limits(robot):
    rng = np.random.default_rng(2)
    q0 = np.zeros(14)
    x = rng.uniform(-4, 4, (5, 15, 14))
    vstep = robot.velocity_limit * DT
    out = project(x, q0, robot.lower, robot.upper, vstep)
    assert (out >= robot.lower - 1e-12).all() and (out <= robot.upper + 1e-12).all()
    steps = np.diff(np.concatenate([np.broadcast_to(q0, (5, 1, 14)), out], axis=1), axis=1)
    assert (np.abs(steps) <= vstep + 1e-12).all()


def test_the_compiled_projection_is_the_numpy_one(robot, monkeypatch):
    """Joints beyond their limits and steps beyond the velocity limit, both ways: the compiled
    projection clips them exactly as the numpy form does."""
    if not costkernel.AVAILABLE:
        pytest.skip("numba not installed")
    from armor_runtime.planning import refine

    rng = np.random.default_rng(3)
    q0 = rng.uniform(robot.lower - 0.5, robot.upper + 0.5)  # some joints start beyond a limit
    x = q0 + rng.uniform(-4, 4, (6, 15, 14))
    vstep = robot.velocity_limit * DT
    compiled = project(x, q0, robot.lower, robot.upper, vstep)
    monkeypatch.setattr(refine, "AVAILABLE", False)
    plain = project(x, q0, robot.lower, robot.upper, vstep)
    assert np.array_equal(compiled, plain)
    assert not np.array_equal(plain, x)  # the draw did leave the limits
    assert ((q0 < robot.lower) | (q0 > robot.upper)).any()
    strided = np.asfortranarray(x[:, ::-1])  # non-contiguous input, copied first
    assert np.array_equal(project(strided, q0, robot.lower, robot.upper, vstep),
                          project(np.ascontiguousarray(strided), q0, robot.lower, robot.upper, vstep))


def test_every_raw_candidate_collides_and_the_refined_detour_is_clear(refiner, scene, robot):
    """The line and the policy-like candidates (the line with small bulges) all pass through the
    ball; the refined chunk goes round it, keeps the margin by the exact definition and the limits."""
    q0, pts = scene
    rng = np.random.default_rng(3)
    bulge = np.sin(np.pi * np.arange(1, 16) / 15)[None, :, None]
    cands = _line(q0, GOAL)[None] + bulge * rng.normal(0, 0.02, (6, 1, 14))
    raw = refiner.ranker.min_sdf(cands, pts)
    assert (raw <= 0).all()
    res = refiner.refine(q0, GOAL, pts, 0.0, cands, raw)
    assert res.trajectory is not None and res.seed.startswith(("side", "line", "ranked"))
    _, sdf = exact_costs(robot.sphere_centers(res.trajectory)[None], robot.spheres.radius, pts)
    assert sdf[0] > refiner.ranker.clearance
    traj = res.trajectory
    assert (traj >= robot.lower).all() and (traj <= robot.upper).all()
    steps = np.diff(np.vstack([q0, traj]), axis=0)
    assert (np.abs(steps) <= robot.velocity_limit * DT).all()
    # it still heads for the goal: most of the way there in this one chunk
    assert np.linalg.norm(traj[-1] - GOAL) <= 0.5 * np.linalg.norm(q0 - GOAL)
    assert res.moved_rad > 0.01


@pytest.mark.parametrize("seed", range(6))
def test_a_refined_chunk_is_never_within_the_margin_nor_beyond_a_limit(refiner, robot, seed):
    """Random obstacles on random straight lines: whatever the stage returns keeps every limit and
    more than ``clearance_m`` from every point; when nothing is clear it returns nothing."""
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(robot.lower * 0.5, robot.upper * 0.5)
    goal = rng.uniform(robot.lower * 0.5, robot.upper * 0.5)
    hands = robot.hand_positions(_line(q0, goal, 9))
    pts = np.concatenate([_ball_cloud(hands[rng.integers(2, 7), rng.integers(2)], rng.uniform(0.02, 0.1), 80, s)
                          for s in range(3)])
    res = refiner.refine(q0, goal, pts, 0.0)
    if res.trajectory is None:
        return
    traj = res.trajectory
    _, sdf = exact_costs(robot.sphere_centers(traj)[None], robot.spheres.radius, pts)
    assert sdf[0] > refiner.ranker.clearance
    assert (traj >= robot.lower).all() and (traj <= robot.upper).all()
    assert (np.abs(np.diff(np.vstack([q0, traj]), axis=0)) <= robot.velocity_limit * DT).all()


def test_the_stage_stops_within_its_budget_on_a_fake_clock(robot, scene):
    """Every clock reading advances 1 ms (the stage reads it once at its start, once per step and
    twice round its accept test and choice): a 1.5 ms budget allows two steps, not ``iterations``;
    the next call keeps the 1 ms its accept test and choice took and allows one; and
    ``iterations`` caps the steps on a clock that stands still."""
    q0, pts = scene
    ranker = Ranker(robot, "auto", clearance_m=0.02)
    clock_calls = []

    def clock():
        clock_calls.append(1)
        return 1e-3 * len(clock_calls)

    ref = Refiner(robot, ranker, robot.lower, robot.upper, robot.velocity_limit, DT,
                  RefineConfig(iterations=500, budget_ms=1.5))
    res = ref.refine(q0, GOAL, pts, 0.0, clock=clock)
    assert res.stopped == "budget" and res.iterations == 2 and len(clock_calls) == 5
    again = ref.refine(q0, GOAL, pts, 0.0, clock=clock)
    assert again.stopped == "budget" and again.iterations == 1 and len(clock_calls) == 9
    capped = Refiner(robot, ranker, robot.lower, robot.upper, robot.velocity_limit, DT,
                     RefineConfig(iterations=2, budget_ms=1.0)).refine(q0, GOAL, pts, 0.0, clock=lambda: 0.0)
    assert capped.iterations == 2 and capped.stopped == "iterations"


def test_carried_seeds_stay_held_to_the_ends_they_started_from(robot, scene, monkeypatch):
    """A hold hands the unfinished seeds to the next tick; the end term keeps holding each to the
    end it had when first seeded, not to wherever the last tick's steps left it (else every hold
    tick let the carried seeds drift: a demo run followed one that ended farther from the goal
    than the robot stood)."""
    q0, pts = scene
    ranker = Ranker(robot, "auto", clearance_m=0.02)
    ref = Refiner(robot, ranker, robot.lower, robot.upper, robot.velocity_limit, DT,
                  RefineConfig(iterations=1, carried=8, side_m=0.0))  # the line alone: not clear in one step
    seen = []
    optimise = Refiner.optimise

    def spy(self, x, q0, points, clock, t_start=None, goal=None, end=None):
        out = optimise(self, x, q0, points, clock, t_start, goal, end)
        seen.append((x.copy(), end.copy(), out[0].copy()))
        return out

    monkeypatch.setattr(Refiner, "optimise", spy)
    assert ref.refine(q0, GOAL, pts, 0.0).trajectory is None  # one step does not clear the ball
    second = ref.refine(q0, GOAL, pts, 1 / 15)
    (x1, end1, out1), (x2, end2, _) = seen
    carried = [i for i, name in enumerate(second.seeds) if name.startswith("carried")]
    assert carried
    for i in carried:  # each carried seed is one of the first tick's refined seeds, held to that seed's first end
        j = int(np.argmin(np.abs(out1 - x2[i]).max((1, 2))))
        np.testing.assert_allclose(x2[i], out1[j], atol=1e-12)
        np.testing.assert_array_equal(end2[i], end1[j])
        assert np.abs(out1[j, -1] - end1[j]).max() > 1e-6  # the step did move that seed's end
    assert "line" not in second.seeds  # the carried line takes the fresh line's place, not a second slot


def test_the_warm_start_continues_the_last_refined_chunk(refiner, scene):
    q0, pts = scene
    res = refiner.refine(q0, GOAL, pts, 0.0)
    refiner.won(0.0, GOAL, res.trajectory)
    x, names = refiner.seeds(res.trajectory[1], GOAL, 15, pts, 2 * DT)
    assert names[0] == "warm"
    np.testing.assert_allclose(x[0, :13], project(res.trajectory[None, 2:], res.trajectory[1], refiner.lower,
                                                   refiner.upper, refiner.vstep)[0])
    refiner.forget()
    assert "warm" not in refiner.seeds(q0, GOAL, 15, pts, 0.0)[1]


def test_the_runtime_drives_round_the_dead_end_with_refinement(robot, model_path, tof40):
    """test_recovery's scene (every candidate hits the ball) with ``[refine]`` on and recovery off:
    the robot reaches the goal without a contact, nothing it sends comes within the margin of its
    tick's cloud, and status and stage times say refinement did it."""
    from armor_train.sim.scene import Obstacle, Scene
    from armor_train.sim.simulator import Simulator
    from tests.runtime.test_recovery import _drive

    q0 = start_pose()
    ball = robot.hand_positions(_line(q0, GOAL, 21))[10, 0]
    sim = Simulator(robot, tof40, exo=False)
    sim.set_scene(Scene((Obstacle("sphere", tuple(ball), (1.0, 0.0, 0.0, 0.0), (0.05,)),)))
    rt, log = _drive(sim, robot, model_path, q0, {"enabled": False}, 60, check_clear=True, refine={"enabled": True})
    assert log["reached"] is not None and log["contacts"] == 0
    assert "refine" in log["modes"] and rt.refiner.wins >= 1
    status = rt.status()
    assert status["refine"]["wins"] == rt.refiner.wins and status["stages"]["refine"]["n"] == 0  # finish() not called
    assert status["refine"]["last"]["seed"]


def test_with_refine_off_the_replay_commands_are_those_of_the_runtime_without_the_stage(recording, model_path,
                                                                                       tmp_path, capsys,
                                                                                       monkeypatch):
    """``[refine] enabled = false`` sends exactly what a runtime with no refiner sends (the code before
    issue #27), bit for bit, on the replay example; with it on, the dead ends of that replay move."""
    from armor_runtime.planning import tick

    goal = "-1.0,0,0,0,0,0,0,-1.0,0,0,0,0,0,0"
    base = f'[planner]\nmodel = "{model_path}"\ncandidates = 8\nlatent_scale = 0.5\n[safety]\nmax_stale_sensors = 2\n'

    def run(name, extra="", strip=False):
        cfg = tmp_path / f"{name}.toml"
        cfg.write_text(base + extra)
        out = tmp_path / f"{name}.jsonl"
        with monkeypatch.context() as m:
            if strip:  # the runtime as it was: no refiner at all
                orig = tick.Runtime.from_config.__func__

                def no_refiner(cls, *a, **kw):
                    rt = orig(cls, *a, **kw)
                    rt.refiner = None
                    return rt

                m.setattr(tick.Runtime, "from_config", classmethod(no_refiner))
            assert main(["run", "--config", str(cfg), "--replay", str(recording), f"--goal={goal}",
                         "--commands-out", str(out)]) == 0
        capsys.readouterr()
        return out.read_bytes()

    without = run("without", strip=True)
    off = run("off", "[refine]\nenabled = false\n")
    assert off == without
    cmds = [json.loads(x) for x in without.decode().splitlines()]
    assert len(cmds) >= 20


def test_the_choice_prefers_a_chunk_through_space_the_sensors_saw_empty(scene, robot):
    """Several clear detours round the ball (a goal slack that keeps them all): marking where the
    first choice's left hand goes mid-chunk as never seen empty moves the choice to another
    (perception's seen_free says what the sensors saw empty; ``unseen_rad`` weighs it against
    path length)."""
    q0, pts = scene
    ranker = Ranker(robot, "auto", goal_slack=1.0, clearance_m=0.02)
    ref = Refiner(robot, ranker, robot.lower, robot.upper, robot.velocity_limit, DT, RefineConfig(unseen_rad=5.0))
    first = ref.refine(q0, GOAL, pts, 0.0, clock=lambda: 0.0)
    assert first.trajectory is not None and first.clear >= 2
    path = robot.hand_positions(first.trajectory)[4:11, 0]  # the left hand, mid-chunk (the detour)

    def seen(p):  # empty space everywhere except along the first choice's detour
        return np.sqrt(((p[:, None] - path[None]) ** 2).sum(-1)).min(1) > 0.03

    assert ref.refine(q0, GOAL, pts, 0.0, clock=lambda: 0.0, seen=lambda p: np.ones(len(p), bool)).seed == first.seed
    other = ref.refine(q0, GOAL, pts, 0.0, clock=lambda: 0.0, seen=seen)
    assert other.trajectory is not None and other.seed != first.seed
    assert seen(robot.hand_positions(other.trajectory)[4:11, 0]).mean() > seen(path).mean()
    assert ref.ranker.is_clear(ref.ranker.min_sdf(other.trajectory[None], pts))[0]


@pytest.mark.skipif(not costkernel.AVAILABLE, reason="numba not installed")
def test_the_compiled_forward_kinematics_is_the_robots_own(robot):
    """The refiner's compiled FK gives the link poses of ``RobotModel.forward_kinematics``, for any
    batch shape, and a kept buffer changes nothing but where the result lives."""
    q = np.random.default_rng(5).uniform(robot.lower, robot.upper, (3, 7, robot.n_joints))
    rot, trans = robot.forward_kinematics(q)
    bufs: dict = {}
    for _ in range(2):
        r2, t2 = costkernel.forward_kinematics(robot, q, robot.fk_tables(), bufs)
        np.testing.assert_allclose(r2, rot, atol=1e-12)
        np.testing.assert_allclose(t2, trans, atol=1e-12)
    assert len(bufs) == 1


def test_the_pullback_through_the_driven_poses_is_their_chain_rule():
    """``driven_adjoint`` is the transpose of ``driven`` (q_now fixed): for a linear function of the
    driven poses, its gradient at the chunk's steps matches finite differences."""
    from armor_runtime.robot.clearance import driven, driven_adjoint

    rng = np.random.default_rng(2)
    q_now, chunk = rng.normal(size=4), rng.normal(size=(2, 5, 4))
    for sub in (1, 2, 3):
        w = rng.normal(size=driven(q_now, chunk, sub).shape)  # f(x) = sum w * driven(x)

        def f(x, w=w, sub=sub):
            return float((w * driven(q_now, x, sub)).sum())

        fd = np.zeros_like(chunk)
        for idx in np.ndindex(chunk.shape):
            xp, xm = chunk.copy(), chunk.copy()
            xp[idx] += 1e-6
            xm[idx] -= 1e-6
            fd[idx] = (f(xp) - f(xm)) / 2e-6
        np.testing.assert_allclose(driven_adjoint(w, sub), fd, atol=1e-6)


def test_converged_seeds_are_clear_between_their_steps_too(robot):
    """The hinge covers the poses the accept test checks (the steps densified from q0): a seed the
    optimiser calls converged passes the ranker's rule on the same points, even where a fast
    joint's step would carry the hand across the ball between two steps (as it did past the
    demo's posts when only the steps were scored)."""
    ranker = Ranker(robot, "auto", clearance_m=0.02)
    ref = Refiner(robot, ranker, robot.lower, robot.upper, robot.velocity_limit, DT,
                  RefineConfig(iterations=400, budget_ms=1000, voxel_m=0.0))
    q0 = start_pose()
    k = 5  # few, long steps: a whole move in five commands
    line = q0 + (np.arange(1, k + 1) / k)[:, None] * (GOAL - q0)
    fine = q0 + np.linspace(0, 1, 41)[:, None] * (GOAL - q0)
    pts = _ball_cloud(robot.hand_positions(fine)[2, 0], 0.04)  # between q0 and the line's first step
    assert ranker.min_sdf(line[None], pts, q0)[0] <= 0
    x, _, why = ref.optimise(line[None], q0, pts, goal=GOAL)
    assert why == "converged"
    assert ranker.is_clear(ranker.min_sdf(x, pts, q0))[0]


def test_the_hinge_margin_fades_out_near_the_goal(refiner):
    """Far from the goal the hinge keeps ``[ranker] clearance_m + margin_m``; at the goal only the
    ranker's clearance, so a goal a few centimetres from an obstacle can be reached; 0 turns it off."""
    goal = np.zeros(14)
    poses = np.stack([goal + 1.0, goal + 0.05, goal])
    m = refiner.margins(poses, goal)
    c, extra = refiner.ranker.clearance, refiner.cfg.margin_m
    assert m[0] == pytest.approx(c + extra) and m[2] == pytest.approx(c) and c < m[1] < c + extra
    flat = Refiner(refiner.robot, refiner.ranker, refiner.lower, refiner.upper, refiner.vstep / DT, DT,
                   RefineConfig(goal_taper_rad=0.0))
    np.testing.assert_allclose(flat.margins(poses, goal), c + extra)
