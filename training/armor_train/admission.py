"""Would the runtime execute what the data teach? Admissibility measured, not assumed (issue #26).

For a dataset row, the runtime's own perception builds the point cloud from the row's stored
images (ToF, or the four D435 where the file has them), self-filter included and, as at the first
tick of a scene, no obstacle memory; the runtime's own ranker then checks a chunk by the kit's
clearance rule (``armor_runtime.robot.clearance``: every sphere, every densified pose from the
start pose, SDF to the cloud above ``[ranker] clearance_m``). A row's expert chunk is *admitted*
when it passes; the straight joint-space line to the goal is checked the same way, the
baseline that shows the scenes need a detour.

It also measures how far perceived points lie from the true surfaces (``|SDF|`` of each point
within :data:`NEAR_M` of the robot to the row's true primitives: the points that decide a
clearance), the figure the generator's noise allowance is chosen from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning.costkernel import point_sdf
from armor_runtime.planning.perception import Perception, PerceptionConfig
from armor_runtime.planning.ranker import Ranker, RankerConfig
from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import (
    EXO_CONSTELLATION,
    Constellation,
    load_constellation,
    policy_constellation,
)

from .dataview import straight_line
from .sim.scene import Scene

#: Points this close to the robot's sphere model (m) count for the noise figure: where clearance is
#: decided. Farther ones are noisier (the VL53L5CX's sigma grows with range) and never near a margin.
NEAR_M = 0.2


@dataclass(frozen=True)
class Admission:
    """Per row: the expert's and the straight line's smallest SDF to the perceived cloud and verdicts."""

    expert_sdf: np.ndarray  # (R,) m
    straight_sdf: np.ndarray  # (R,) m
    expert: np.ndarray  # (R,) bool: the runtime would execute the expert chunk
    straight: np.ndarray  # (R,) bool: ... the straight line
    point_error: np.ndarray  # (P,) |SDF| to the true primitives of every perceived point within NEAR_M of the robot


def rig_constellation(robot: RobotModel, rig: str, image_hw: tuple[int, int] | None = None) -> Constellation:
    """The rig as the runtime sees it: ``"tof"`` the 40 ToF, ``"exo"`` the D435 rig at the stored image size."""
    if rig == "tof":
        return load_constellation(robot=robot)
    return policy_constellation(load_constellation(EXO_CONSTELLATION, robot),
                                None if image_hw is None else (image_hw[1], image_hw[0]))


class Admitter:
    """The runtime's perception and ranker with their deployed defaults, for one rig."""

    def __init__(self, robot: RobotModel, constellation: Constellation):
        p, r = PerceptionConfig(), RankerConfig()
        self.robot = robot
        self.perception = Perception(robot, constellation, p.self_filter_margin_m, p.max_range_m, memory_s=0.0,
                                     self_filter_footprint=p.self_filter_footprint)
        self.ranker = Ranker(robot, r.kind, r.eps_m, r.goal_slack_rad, r.far_stride, r.far_m, r.clearance_m,
                             r.substeps)

    def cloud(self, q: np.ndarray, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """The runtime's point cloud ``(P, 3)`` from one row's images ``(M, ...)`` at joints ``q (14,)``."""
        m = len(depth)
        depth = np.asarray(depth, np.float32).reshape(m, -1)
        valid = np.asarray(valid, bool).reshape(m, -1) & (depth > 0)
        snap = Snapshot(0.0, np.where(valid, depth, 0), valid, np.zeros(m), np.zeros(m), np.zeros(m, bool))
        return self.perception.cloud(snap, np.broadcast_to(q, (m, len(q))), q).points

    def rows(self, qpos, goal, actions, depth, valid, scenes) -> Admission:
        """Check ``R`` rows: ``qpos, goal (R, 14)``, ``actions (R, k, 14)``, images ``(R, M, ...)``, scene JSON."""
        es, ss, err = [], [], []
        k = actions.shape[1]
        for i in range(len(qpos)):
            q = np.asarray(qpos[i], float)
            pts = self.cloud(q, depth[i], valid[i])
            trajs = np.stack([np.asarray(actions[i], float), straight_line(q, np.asarray(goal[i], float), k)])
            sdf = self.ranker.min_sdf(trajs, pts, q)
            es.append(sdf[0])
            ss.append(sdf[1])
            near = pts[point_sdf(pts, self.robot.sphere_centers(q), self.robot.spheres.radius) < NEAR_M]
            if len(near):
                err.append(np.abs(Scene.from_json(scenes[i]).signed_distance(near)))
        es, ss = np.array(es, float), np.array(ss, float)
        return Admission(es, ss, self.ranker.is_clear(es), self.ranker.is_clear(ss),
                         np.concatenate(err) if err else np.zeros(0))


def admission(ds, rows: np.ndarray, robot: RobotModel | None = None, rig: str = "tof") -> Admission:
    """:class:`Admission` of ``rows`` (indices into the open :class:`DatasetReader` ``ds``) for ``rig``."""
    robot = robot or RobotModel.load()
    img = "tof" if rig == "tof" else "exo"
    got = ds.read(["qpos", "goal", "actions", f"{img}_depth", f"{img}_valid", "scene"], rows)
    hw = got[f"{img}_depth"].shape[-2:]
    adm = Admitter(robot, rig_constellation(robot, rig, hw))
    return adm.rows(got["qpos"], got["goal"], got["actions"], got[f"{img}_depth"], got[f"{img}_valid"],
                    got["scene"])
