"""The compiled ranker kernel against the exact reference: random scenes, points inside spheres, thinning."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armor_runtime.planning import costkernel
from armor_runtime.planning.ranker import FastCost, Ranker, exact_costs

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(not costkernel.AVAILABLE, reason="numba is not installed (the [fast] extra)")


def _scene(robot, rng, n, k, p, inside=0.1):
    """Candidates toward a random goal with bulges; points near the hands, far walls, and a share
    placed inside the robot's spheres at random steps of random candidates (collisions)."""
    span = robot.upper - robot.lower
    q0 = robot.lower + span * rng.uniform(0.3, 0.7, 14)
    goal = np.clip(q0 + rng.normal(0, 0.4, 14), robot.lower, robot.upper)
    s = (np.arange(1, k + 1) / k)[None, :, None]
    q = np.clip(q0 + (goal - q0) * s + rng.normal(0, 0.4, (n, 1, 14)) * np.sin(np.pi * s), robot.lower, robot.upper)
    hands = robot.hand_positions(q0)
    m_in = int(p * inside)
    near = hands[rng.integers(0, 2, p // 2)] + rng.normal(0, 0.15, (p // 2, 3))
    far = rng.uniform([-1.0, -2.0, -1.0], [2.5, 2.0, 1.5], (p - p // 2 - m_in, 3))
    centers = robot.sphere_centers(q)  # (N, k, S, 3)
    pick = (rng.integers(0, n, m_in), rng.integers(0, k, m_in), rng.integers(0, centers.shape[2], m_in))
    r = robot.spheres.radius[pick[2]]
    offs = rng.normal(size=(m_in, 3))
    offs *= (rng.uniform(0, 0.9, m_in) * r / np.linalg.norm(offs, axis=1))[:, None]
    return q, goal, np.vstack([near, far, centers[pick] + offs])


def test_kernel_matches_the_reference_on_random_scenes_including_points_inside_spheres(robot):
    """Issue #15: same argmin on >= 99 % of random scenes, costs within 1e-5 relative."""
    kernel, rng = costkernel.KernelCost(FastCost(robot)), np.random.default_rng(11)
    scenes, same, worst, collided = 120, 0, 0.0, 0
    for i in range(scenes):
        q, _, pts = _scene(robot, rng, 6, 5, 150, inside=0.1 if i % 2 else 0.0)
        ce, me = exact_costs(robot.sphere_centers(q), robot.spheres.radius, pts)
        ck, mk = kernel.costs(q, pts)
        worst = max(worst, float(np.max(np.abs(ck - ce) / ce)))
        np.testing.assert_allclose(mk, me, rtol=0, atol=1e-9)
        same += int(np.argmin(ck) == np.argmin(ce))
        collided += int((me <= 0).any())
    assert worst < 1e-5
    assert same >= 0.99 * scenes
    assert collided >= scenes // 3  # the scenes really do put points inside spheres


def test_warmup_compiles_every_kernel_a_tick_uses():
    """Nothing compiles inside the first tick (1-2 s of numba, a missed deadline on the robot).
    In a fresh interpreter, so that no earlier test has compiled them already."""
    code = ("from armor_runtime.planning import costkernel as ck\n"
            "from armor_runtime.planning.ranker import FastCost\n"
            "from armor_runtime.robot.model import RobotModel\n"
            "ck.KernelCost(FastCost(RobotModel.load())).warmup()\n"
            "k = (ck._kernel_jit, ck._min_sdf_jit, ck._place_jit, ck._point_sdf_jit, ck._zone_view_jit)\n"
            "print([f.__name__ for f in k if not f.signatures])\n")
    path = os.pathsep.join([str(ROOT / "host"), str(ROOT / "training")])
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": path})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_kernel_handles_no_points_and_a_single_point(robot):
    kernel = costkernel.KernelCost(FastCost(robot))
    q = np.zeros((3, 4, 14))
    cost, sdf = kernel.costs(q, np.zeros((0, 3)))
    assert (cost == 0).all() and np.isinf(sdf).all()
    p = np.array([[0.4, 0.3, 0.1]])
    ce, me = exact_costs(robot.sphere_centers(q), robot.spheres.radius, p)
    ck, mk = kernel.costs(q, p)
    np.testing.assert_allclose(ck, ce, rtol=1e-12)
    np.testing.assert_allclose(mk, me, rtol=1e-12)


def test_kernel_far_field_thinning_equals_the_numpy_fast_path(robot):
    """With far_stride > 1 both paths thin the same points with the same weights."""
    fast = FastCost(robot, far_stride=4, far_m=0.5)
    kernel, rng = costkernel.KernelCost(fast), np.random.default_rng(3)
    for _ in range(10):
        q, _, pts = _scene(robot, rng, 8, 15, 600, inside=0.0)
        cf, mf = fast.costs(q, pts)
        ck, mk = kernel.costs(q, pts)
        np.testing.assert_allclose(ck, cf, rtol=1e-5)
        np.testing.assert_allclose(mk, mf, atol=1e-5)


def test_auto_ranker_uses_the_kernel_and_ranks_like_the_reference(robot):
    rng = np.random.default_rng(5)
    auto, exact = Ranker(robot, "auto"), Ranker(robot, "exact")
    assert auto.kind == "kernel"
    for _ in range(10):
        q, goal, pts = _scene(robot, rng, 8, 15, 300)
        a, e = auto.rank(q, pts, goal), exact.rank(q, pts, goal)
        assert a.winner == e.winner
        np.testing.assert_array_equal(a.collided, e.collided)


def test_float32_pruning_never_drops_the_nearest_sphere(robot):
    """The kernel prunes with float32 bounds; points at the sensors' range and beyond (where
    float32 rounds coarsest) and points a hair outside a sphere surface (where the nearest and
    second-nearest group are closest to a tie) still give the reference's SDF to 1e-9 m."""
    kernel, rng = costkernel.KernelCost(FastCost(robot)), np.random.default_rng(21)
    for _ in range(20):
        q, _, _ = _scene(robot, rng, 8, 5, 10)
        centers = robot.sphere_centers(q)
        direction = rng.normal(size=(200, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        far = direction * rng.uniform(3.5, 8.0, (200, 1))
        pick = (rng.integers(0, 8, 200), rng.integers(0, 5, 200), rng.integers(0, centers.shape[2], 200))
        skin = centers[pick] + direction * (robot.spheres.radius[pick[2]] + rng.uniform(1e-6, 2e-3, 200))[:, None]
        pts = np.vstack([far, skin])
        ce, me = exact_costs(centers, robot.spheres.radius, pts)
        ck, mk = kernel.costs(q, pts)
        np.testing.assert_allclose(mk, me, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ck, ce, rtol=1e-9)


def test_min_sdf_equals_the_reference_and_the_cost_path(robot):
    """The clearance-only kernel (executor and recovery checks) gives the reference's smallest
    SDF, in clear scenes and with points inside spheres, for one candidate and for many."""
    kernel, rng = costkernel.KernelCost(FastCost(robot)), np.random.default_rng(17)
    ranker = Ranker(robot, "kernel")
    for i in range(40):
        n = 1 if i % 3 == 0 else 8
        q, _, pts = _scene(robot, rng, n, 15, 300, inside=0.05 if i % 2 else 0.0)
        _, me = exact_costs(robot.sphere_centers(q), robot.spheres.radius, pts)
        np.testing.assert_allclose(kernel.min_sdf(q, pts), me, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ranker.min_sdf(q, pts), kernel.costs(q, pts)[1], rtol=0, atol=1e-9)
    assert np.isinf(kernel.min_sdf(np.zeros((2, 3, 14)), np.zeros((0, 3)))).all()


def test_compiled_self_filter_equals_the_matrix_form(robot):
    """Perception's self-filter: the compiled SDF test gives the matrix form's answer, also with a
    negative margin that switches the smallest spheres off, and for points at sphere centres."""
    rng = np.random.default_rng(4)
    centers = robot.sphere_centers(np.zeros(14))
    radius = robot.spheres.radius
    pts = np.vstack([rng.uniform(-1, 1.5, (2000, 3)), centers[:50]])
    d2 = ((pts[:, None] - centers[None]) ** 2).sum(-1)
    for margin in (0.03, -0.005):
        inflated = radius + margin
        reach2 = np.where(inflated >= 0, inflated**2, -1.0)
        np.testing.assert_array_equal(costkernel.point_sdf(pts, centers, radius) <= margin, (d2 <= reach2).any(1))


def test_point_sdf_without_numba_is_the_matrix_form_and_agrees_with_the_compiled_one(robot, monkeypatch):
    """The runtime installs without the [fast] extra: perception and recovery then take point_sdf's
    numpy branch, which must give what the compiled loop gives."""
    rng = np.random.default_rng(6)
    centers = robot.sphere_centers(rng.uniform(-0.5, 0.5, 14))
    radius = robot.spheres.radius
    pts = np.vstack([rng.uniform(-1, 1.5, (500, 3)), centers[:20]])
    compiled = costkernel.point_sdf(pts, centers, radius)
    monkeypatch.setattr(costkernel, "AVAILABLE", False)
    matrix = costkernel.point_sdf(pts, centers, radius)
    direct = (np.linalg.norm(pts[:, None] - centers[None], axis=-1) - radius).min(1)
    np.testing.assert_allclose(matrix, direct, atol=1e-7)
    np.testing.assert_allclose(compiled, direct, atol=1e-12)
