"""Obstacle memory: a point seen and then hidden stays in the cloud; it goes when a sensor sees
through it, when the robot occupies it, at the horizon, or when time runs backwards."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armor_runtime.core.errors import ContractError
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning import costkernel
from armor_runtime.planning.memory import ObstacleMemory, ZoneGrid
from armor_runtime.planning.perception import Perception, PerceptionConfig
from armor_runtime.sensors.optics import pinhole_rays, tof_zone_rays

SENSOR, ZONE = 7, 27  # one zone of one sensor sees the obstacle


def _snap(t, depth_of_zone=None, m=40, z=64):
    depth = np.zeros((m, z), np.float32)
    valid = np.zeros((m, z), bool)
    if depth_of_zone is not None:
        depth[SENSOR, ZONE], valid[SENSOR, ZONE] = depth_of_zone, True
    return Snapshot(t, depth, valid, np.full(m, t), np.zeros(m), np.zeros(m, bool), seq=1)


def _look(per, t, d, q):
    return per.cloud(_snap(t, d), np.tile(q, (40, 1)), q)


@pytest.fixture
def q():
    return np.zeros(14)


def _memory_perception(robot, tof40, horizon=30.0, near=10.0):
    return Perception(robot, tof40, memory_s=horizon, memory_near_m=near)


def test_a_point_that_drops_out_of_view_stays_in_the_cloud_until_the_horizon(robot, tof40, q):
    per = _memory_perception(robot, tof40, horizon=2.0)
    seen = _look(per, 1.0, 0.6, q)
    assert len(seen) == 1 and seen.n_memory == 0
    hidden = _look(per, 1.5, None, q)  # the zone reports nothing: hidden, not free
    assert hidden.n_memory == 1 and np.allclose(hidden.points, seen.points)
    assert hidden.sensor.tolist() == [SENSOR]
    assert _look(per, 2.9, None, q).n_memory == 1
    assert len(_look(per, 3.1, None, q)) == 0  # older than the horizon


def test_a_zone_that_sees_through_a_remembered_point_clears_it(robot, tof40, q):
    per = _memory_perception(robot, tof40)
    _look(per, 1.0, 0.6, q)
    beyond = _look(per, 1.1, 0.9, q)  # the same zone now measures 30 cm farther: the obstacle left
    assert beyond.n_memory == 0 and len(beyond) == 1
    assert len(_look(per, 1.2, None, q)) == 1  # only the new point is remembered


def test_a_zone_that_measures_nearer_hides_the_point_and_keeps_it(robot, tof40, q):
    per = _memory_perception(robot, tof40)
    _look(per, 1.0, 0.6, q)
    nearer = _look(per, 1.1, 0.3, q)  # something moved in front of it
    assert len(nearer) == 2 and nearer.n_memory == 1


def test_a_surface_in_view_is_the_current_frames_and_comes_back_from_memory_when_hidden(robot, tof40, q):
    """Within the sensor's tolerance a zone neither clears its remembered point nor doubles it:
    the current point stands for the surface (remembered copies would thicken it), and the
    memory still has it when the zone goes blind."""
    per = _memory_perception(robot, tof40)
    first = _look(per, 1.0, 0.600, q)
    again = _look(per, 1.1, 0.615, q)  # 1.5 cm farther: ToF noise, not free space
    assert len(again) == 1 and again.n_memory == 0
    hidden = _look(per, 1.2, None, q)
    assert hidden.n_memory >= 1
    assert np.min(np.linalg.norm(hidden.points - first.points[0], axis=1)) < 0.02


def test_time_running_backwards_forgets(robot, tof40, q):
    per = _memory_perception(robot, tof40)
    _look(per, 5.0, 0.6, q)
    assert _look(per, 5.1, None, q).n_memory == 1
    assert len(_look(per, 1.0, None, q)) == 0  # a replay or an episode restarted
    per2 = _memory_perception(robot, tof40)
    _look(per2, 5.0, 0.6, q)
    per2.forget()
    assert len(_look(per2, 5.1, None, q)) == 0


def test_memory_off_is_the_stateless_cloud(robot, tof40, q):
    per = Perception(robot, tof40)  # constructed directly: no memory
    assert per.memory is None
    assert len(_look(per, 1.0, 0.6, q)) == 1 and len(_look(per, 1.1, None, q)) == 0
    assert PerceptionConfig().memory_s > 0  # the runtime's configuration remembers


def _outward_point(robot, q, gap):
    """A point ``gap`` outside the hand's sphere, pointing away from the body."""
    centers, radius = robot.sphere_centers(q), robot.spheres.radius
    hand = robot.link_index(robot.hand_links[0])
    i = np.nonzero(robot.spheres.link == hand)[0][0]
    out = centers[i] - centers.mean(0)
    p = centers[i] + out / np.linalg.norm(out) * (radius[i] + gap)
    sdf = (np.linalg.norm(centers - p, axis=1) - radius).min()
    return p, sdf


