"""Clearance: the kit's one definition of a *clear* trajectory (generator v5, issue #26).

A joint trajectory is **clear by** ``margin`` when every sphere of the robot's sphere model
(``robot/spheres.py``; the fixed bodies included, they can be near an obstacle too), at every
pose the arm passes through, keeps more than ``margin`` metres from every obstacle:

    clear(path, margin)  <=>  min over poses t, spheres s of  sdf_obstacles(c_s(q_t)) - r_s  >  margin

where the poses are the path's control steps **densified** to :data:`SUBSTEPS` poses per step
by linear interpolation in joint space, starting at the pose the arm is at now (a chunk's first
target is one step away from it: that segment is driven too). What the obstacles are depends on
who asks, the rule does not:

- the expert data (``armor_train.sim.experts``) use the scene's true primitives and their exact
  signed distance, and accept an expert only if it is clear by the runtime's margin plus the
  sensor noise allowance (``docs/simulation.md``, "Generator v5: one definition of clear");
- the runtime (ranker, executor re-check, recovery, refinement) uses the perceived point cloud:
  a point's SDF to the sphere model, the ranker's compiled kernel, with ``[ranker] clearance_m``;
- the evaluation's *admitted* share and the data statistics ask the runtime's own perception and
  ranker, and so this rule, whether the runtime would execute an expert chunk.

Only :func:`is_clear` compares a distance with a margin; ``tests/operations/test_clearance_rule.py``
fails if another module writes its own comparison.
"""

from __future__ import annotations

import numpy as np

#: The runtime's clearance margin (m): a candidate wins only if its smallest SDF to the cloud
#: exceeds it. The cloud samples surfaces about 2 cm apart near the hands (8 x 8 zones over 45
#: degrees at 0.2-0.3 m), and a sphere can sink between two samples (docs/runtime.md, "Ranker").
MARGIN_M = 0.02

#: Poses checked per control step. At the policy's pace (at most the URDF velocity limits at
#: 15 Hz) a hand moves at most a few centimetres per step; the midpoint halves what a thin
#: obstacle could slip through between two checked poses.
SUBSTEPS = 2


def is_clear(min_sdf, margin: float) -> np.ndarray:
    """The rule's one comparison: smallest SDF (m, any shape) strictly above ``margin`` -> bool."""
    return np.asarray(min_sdf) > margin


def densify(q_path: np.ndarray, substeps: int = SUBSTEPS) -> np.ndarray:
    """Linear interpolation between consecutive poses of a path.

    ``q_path (..., T, J) -> (..., (T - 1) * substeps + 1, J)``; the path's own poses are kept.
    """
    q_path = np.asarray(q_path, float)
    if substeps <= 1 or q_path.shape[-2] < 2:
        return q_path
    s = np.arange(substeps) / substeps
    a, b = q_path[..., :-1, :], q_path[..., 1:, :]
    mid = a[..., :, None, :] + s[:, None] * (b - a)[..., :, None, :]  # (..., T-1, substeps, J)
    mid = mid.reshape(q_path.shape[:-2] + (-1, q_path.shape[-1]))
    return np.concatenate([mid, q_path[..., -1:, :]], axis=-2)


def driven(q_now: np.ndarray | None, chunk: np.ndarray, substeps: int = SUBSTEPS) -> np.ndarray:
    """The poses the arm moves through executing ``chunk (..., k, J)`` from ``q_now (J,)``
    (or one start per chunk, ``(..., J)``):
    ``(..., k * substeps, J)``, the segment from ``q_now`` included but not ``q_now`` itself (the
    arm is there already; a retreat from a tight spot must be able to leave it). Without
    ``q_now``: the chunk densified, ``(..., (k - 1) * substeps + 1, J)``."""
    chunk = np.asarray(chunk, float)
    if q_now is None:
        return densify(chunk, substeps)
    start = np.broadcast_to(np.asarray(q_now, float)[..., None, :], chunk.shape[:-2] + (1, chunk.shape[-1]))
    return densify(np.concatenate([start, chunk], axis=-2), substeps)[..., 1:, :]


def driven_adjoint(grad: np.ndarray, substeps: int = SUBSTEPS) -> np.ndarray:
    """The chain rule back through :func:`driven` with ``q_now`` fixed: gradients at its poses
    ``(..., k * substeps, J)`` -> gradients at the chunk's steps ``(..., k, J)``.

    Why: an optimiser that scores only the chunk's own steps lets a fast joint jump an obstacle
    between two of them, and the rule's check of the poses between then refuses what it made
    (measured in the demo: every refined chunk clear at its steps, 3-5 cm inside a post between
    them). Scoring :func:`driven` and pulling back through this keeps the optimiser on the rule.
    Pose ``m`` (1..substeps) of segment ``i`` is ``x_{i-1} + m / substeps (x_i - x_{i-1})``."""
    grad = np.asarray(grad, float)
    s = int(substeps)
    k = grad.shape[-2] // s
    g = grad.reshape(grad.shape[:-2] + (k, s, grad.shape[-1]))
    w = (np.arange(1, s + 1) / s)[:, None]
    out = (g * w).sum(-2)  # each pose's share of its segment's end step
    out[..., :-1, :] += (g[..., 1:, :, :] * (1.0 - w)).sum(-2)  # and of its segment's start step
    return out


def intermediate(q_now: np.ndarray | None, chunk: np.ndarray, substeps: int = SUBSTEPS) -> np.ndarray:
    """The poses of :func:`driven` that are *not* the chunk's own steps (the ones a per-step check
    skips): ``(..., k * (substeps - 1), J)`` (``(k - 1) * (substeps - 1)`` without ``q_now``). A
    checker that already has the chunk's steps (the ranker scores them) adds these to cover
    :func:`driven` exactly."""
    poses = driven(q_now, chunk, substeps)
    k = np.asarray(chunk).shape[-2]
    own = np.arange(k) * substeps + (substeps - 1 if q_now is not None else 0)  # the chunk's steps in ``poses``
    return poses[..., np.setdiff1d(np.arange(poses.shape[-2]), own), :]


def sphere_gaps(robot, poses: np.ndarray, obstacle_sdfs) -> np.ndarray:
    """Per pose and obstacle, the sphere model's smallest SDF: ``poses (T, J)`` and ``O`` callables
    (points ``(P, 3)`` -> signed distance ``(P,)``, e.g. ``Obstacle.signed_distance``) -> ``(T, O)``."""
    poses = np.asarray(poses, float).reshape(-1, np.shape(poses)[-1])
    centres = robot.sphere_centers(poses)  # (T, S, 3)
    flat = centres.reshape(-1, 3)
    out = np.empty((len(poses), len(obstacle_sdfs)))
    for o, sdf in enumerate(obstacle_sdfs):
        out[:, o] = (np.asarray(sdf(flat), float).reshape(centres.shape[:-1]) - robot.spheres.radius).min(-1)
    return out


def sphere_sdf(robot, poses: np.ndarray, obstacle_sdfs) -> float:
    """The smallest SDF of the sphere model to any of the obstacles along ``poses (T, J)`` (+inf
    without obstacles): what :func:`is_clear` compares with a margin for true primitives."""
    if not len(obstacle_sdfs):
        return float("inf")
    return float(sphere_gaps(robot, poses, obstacle_sdfs).min())


__all__ = ["MARGIN_M", "SUBSTEPS", "densify", "driven", "intermediate", "is_clear", "sphere_gaps", "sphere_sdf"]
