"""Safety: when to hold instead of moving, and the limits every command is clamped to.

The project's rule "never leave the robot moving on stale perception: hold" (docs/runtime.md) made
concrete. A **hold** is the current pose with zero velocity. The runtime holds when

- there is no joint state from the controller, or it is older than ``joint_state_timeout_s``;
- the goal is missing, not the robot's arm-joint count (14) of finite numbers, or outside the joint limits;
- more than ``max_stale_sensors`` sensors are stale;
- every candidate collides (no candidate keeps ``[ranker] clearance_m`` from every point);
- the tick missed its deadline (the plan is older than one sensor period when it is ready).

Every command that moves is clamped first to the URDF position limits (less a margin) and
then, step by step, to the URDF velocity limits times ``velocity_scale``, starting from the
current pose. Every command carries the snapshot time it was planned from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armor_runtime.core.command import Command
from armor_runtime.core.settings import setting
from armor_runtime.robot.model import RobotModel


@dataclass(frozen=True)
class SafetyConfig:
    """``[safety]`` of the runtime configuration: the limits in the rules above."""

    max_stale_sensors: int = setting(4, ge=0, le=10000)  # hold when more sensors than this are stale
    velocity_scale: float = setting(1.0, gt=0, le=1)  # fraction of the URDF joint velocity limits allowed
    joint_margin_rad: float = setting(0.0, ge=0, le=1)  # keep commands this far inside the URDF position limits
    joint_state_timeout_s: float = setting(0.2, gt=0, le=60)  # hold when the controller's joint state is older


class Safety:
    def __init__(self, robot: RobotModel, max_stale_sensors: int = 4, velocity_scale: float = 1.0,
                 joint_margin_rad: float = 0.0, joint_state_timeout_s: float = 0.2):
        self.lower = robot.lower + joint_margin_rad
        self.upper = robot.upper - joint_margin_rad
        self.vmax = robot.velocity_limit * velocity_scale
        self.joint_names = robot.joint_names
        self.max_stale = int(max_stale_sensors)
        self.joint_state_timeout = float(joint_state_timeout_s)

    @classmethod
    def from_config(cls, table: SafetyConfig, robot: RobotModel) -> Safety:
        """The configured rules and limits for ``robot``."""
        return cls(robot, table.max_stale_sensors, table.velocity_scale, table.joint_margin_rad,
                   table.joint_state_timeout_s)

    def input_problem(self, q_now, joint_state_age: float, goal, n_stale: int) -> str | None:
        """The first reason to hold before planning, or None."""
        if q_now is None:
            return "no joint state from the controller yet"
        if joint_state_age > self.joint_state_timeout:
            return f"joint state is {joint_state_age:.3f} s old (limit {self.joint_state_timeout:g} s)"
        if goal is None:
            return "no goal"
        g = np.asarray(goal, float)
        n = len(self.joint_names)
        if g.shape != (n,) or not np.isfinite(g).all():
            return f"goal must be {n} finite joint values, got shape {g.shape}"
        out = np.flatnonzero((g < self.lower - 1e-9) | (g > self.upper + 1e-9))
        if out.size:
            j = out[0]
            return f"goal {self.joint_names[j]} = {g[j]:.3f} rad is outside [{self.lower[j]:.3f}, {self.upper[j]:.3f}]"
        if n_stale > self.max_stale:
            return f"{n_stale} sensors stale (limit {self.max_stale})"
        return None

    def clamp(self, traj: np.ndarray, q_now: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """``traj (k, n_joints)`` from ``q_now (n_joints,)`` -> positions, velocities ``(k, n_joints)``, and
        whether anything changed."""
        traj = np.asarray(traj, float)
        pos = np.clip(traj, self.lower, self.upper)
        step = self.vmax * dt
        prev = np.clip(np.asarray(q_now, float), self.lower, self.upper)
        for t in range(len(pos)):  # sequential by nature; k is 15, each step is vectorised over joints
            pos[t] = prev + np.clip(pos[t] - prev, -step, step)
            prev = pos[t]
        vel = np.diff(np.vstack([np.clip(q_now, self.lower, self.upper), pos]), axis=0) / dt
        return pos, vel, bool(np.any(np.abs(pos - traj) > 1e-12))

    def hold(self, seq: int, t_plan: float, q_now, dt: float, reason: str) -> Command:
        n = len(self.joint_names)
        q = np.zeros((0, n)) if q_now is None else np.asarray(q_now, float).reshape(1, n)
        return Command(seq, t_plan, dt, q, np.zeros_like(q), True, reason)