def test_a_remembered_point_in_the_self_filter_shell_is_kept_and_one_inside_the_robot_is_dropped(robot, tof40, q):
    """The self-filter hides every point within its margin of the body, which is where a surface
    the hand approaches lies; a remembered point was farther than that when seen, so only a
    point inside the sphere model (the robot is there now) is dropped."""
    per = _memory_perception(robot, tof40)
    shell, sdf = _outward_point(robot, q, 0.015)
    assert 0 < sdf <= per.margin  # the precondition: in the shell
    inside, sdf_in = _outward_point(robot, q, -0.01)
    assert sdf_in < 0
    per.memory.store(0.9, np.stack([shell, inside]), np.array([0, 1]))
    cloud = _look(per, 1.0, None, q)
    assert cloud.n_memory == 1 and np.allclose(cloud.points, [shell])
    assert len(per.memory) == 1


def test_remembered_points_join_the_cloud_only_near_the_robot(robot, tof40, q):
    per = _memory_perception(robot, tof40, near=0.25)
    near, _ = _outward_point(robot, q, 0.20)
    far, sdf_far = _outward_point(robot, q, 0.30)
    centre, reach = per.memory.workspace
    assert sdf_far > 0.25 and np.linalg.norm(far - centre) < reach  # the precondition: reachable, not near
    per.memory.store(0.9, np.stack([near, far]), np.array([0, 1]))
    cloud = _look(per, 1.0, None, q)
    assert np.allclose(cloud.points, [near]) and len(per.memory) == 2  # the far one waits in memory


def test_only_what_the_arms_can_reach_is_remembered(robot, tof40, q):
    per = _memory_perception(robot, tof40)
    centre, reach = per.memory.workspace
    assert 0.5 < reach < 2.0
    per.memory.store(1.0, np.stack([centre + [reach + 0.1, 0, 0], centre + [reach - 0.1, 0, 0]]), np.array([0, 0]))
    assert len(per.memory) == 1
    hand = robot.hand_positions(robot.lower + (robot.upper - robot.lower) * np.random.default_rng(1).random((200, 14)))
    assert (np.linalg.norm(hand - centre, axis=-1) < reach).all()


def test_one_point_per_voxel_the_newest(robot, tof40, q):
    grid = ZoneGrid(np.stack([tof_zone_rays(8, 45.0)] * 2), 8, 8)
    mem = ObstacleMemory(grid, 10.0, voxel_m=0.05, max_points=3)
    mem.store(1.0, np.array([[0.01, 0.01, 0.01], [0.5, 0.5, 0.5]]), np.array([0, 0]))
    mem.store(2.0, np.array([[0.02, 0.02, 0.02]]), np.array([1]))  # same voxel as the first, newer
    assert len(mem) == 2
    assert sorted(mem.times.tolist()) == [1.0, 2.0] and [0.02, 0.02, 0.02] in mem.points.tolist()
    mem.store(3.0, np.array([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]), np.array([0, 0]))
    assert len(mem) == 3 and 1.0 not in mem.times  # the cap keeps the newest


@pytest.mark.parametrize("rays,w,h", [(tof_zone_rays(8, 45.0), 8, 8), (pinhole_rays(80, 45, 87.0, 58.0), 80, 45)])
def test_the_zone_grid_inverts_the_rays(rays, w, h):
    grid = ZoneGrid(np.stack([rays] * 3), w, h)
    rng = np.random.default_rng(0)
    zones = rng.integers(0, w * h, (3, 300))
    local = rays[zones] * rng.uniform(0.05, 3.0, (3, 300, 1))
    assert (grid.zones(local) == zones).all()
    behind = local * np.array([1, 1, -1])
    assert (grid.zones(behind) == -1).all()
    wide = np.stack([np.full((3, 10), 5.0), np.zeros((3, 10)), np.ones((3, 10))], -1)  # far outside the field of view
    assert (grid.zones(wide) == -1).all()


def test_a_grid_that_is_not_rows_and_columns_is_refused():
    rays = tof_zone_rays(8, 45.0).copy()
    rays[5, 0] += 0.3
    with pytest.raises(ContractError, match="separable"):
        ZoneGrid(rays[None], 8, 8)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 5.0), st.sampled_from([None, 0.2, 0.6, 0.61, 1.5, 3.9])), min_size=1,
                max_size=25))
