"""Scoring one executed sequence: collisions, success, and what they are measured on.

- **Collision** (paper, Table I): a robot-obstacle contact reported by MuJoCo between the
  robot's URDF primitives and the scene's obstacles, checked at every control target and at
  ``substeps`` poses interpolated between consecutive targets (the position controller moves
  the arm through them). A sequence *collides* if any checked pose has a contact; we also
  count the colliding poses for the totals.
- **Success**: at the end of the sequence every hand point (``*_end_effector_link``) is within
  ``SUCCESS_RADIUS_M`` (10 cm, the paper's threshold) of where the goal pose puts it. Both
  hands count because the goal is a 14-joint pose. The paper's success ignores collisions;
  **collision-free success** is success without any colliding pose.
- **Contacts by robot part**: for each robot body (link) the number of checked poses at
  which it touches an obstacle, from the simulator's contact query, every robot geom
  included (torso, head and legs as well as the arms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armor_runtime.robot import clearance
from armor_runtime.robot.model import RobotModel

SUCCESS_RADIUS_M = 0.10  # paper: "hand within 10 cm of the goal"


@dataclass(frozen=True)
class SequenceScore:
    collided: bool
    colliding_poses: int
    checked_poses: int
    hand_error_m: float  # the worse hand's distance to its goal position at the end
    success: bool
    parts: tuple[tuple[str, int], ...] = ()  # (robot body, colliding poses), bodies that touched

    @property
    def clean_success(self) -> bool:
        """Success and no contact anywhere on the way (collision-free success)."""
        return self.success and not self.collided


def hand_error(robot: RobotModel, q_final, q_goal) -> float:
    """Largest distance between a hand's final position and its goal position (metres)."""
    h = robot.hand_positions(np.stack([np.asarray(q_final, float), np.asarray(q_goal, float)]))
    return float(np.linalg.norm(h[0] - h[1], axis=-1).max())


def is_success(robot: RobotModel, q_final, q_goal, radius: float = SUCCESS_RADIUS_M) -> bool:
    return hand_error(robot, q_final, q_goal) <= radius


densify = clearance.driven  # the poses the arm passes through, ``substeps`` per move: the clearance rule's


def score_sequence(sim, robot: RobotModel, q_start, executed, q_goal, substeps: int = 4) -> SequenceScore:
    """Score an executed joint trajectory ``executed: (T, 14)`` in the simulator's current scene."""
    poses = densify(q_start, executed, substeps)
    colliding = 0
    parts: dict[str, int] = {}
    m = sim.model
    for q in poses:
        sim.set_joints(q)
        touching = {m.body(int(m.geom(r).bodyid[0])).name for r, _, _ in sim.contacts()}
        colliding += bool(touching)
        for b in touching:
            parts[b] = parts.get(b, 0) + 1
    err = hand_error(robot, executed[-1], q_goal)
    return SequenceScore(colliding > 0, colliding, len(poses), err, err <= SUCCESS_RADIUS_M,
                         tuple(sorted(parts.items())))


def speed_ratio(robot: RobotModel, q_start, executed, dt: float) -> float:
    """Largest joint speed of an executed trajectory as a multiple of its URDF velocity limit.

    ``executed (T, 14)`` holds one pose per ``dt`` after ``q_start``; 1.0 is exactly at the limit.
    """
    steps = np.abs(np.diff(np.vstack([np.asarray(q_start, float)[None], np.asarray(executed, float)]), axis=0))
    return float((steps / (robot.velocity_limit * dt)).max()) if len(steps) else 0.0
