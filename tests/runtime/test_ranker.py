"""The ranker: the cost's definition, the fast path against the exact reference, the selection rule."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armor_runtime.planning.ranker import FastCost, Ranker, exact_costs, select


def _candidates(robot, rng, n, k, spread=0.4):
    """Random candidate chunks: from a start pose toward a goal with z-like bulges."""
    span = robot.upper - robot.lower
    q0 = robot.lower + span * rng.uniform(0.3, 0.7, 14)
    goal = np.clip(q0 + rng.normal(0, 0.4, 14), robot.lower, robot.upper)
    s = (np.arange(1, k + 1) / k)[None, :, None]
    bulge = rng.normal(0, spread, (n, 1, 14)) * np.sin(np.pi * s)
    return np.clip(q0 + (goal - q0) * s + bulge, robot.lower, robot.upper), q0, goal


def _scene(robot, rng, q0, p):
    """Points mostly near the arms' reach (obstacles), some far (walls)."""
    hands = robot.hand_positions(q0)
    near = hands[rng.integers(0, 2, p // 2)] + rng.normal(0, 0.15, (p // 2, 3))
    far = rng.uniform([-1.0, -2.0, -1.0], [2.5, 2.0, 1.5], (p - p // 2, 3))
    return np.vstack([near, far])


def test_fixed_bodies_are_exactly_those_no_arm_joint_moves(robot):
    moving = robot.moving_links()
    names = {n for n, m in zip(robot.link_names, moving) if m}
    assert "torso_link" not in names and "head_yaw_link" not in names and "left_thigh_yaw_link" not in names
    assert {"left_upper_arm_pitch_link", "right_end_effector_link", "left_hand_pitch_link"} <= names
    c0 = robot.sphere_centers(np.zeros(14))
    c1 = robot.sphere_centers(np.full(14, 0.4))
    still = np.all(np.isclose(c0, c1), axis=1)
    fixed = ~moving[robot.spheres.link]
    assert still[fixed].all()  # what the fast ranker computes once really never moves
    held = {"torso_link", "base_link"} | {n for n in robot.link_names if n.startswith(("waist_", "head_"))
                                           or "_thigh_" in n}
    assert not still[~fixed].all()
    assert fixed.sum() == sum(robot.link_names[i] in held for i in robot.spheres.link) > 0  # torso, pelvis, ...


def test_exact_cost_follows_the_definition_on_a_hand_computed_case():
    centers = np.array([[[[0.0, 0, 0], [1.0, 0, 0]]], [[[0.0, 0, 5.0], [1.0, 0, 5.0]]]])  # N=2, k=1, S=2
    radius = np.array([0.1, 0.2])
    points = np.array([[0.0, 0.5, 0], [1.0, 0.0, 0.1]])
    cost, min_sdf = exact_costs(centers, radius, points, eps=1e-3)
    # candidate 0: point 0 is 0.4 from sphere 0; point 1 is inside sphere 1 (sdf -0.1 -> clamped 1 mm)
    assert cost[0] == pytest.approx(1 / 0.4 + 1 / 1e-3)
    assert min_sdf[0] == pytest.approx(-0.1)
    d0 = min(np.hypot(0.5, 5.0) - 0.1, np.linalg.norm([1.0, 0.5, -5.0]) - 0.2)
    d1 = min(np.linalg.norm([1.0, 0, -4.9]) - 0.1, 4.9 - 0.2)
    assert cost[1] == pytest.approx(1 / d0 + 1 / d1)


def test_fast_and_exact_agree_on_random_scenes(robot):
    """The acceptance check of issue #7: the same winner on at least 99 % of random scenes."""
    fast, rng = FastCost(robot), np.random.default_rng(7)
    thin = FastCost(robot, far_stride=4, far_m=0.5)  # the optional far-field approximation
    scenes, same, same_thin, worst = 150, 0, 0, 0.0
    for _ in range(scenes):
        n, k, p = 8, 6, int(rng.integers(20, 300))
        q, q0, goal = _candidates(robot, rng, n, k)
        pts = _scene(robot, rng, q0, p)
        ce, se = exact_costs(robot.sphere_centers(q), robot.spheres.radius, pts)
        cf, sf = fast.costs(q, pts)
        worst = max(worst, float(np.max(np.abs(cf - ce) / ce)))
        assert np.array_equal(se <= 0, sf <= 0)
        we = select(ce, se, q[:, -1], goal, 0.1)[0]
        wf = select(cf, sf, q[:, -1], goal, 0.1)[0]
        same += we == wf
        ct, st_ = thin.costs(q, pts)
        same_thin += we == select(ct, st_, q[:, -1], goal, 0.1)[0]
    rate, rate_thin = same / scenes, same_thin / scenes
    print(f"fast/exact winner agreement {rate:.1%} over {scenes} scenes, worst relative cost error {worst:.2e}; "
          f"with far-field thinning {rate_thin:.1%}")
    assert rate >= 0.99 and rate_thin >= 0.99
    assert worst < 1e-4


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 5), k=st.integers(1, 4), p=st.integers(0, 40))
def test_fast_costs_equal_exact_costs(robot, seed, n, k, p):
    rng = np.random.default_rng(seed)
    q, q0, _ = _candidates(robot, rng, n, k, spread=1.0)
    pts = _scene(robot, rng, q0, p) if p else np.zeros((0, 3))
    ce, se = exact_costs(robot.sphere_centers(q), robot.spheres.radius, pts)
    cf, sf = FastCost(robot).costs(q, pts)
    np.testing.assert_allclose(cf, ce, rtol=5e-5)
    np.testing.assert_allclose(np.minimum(sf, 10), np.minimum(se, 10), atol=2e-5)


def test_pruning_skips_most_pairs_on_a_realistic_scene(robot):
    rng = np.random.default_rng(3)
    q, q0, _ = _candidates(robot, rng, 16, 15)
    pts = _scene(robot, rng, q0, 600)
    fast = FastCost(robot)
    fast.costs(q, pts)
    assert fast.last_pairs < 0.5 * 16 * 15 * 600 * len(robot.spheres.radius)


def _line_candidates(robot, q0, offsets, k=10):
    """Candidates that move the left shoulder pitch by the same amount and differ by a constant
    offset of the left shoulder roll (arm swung out by different amounts)."""
    q = np.repeat(q0[None, None, :], len(offsets), 0).repeat(k, 1).copy()
    q[:, :, 0] += np.linspace(0, -0.6, k)[None, :]
    q[:, :, 1] += np.asarray(offsets)[:, None]
    return np.clip(q, robot.lower, robot.upper)


@pytest.mark.parametrize("kind", ["fast", "exact"])
def test_picks_the_candidate_farthest_from_a_constructed_obstacle(robot, kind):
    q0 = np.zeros(14)
    q = _line_candidates(robot, q0, [0.0, 0.25, 0.5])
    # a blob of points where candidate 0's left hand passes mid-way
    hand_mid = robot.hand_positions(q[0, 5])[0]
    pts = hand_mid + np.random.default_rng(0).normal(0, 0.01, (40, 3)) + np.array([0, 0, 0.12])
    r = Ranker(robot, kind, goal_slack=1.0).rank(q, pts, q[0, -1])
    exact, _ = exact_costs(robot.sphere_centers(q), robot.spheres.radius, pts)
    assert r.winner == int(np.argmin(exact))
    assert r.winner == 2  # the one swung farthest out


@pytest.mark.parametrize("kind", ["fast", "exact"])
def test_a_colliding_candidate_never_wins_even_when_cheaper(robot, kind):
    q0 = np.zeros(14)
    q = _line_candidates(robot, q0, [0.0, 0.4])
    hand = robot.hand_positions(q[0, 5])[0]
    # one point inside candidate 0's hand: a collision, but a single clamped term ...
    pts = [hand]
    # ... while candidate 1 passes many points at 3-6 cm all along its way: more cost in total
    centers = robot.sphere_centers(q[1])  # (k, S, 3)
    for t in range(q.shape[1]):
        c = centers[t, robot.spheres.link == robot.link_index("left_end_effector_link")][0]
        pts += [c + np.array([0, 0, 0.12])] * 60
    pts = np.array(pts)
    ranker = Ranker(robot, kind, goal_slack=10.0)
    cost, min_sdf = ranker.costs(q, pts)
    assert min_sdf[0] <= 0 < min_sdf[1]
    assert cost[0] < cost[1], "the scene must make the colliding candidate the cheaper one"
    r = ranker.rank(q, pts, q[0, -1])
    assert r.collided.tolist() == [True, False] and r.winner == 1


def test_every_candidate_colliding_gives_no_winner(robot):
    q = _line_candidates(robot, np.zeros(14), [0.0, 0.1])
    hands = robot.hand_positions(q[:, 4])[:, 0]  # both candidates' left hands at step 4
    r = Ranker(robot).rank(q, hands, q[0, -1])
    assert r.winner is None and r.collided.all() and not r.eligible.any()


def test_a_clearance_margin_passes_over_candidates_that_come_too_close(robot):
    """``[ranker] clearance_m``: a candidate clear by less than the margin never wins, and
    when none clears it there is no winner, although nothing is a collision."""
    q = _line_candidates(robot, np.zeros(14), [0.0, 0.4])
    hand = robot.hand_positions(q[0, 5])[0]
    out = hand - robot.hand_positions(q[0, 5])[1]
    out /= np.linalg.norm(out)  # away from the other hand: outward from the body
    lo, hi = 0.0, 0.5  # bisect the distance along it at which candidate 0 clears the point by 5 mm
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        sdf = exact_costs(robot.sphere_centers(q[:1]), robot.spheres.radius, (hand + mid * out)[None])[1][0]
        lo, hi = (mid, hi) if sdf < 0.005 else (lo, mid)
    pts = (hand + hi * out)[None]
    plain = Ranker(robot, "exact", goal_slack=0.1)
    _, min_sdf = plain.costs(q, pts)
    assert 0 < min_sdf[0] < 0.01 < min_sdf[1]
    goal = q[0, -1]
    assert plain.rank(q, pts, goal).winner == 0  # the only one that reaches the goal, clear by 5 mm
    r1 = Ranker(robot, "exact", goal_slack=0.1, clearance_m=0.01).rank(q, pts, goal)
    assert r1.winner == 1 and r1.eligible.tolist() == [False, True]
    r2 = Ranker(robot, "exact", goal_slack=0.1, clearance_m=0.5).rank(q, pts, goal)
    assert r2.winner is None and not r2.collided.any()


def test_goal_filter_prefers_candidates_that_still_reach_the_goal():
    cost = np.array([5.0, 1.0, 3.0])
    min_sdf = np.array([0.1, 0.1, 0.1])
    goal = np.zeros(14)
    final = np.zeros((3, 14))
    final[1, 0] = 0.5  # the cheapest one ends 0.5 rad from the goal
    final[2, 0] = 0.05
    winner, eligible, err = select(cost, min_sdf, final, goal, goal_slack=0.1)
    assert eligible.tolist() == [True, False, True] and winner == 2
    assert select(cost, min_sdf, final, goal, goal_slack=1.0)[0] == 1
    assert err[1] == pytest.approx(0.5)


def test_no_points_means_zero_cost_and_the_first_candidate(robot):
    q = _line_candidates(robot, np.zeros(14), [0.0, 0.2, 0.3])
    r = Ranker(robot).rank(q, np.zeros((0, 3)), q[0, -1])
    assert r.cost.tolist() == [0.0, 0.0, 0.0] and r.winner == 0


def test_without_numba_auto_falls_back_to_numpy_and_kernel_is_refused_in_one_line(robot, model_path, monkeypatch):
    from armor_runtime.core.errors import InputError
    from armor_runtime.planning import costkernel
    from armor_runtime.planning.tick import Runtime
    from armor_runtime.service.config import config_from_dict

    monkeypatch.setattr(costkernel, "AVAILABLE", False)
    assert Ranker(robot, "auto").kind == "fast"
    with pytest.raises(InputError) as e:
        Runtime.from_config(config_from_dict({"planner": {"model": str(model_path)}, "ranker": {"kind": "kernel"}},
                                             "/etc/armor/armor.toml"))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("/etc/armor/armor.toml: [ranker]") and "numba" in msg


def test_stages_built_from_a_robot_without_spheres_raise_the_same_contract_error(robot, tof40):
    """One rule (core/errors.py): a stage given a robot model that lacks its spheres is a bug in the
    composition, a ContractError, the same from the ranker, perception and the robot model itself."""
    from armor_runtime.core.errors import ContractError, InputError
    from armor_runtime.planning.perception import Perception
    from armor_runtime.robot.model import RobotModel

    bare = RobotModel.load(robot.urdf_path, None)
    for build in (lambda: Ranker(bare), lambda: Perception(bare, tof40), lambda: bare.sphere_centers(np.zeros(14))):
        with pytest.raises(ContractError, match="sphere") as e:
            build()
        assert not isinstance(e.value, InputError)


@pytest.mark.parametrize("kind", ["fast", "exact"])
@pytest.mark.parametrize("seen", [False, True])
def test_a_non_finite_candidate_never_wins(robot, kind, seen):
    """NaN compares false with every margin: with nothing seen (SDF +inf) a NaN chunk from a broken
    model was clear, and as the cheapest it won. It must rank as colliding, there and in min_sdf."""
    q = _line_candidates(robot, np.zeros(14), [0.0, 0.2, 0.3])
    q[0, 7, 3] = np.nan
    q[1, 2, 0] = np.inf
    pts = np.array([[3.0, 0.0, 0.0]]) if seen else np.zeros((0, 3))
    ranker = Ranker(robot, kind, goal_slack=1.0)
    r = ranker.rank(q, pts, q[2, -1], q_now=np.zeros(14))
    assert r.winner == 2 and r.min_sdf[:2].tolist() == [-np.inf, -np.inf]
    assert ranker.min_sdf(q, pts, np.zeros(14))[:2].tolist() == [-np.inf, -np.inf]
    assert not ranker.is_clear(ranker.min_sdf(q[:1], pts))[0]
    q[2, 0, 0] = np.nan
    assert ranker.rank(q, pts, q[2, -1]).winner is None