def test_any_sequence_of_frames_keeps_the_memory_consistent(robot, tof40, frames):
    """Whatever arrives (times out of order, the zone flickering), the cloud holds finite points
    each from a real sensor, no more remembered than stored, within the reach ball."""
    per = _memory_perception(robot, tof40, horizon=1.0)
    q = np.zeros(14)
    centre, reach = per.memory.workspace
    for t, d in frames:
        cloud = _look(per, t, d, q)
        assert np.isfinite(cloud.points).all() and cloud.n_memory <= len(per.memory)
        assert len(cloud.points) == len(cloud.sensor) and set(cloud.sensor.tolist()) <= {SENSOR}
        assert (per.memory.times >= t - 1.0).all()
        assert (np.linalg.norm(per.memory.points - centre, axis=1) <= reach).all()


@pytest.mark.parametrize("zone_is_obstacle,recalled", [(True, 0), (False, 1)])
def test_a_zone_that_sees_the_robot_at_a_points_depth_does_not_stand_for_it(zone_is_obstacle, recalled):
    """A hand 1-2 cm above a remembered table point is at the point's depth for a sensor that
    looks down past it: that zone's return is the robot (self-filtered), so the table point
    must still come back from memory."""
    rays = tof_zone_rays(8, 45.0)
    grid = ZoneGrid(rays[None], 8, 8)
    mem = ObstacleMemory(grid, 10.0)
    point = rays[27] * 0.6  # zone 27 of the one sensor, 60 cm out; sensor at the origin
    mem.store(1.0, point[None], np.array([0]))
    depth = np.zeros((1, 64))
    depth[0, 27] = 0.61
    usable = depth > 0
    obstacle = usable & zone_is_obstacle
    pts, ids, sdf = mem.recall(1.1, np.zeros((0, 3)), depth, usable, obstacle, np.eye(3)[None], np.zeros((1, 3)),
                               lambda p: np.ones(len(p)))
    assert len(pts) == recalled and len(mem) == 1


@pytest.mark.skipif(not costkernel.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("rays,w,h", [(tof_zone_rays(8, 45.0), 8, 8), (pinhole_rays(80, 45, 87.0, 58.0), 80, 45)])
def test_the_compiled_view_test_equals_the_numpy_one(rays, w, h, monkeypatch):
    rng = np.random.default_rng(3)
    m = 5
    grid = ZoneGrid(np.stack([rays] * m), w, h)
    mem = ObstacleMemory(grid, 10.0)
    rot = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(m)])
    trans = rng.normal(0, 0.2, (m, 3))
    pts = rng.normal(0, 0.6, (800, 3))
    depth = rng.uniform(0.05, 2.0, (m, w * h))
    usable = rng.random((m, w * h)) < 0.7
    obstacle = usable & (rng.random((m, w * h)) < 0.5)
    # where some points sit exactly on a zone's ray at its measured depth: "seen now"
    zi = rng.integers(0, w * h, 200)
    pts[:200] = np.einsum("kij,kj->ki", rot[zi % m], rays[zi] * depth[zi % m, zi][:, None]) + trans[zi % m]
    compiled = mem._view(pts, depth, usable, obstacle, rot, trans)
    monkeypatch.setattr(costkernel, "AVAILABLE", False)
    plain = mem._view(pts, depth, usable, obstacle, rot, trans)
    assert all((a == b).all() for a, b in zip(compiled, plain, strict=True))
    assert compiled[0].any() and compiled[1].any() and (~compiled[0] & ~compiled[1]).any()


def _depth_seeing(per, q, target):
    """A snapshot in which one zone of one fresh sensor sees ``target`` (the nearest zone ray)."""
    r, t = per.sensor_poses(np.tile(q, (40, 1)))
    local = (target[None, None] - t[:, None, :]) @ r  # (M, 1, 3)
    zones = per.memory.grid.zones(local)[:, 0]
    m = int(np.nonzero(zones >= 0)[0][0])
    depth = np.zeros((40, 64), np.float32)
    valid = np.zeros((40, 64), bool)
    depth[m, zones[m]], valid[m, zones[m]] = local[m, 0, 2], True
    return Snapshot(1.0, depth, valid, np.full(40, 1.0), np.zeros(40), np.zeros(40, bool), seq=1)


@pytest.mark.parametrize("gap", [0.045, 0.15])
def test_only_points_seen_clear_of_the_robot_are_remembered(robot, tof40, q, gap):
    """A point just outside the self-filter may be a self-return placed a little off (timing,
    calibration); remembered, it would stay beside the arm, so it is used now and not stored."""
    per = _memory_perception(robot, tof40)
    target, _ = _outward_point(robot, q, gap)
    cloud = per.cloud(_depth_seeing(per, q, target), np.tile(q, (40, 1)), q)
    assert len(cloud) == 1
    seen_gap = per._body_sdf(cloud.points, robot.sphere_centers(q))[0]
    assert per.margin < seen_gap and (seen_gap < per.memory_min_gap) == (gap < 0.06)  # the precondition
    assert len(per.memory) == (0 if seen_gap < per.memory_min_gap else 1)
