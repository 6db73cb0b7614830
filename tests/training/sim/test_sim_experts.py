"""The three expert strategies, checked with the clearance rule and MuJoCo's ground-truth geometry."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armor_runtime.robot import clearance
from armor_train.motions.generator import MotionGenerator
from armor_train.sim.experts import NOISE_ALLOWANCE_M, Expert, ExpertConfig, brake_profile, densify
from armor_train.strategies import AVOIDANCE, ESTOP, FREE


@pytest.fixture(scope="module")
def expert(sim_noexo):
    return Expert(sim_noexo)


@pytest.fixture(scope="module")
def gen(sim_noexo):
    return MotionGenerator(sim_noexo.robot, sim_noexo.self_collisions)


def _sample(expert, gen, strategy, seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        m = gen.generate(rng, 3.0)
        s = int(rng.integers(0, len(m) - 15))
        ex = expert.make(strategy, m[s:s + 16], rng)
        if ex is not None:
            expert.last_window = m[s:s + 16]
            return ex
    pytest.fail(f"no {strategy} sample for seed {seed}")


FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _rule(robot, scene, path, substeps):
    """The clearance rule's distance per densified pose and obstacle (armor_runtime.robot.clearance)."""
    return clearance.sphere_gaps(robot, densify(path, substeps), [o.signed_distance for o in scene.obstacles])


@FAST
@given(seed=st.integers(0, 2**32 - 1))
def test_avoidance_path_never_touches_and_obstacles_are_near(expert, gen, seed):
    """Generator v5: every expert is clear by the runtime's margin plus the noise allowance under the
    one clearance rule (sphere model, true primitives), every obstacle within TIGHT_M beyond that, and
    MuJoCo (the URDF geometry the spheres cover) finds no contact anywhere."""
    ex = _sample(expert, gen, AVOIDANCE, seed)
    cfg = expert.cfg
    sim = expert.sim
    robot = sim.robot
    assert cfg.clearance_min == pytest.approx(clearance.MARGIN_M + NOISE_ALLOWANCE_M)
    assert 1 <= len(ex.scene) <= cfg.max_obstacles
    assert ex.actions.shape == (cfg.chunk, 14)
    np.testing.assert_array_equal(ex.actions[-1], ex.goal)
    sim.set_scene(ex.scene)
    worst = np.full(len(ex.scene), np.inf)
    for actions, clear in zip((ex.actions, *ex.alternatives), (ex.clearance, *ex.alt_clearance)):
        np.testing.assert_array_equal(actions[-1], ex.goal)  # every mode: same start, same goal
        path = np.concatenate([ex.qpos[None], actions])
        fine = densify(path, 12)  # 6x finer than the rule
        for q in fine[::3]:  # MuJoCo reports no contact anywhere, torso and legs included
            sim.set_joints(q)
            assert sim.contacts() == []
        d = _rule(robot, ex.scene, path, 12)  # (T, O)
        assert d.min() >= cfg.clearance_min - 0.004  # between the rule's check points
        # the spheres cover the URDF geometry to within about a centimetre (docs/robot.md): the URDF
        # keeps at least the runtime's margin too
        assert sim.obstacle_distances(fine, 1.0).min() >= clearance.MARGIN_M
        worst = np.minimum(worst, _rule(robot, ex.scene, path, cfg.substeps).min(0))
        assert clear == pytest.approx(_rule(robot, ex.scene, path, cfg.substeps).min())
        assert clearance.is_clear(clear, cfg.clearance_min - 1e-9)
        v = np.abs(np.diff(path, axis=0)) * 15
        assert np.all(v <= sim.robot.velocity_limit * cfg.speed_limit + 1e-9)
    clutter = worst[1:] if ex.blocker == 0 else worst
    assert np.all(clutter <= cfg.clearance_max + 0.003 + 1e-6)  # tight: every obstacle is near the paths
    s = np.linspace(0, 1, cfg.chunk + 1)[:, None]
    straight = _rule(robot, ex.scene, ex.qpos + s * (ex.goal - ex.qpos), cfg.substeps)
    assert ex.straight_clearance == pytest.approx(straight.min())
    if ex.blocker == 0:  # the blocker lies across the straight line; the experts go round it
        assert straight[:, 0].min() < 0


