"""Perception: a snapshot to a point cloud in the robot base frame, without the robot itself.

Each sensor rides on an arm that moves while its frame is taken, so a zone's point is placed
with the sensor pose at the joint state that was current *when that frame was taken*
(``Snapshot.frame_time``), not at the tick: at 1 rad/s on a 0.6 m arm, 50 ms of age is 3 cm.
:class:`JointHistory` keeps the controller's recent joint states to look that up.

The VL53L5CX reports the perpendicular distance (optics.py), so a zone's point is
``depth * (u, v, 1)`` on the zone's ray. Only valid zones of fresh (not stale) sensors within
``max_range_m`` are used. The **self-filter** removes points that lie on the robot's own
body: within any collision sphere's radius plus a margin at the current joint state (the
sensors see the other arm, the torso and their own hand). The **obstacle memory** (memory.py)
adds back what fresh zones saw in the last ``memory_s`` and no longer see, unless a zone now
sees through it or the robot occupies it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armor_runtime.core.errors import ContractError
from armor_runtime.core.settings import setting
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning import costkernel
from armor_runtime.planning.memory import ObstacleMemory, ZoneGrid
from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import Constellation


@dataclass(frozen=True)
class PerceptionConfig:
    """``[perception]`` of the runtime configuration (docs/runtime.md)."""

    # Points within a sphere radius plus this are the robot itself. 3 cm: with 1.5 cm (the
    # sensor's 2.7-sigma short-range accuracy) self-returns leaked past the filter and made
    # every candidate "collide" with the robot's own body in the demo (282 vs 150 holds); the
    # price is that an obstacle within 3 cm of a sphere is treated as the robot (docs/runtime.md).
    self_filter_margin_m: float = setting(0.03, ge=0, le=1)
    # ... plus this many zone half-diagonals at the point's depth: a zone is a cone (5.6 degrees for
    # the VL53L5CX), its point sits on the central ray, and a return from the robot's edge inside the
    # cone lands up to half a diagonal beside the body (docs/runtime.md, "Self-filter"); 0: off
    self_filter_footprint: float = setting(1.0, ge=0, le=4)
    max_range_m: float = setting(4.0, gt=0, le=100)  # drop points farther than this from their sensor (VL53L5CX: 4 m)
    # Remember obstacle points this long (0: off). The base frame must stand still relative to
    # the scene for this long (memory.py); docs/runtime.md "Obstacle memory" for the measurement.
    memory_s: float = setting(30.0, ge=0, le=600)
    memory_voxel_m: float = setting(0.02, gt=0, le=1)  # one remembered point per voxel of this size
    # A remembered point joins the cloud once the robot is this close to it (it stays in memory
    # meanwhile): many times what the body moves in one tick, and far fewer points to rank.
    memory_near_m: float = setting(0.25, gt=0, le=10)
    # Only points at least this far from the robot when seen are remembered: nearer ones may be
    # self-returns placed a little off (timing, calibration), and a remembered one would stay.
    memory_min_gap_m: float = setting(0.06, ge=0, le=1)


@dataclass(frozen=True)
class PointCloud:
    """Obstacle points in the base frame for one snapshot."""

    points: np.ndarray  # (P, 3) float64, metres, base frame
    sensor: np.ndarray  # (P,) int: the sensor each point came from
    n_zones: int  # valid zones of fresh sensors within range (before the self-filter)
    n_self: int  # points removed as the robot's own body
    n_stale: int  # sensors left out as stale
    t: float  # the snapshot's time
    self_points: np.ndarray | None = None  # (n_self, 3) the points removed as the robot's body (for the view)
    n_memory: int = 0  # of ``points``, remembered from earlier frames (the last ones)

    def __len__(self) -> int:
        return len(self.points)


class Perception:
    """Turns snapshots into point clouds for one robot model and constellation."""

    def __init__(self, robot: RobotModel, constellation: Constellation, self_filter_margin_m: float = 0.03,
                 max_range_m: float = 4.0, memory_s: float = 0.0, memory_voxel_m: float = 0.02,
                 memory_near_m: float = 0.25, memory_min_gap_m: float = 0.06, self_filter_footprint: float = 0.0):
        if robot.spheres is None:
            raise ContractError("perception's self-filter needs the robot's sphere model")
        self.robot = robot
        self.constellation = constellation
        self.margin = float(self_filter_margin_m)
        self.max_range = float(max_range_m)
        self.memory_near = float(memory_near_m)
        self.memory_min_gap = float(memory_min_gap_m)
        self.rays = np.stack([s.optics.ray_directions() for s in constellation.sensors])  # (M, Z, 3)
        self._sensor_ids = np.arange(len(constellation))[:, None] * np.ones(self.rays.shape[1], int)
        # lateral uncertainty per metre of depth: the half-diagonal of each sensor's zone (or pixel)
        half = np.deg2rad([s.optics.zone_extent_deg() for s in constellation.sensors]) / 2  # (M, 2)
        self._footprint = float(self_filter_footprint) * np.hypot(*np.tan(half).T)[:, None] * np.ones_like(
            self._sensor_ids, float)  # (M, Z)
        self.memory = None
        if memory_s > 0:
            optics = constellation.sensors[0].optics
            self.memory = ObstacleMemory(ZoneGrid(self.rays, optics.width, optics.height), memory_s, memory_voxel_m,
                                         workspace=workspace_ball(robot))

    @classmethod
    def from_config(cls, table: PerceptionConfig, robot: RobotModel, constellation: Constellation) -> Perception:
        """The configured perception for ``robot`` carrying ``constellation``."""
        return cls(robot, constellation, table.self_filter_margin_m, table.max_range_m, table.memory_s,
                   table.memory_voxel_m, table.memory_near_m, table.memory_min_gap_m, table.self_filter_footprint)

    def forget(self) -> None:
        """Drop the obstacle memory (a new episode, a scene that changed while nobody looked)."""
        if self.memory is not None:
            self.memory.forget()

    def sensor_poses(self, q_frames: np.ndarray):
        """Each sensor's pose at its own joint state: ``q_frames (M, 14)`` -> ``R (M, 3, 3)``, ``t (M, 3)``."""
        c = self.constellation
        rot, trans = self.robot.forward_kinematics(q_frames)  # (M, L, 3, 3), (M, L, 3)
        m = np.arange(len(c))
        rl = rot[m, c.link_index]  # (M, 3, 3)
        return rl @ c.mount_rotation, trans[m, c.link_index] + np.einsum("mij,mj->mi", rl, c.mount_position)

    def cloud(self, snap: Snapshot, q_frames: np.ndarray, q_now: np.ndarray) -> PointCloud:
        """``q_frames (M, 14)``: joints when each sensor's frame was taken; ``q_now (14,)``: for the self-filter."""
        depth = np.asarray(snap.depth_m, np.float64)
        keep = snap.valid & ~snap.stale[:, None] & (depth > 0) & (depth <= self.max_range)  # (M, Z)
        r, t = self.sensor_poses(q_frames)
        local = depth[..., None] * self.rays  # (M, Z, 3) sensor frame
        world = local @ r.transpose(0, 2, 1) + t[:, None, :]  # (M, Z, 3)
        pts = world[keep]
        ids = self._sensor_ids[keep]
        reach = self.margin + depth[keep] * self._footprint[keep]  # (P,) how far from the body a point is the body
        n_zones = len(pts)
        self_pts = pts[:0]
        q_now = np.asarray(q_now, float)
        centers = self.robot.sphere_centers(q_now) if n_zones or self.memory is not None else None  # (S, 3)
        obstacle = keep.copy()  # zones whose point is an obstacle, not the robot
        gap = np.zeros(0)
        if n_zones:
            gap = self._body_sdf(pts, centers)
            body = gap <= reach
            self_pts, pts, ids, gap = pts[body], pts[~body], ids[~body], gap[~body]
            obstacle[keep] = ~body
        n_memory = 0
        if self.memory is not None:
            # A remembered point was farther than the margin from the robot when it was seen, so it
            # is no self-return: it is dropped only once inside the sphere model, and kept in the
            # shell the self-filter hides (where a surface the hand approaches lies).
            extra, extra_ids, sdf = self.memory.recall(float(snap.t), pts, depth, keep, obstacle, r, t,
                                                       lambda p: self._body_sdf(p, centers))
            sure = gap >= self.memory_min_gap
            self.memory.store(float(snap.t), pts[sure], ids[sure])
            near = sdf <= self.memory_near
            n_memory = int(near.sum())
            pts, ids = np.concatenate([pts, extra[near]]), np.concatenate([ids, extra_ids[near]])
        self._view = (depth, keep, obstacle, r, t)  # this frame's zones and poses, for seen_free
        return PointCloud(pts, ids, n_zones, len(self_pts), int(snap.stale.sum()), float(snap.t), self_pts,
                          n_memory)

    def seen_free(self, points: np.ndarray) -> np.ndarray | None:
        """``(K, 3) -> (K,)`` bool: some fresh zone of the last frame measured beyond the point along
        its ray (the memory's "seen through" test), i.e. the sensors saw that space empty; None
        without the memory (its zone grid makes the test) or before a frame. Refinement prefers
        chunks through such space (refine.py): the ego cloud shows an obstacle's near face only."""
        view = getattr(self, "_view", None)
        if self.memory is None or view is None or not len(points):
            return None
        depth, keep, obstacle, r, t = view
        return self.memory._view(np.asarray(points, float), depth, keep, obstacle, r, t)[0]

    def _body_sdf(self, pts: np.ndarray, centers: np.ndarray) -> np.ndarray:
        """``(P,)`` each point's distance to the robot's sphere model with sphere centres ``centers``."""
        if not len(pts):
            return np.zeros(0)
        return costkernel.point_sdf(pts, centers, self.robot.spheres.radius)


def workspace_ball(robot: RobotModel, samples: int = 1000, slack_m: float = 0.05) -> tuple[np.ndarray, float]:
    """A ball holding every moving collision sphere at any joint state within the limits.

    Estimated from random joint states (seeded: the same ball every start) plus ``slack_m`` for
    the extremes the samples miss; outside it no arm motion can touch a point."""
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, (samples, len(robot.lower)))
    moving = robot.moving_links()[robot.spheres.link]
    centers = robot.sphere_centers(q)[:, moving].reshape(-1, 3)
    mid = (centers.min(0) + centers.max(0)) / 2
    reach = np.sqrt(((centers - mid) ** 2).sum(1)).max() + robot.spheres.radius[moving].max() + slack_m
    return mid, float(reach)