@FAST
@given(seed=st.integers(0, 2**32 - 1))
def test_estop_goal_inside_obstacle_and_stops_short(expert, gen, seed):
    ex = _sample(expert, gen, ESTOP, seed)
    sim = expert.sim
    robot = sim.robot
    assert len(ex.scene) == 1
    hands_goal = robot.hand_positions(ex.goal)
    assert np.min(ex.scene.signed_distance(hands_goal)) < 0  # the goal's hand is inside the obstacle
    sim.set_scene(ex.scene)
    executed = np.concatenate([ex.qpos[None], ex.actions])
    d = _rule(robot, ex.scene, executed, 8).min(1)
    assert d.min() >= expert.cfg.estop_margin - 0.005  # the executed stop keeps the margin
    assert clearance.is_clear(d.min(), clearance.MARGIN_M)  # ... which the runtime's rule admits
    sim.set_joints(ex.actions[-1])
    assert sim.contacts() == []
    # it follows the motion and comes to rest at the last pose before the margin is crossed
    cfg = expert.cfg
    dense = densify(expert.last_window, cfg.substeps)
    dist = _rule(robot, ex.scene, expert.last_window, cfg.substeps)[:, 0]
    stop = int(np.flatnonzero(dist < cfg.estop_margin)[0]) - 1  # the goal is inside: some pose crosses
    assert stop < len(dense) - 1
    steps = np.arange(1, cfg.chunk + 1) * cfg.substeps
    nominal = np.flatnonzero(steps <= stop - cfg.substeps * cfg.brake_steps / 2)
    np.testing.assert_allclose(ex.actions[nominal], expert.last_window[1:][nominal])  # on the motion, on time
    if stop / cfg.substeps + cfg.brake_steps / 2 <= cfg.chunk:  # enough time to brake inside the chunk
        np.testing.assert_allclose(ex.actions[-1], dense[stop])


@pytest.mark.parametrize("u_stop", [0.5, 3.0, 17.0, 37.0, 59.0])
def test_brake_profile(u_stop):
    u = brake_profile(15, 4, u_stop, 3.0)
    steps = np.diff(np.concatenate([[0], u]))
    assert np.all(steps >= -1e-12) and u.max() <= u_stop + 1e-12
    assert np.all(steps <= 4 + 1e-9)  # never faster than the motion
    if u_stop / 4 + 1.5 <= 15:
        assert u[-1] == pytest.approx(u_stop)
        last = np.flatnonzero(steps > 1e-12)[-1]
        assert steps[last] < 4  # decelerated into the stop, not cut off at full speed


@pytest.mark.parametrize("seed", range(5))
def test_free_motion_is_empty_and_linear(expert, gen, seed):
    ex = _sample(expert, gen, FREE, seed)
    assert len(ex.scene) == 0 and ex.scene.to_json() == '{"version":1,"obstacles":[]}'
    np.testing.assert_allclose(ex.actions[-1], ex.goal)
    full = np.concatenate([ex.qpos[None], ex.actions])
    np.testing.assert_allclose(np.diff(full, 2, axis=0), 0, atol=1e-12)
    assert np.isinf(ex.clearance)


def test_same_seed_same_sample(expert, gen):
    a = _sample(expert, gen, AVOIDANCE, 123)
    b = _sample(expert, gen, AVOIDANCE, 123)
    assert a.scene.to_json() == b.scene.to_json()
    np.testing.assert_array_equal(a.actions, b.actions)


def test_config_is_validated():
    with pytest.raises(ValueError):
        ExpertConfig(clearance_min=0.05, clearance_max=0.02)


def test_blocked_multimodal_scenes(sim_noexo, gen):
    """With every scene blocked and asked for several experts: the straight line collides with the
    blocker, most scenes have two or more distinct clear experts, each within the speed limits."""
    ex = Expert(sim_noexo, ExpertConfig(blocked_share=1.0, multimodal_share=1.0))
    multi = 0
    for seed in range(8):
        e = _sample(ex, gen, AVOIDANCE, seed)
        assert e.blocker == 0 and e.straight_clearance < 0
        paths = [e.actions, *e.alternatives]
        multi += len(paths) > 1
        for a, b in zip(paths, paths[1:]):
            assert np.abs(a - b).max() > 0.2  # distinct paths, not copies
        assert min((e.clearance, *e.alt_clearance)) >= ex.cfg.clearance_min - 1e-9
    assert multi >= 4


def test_unblocked_config_keeps_the_motion_as_the_expert(sim_noexo, gen):
    ex = Expert(sim_noexo, ExpertConfig(blocked_share=0.0))
    e = _sample(ex, gen, AVOIDANCE, 3)
    np.testing.assert_array_equal(e.actions, ex.last_window[1:])
    assert e.blocker == -1 and e.alternatives == ()


@pytest.mark.parametrize("seed", [1286729366343188261, 8254814844131258920])
def test_an_estop_that_misses_its_margin_is_not_written(seed):
    """Two seeds of `datagen --count 60000 --seed 0` whose e-stop braked into the obstacle
    (-4.7 mm) or 5 mm short of it: the generator now refuses such a stop and takes another window."""
    from armor_train.datagen import DatagenConfig, SampleFactory

    cfg = DatagenConfig(exo=False)
    row = SampleFactory(cfg, quiet=True).samples(seed)[0]
    assert row["strategy"] == ESTOP
    assert row["clearance"] >= cfg.expert.estop_margin - 0.005
