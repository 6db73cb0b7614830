"""The methods under test, all behind one interface and one command path.

Every method turns ``(snapshot, joint history, goal, now)`` into a runtime
:class:`~armor_runtime.core.command.Command` (positions at ``dt``), and the episode runner makes
the simulated robot follow whatever command comes out (``episodes.py``). So every method
runs through the same executor and the same limits:

- ``armor`` (ARMOR-Policy), ``act`` (ACT-Depth, N = 1) and ``blind`` (ACT-Depth with every
  depth reading marked invalid) **are** the runtime's tick: a :class:`Runtime` built by
  ``Runtime.from_config`` from the runtime's default configuration (only the model, the
  rig's constellation and N differ), including its ranker, the collision hold and
  ``Safety.clamp``. Whatever executor the runtime grows is inherited.
- ``armor_refine`` (ARMOR-Policy + refinement) is the same tick with ``[refine]`` on (issue #27:
  a dead end refines the candidates and the straight line against the cloud); the paper's
  three policy rows above run with it off, so they stay the methods the paper measured.
  ``straight_refine`` (straight line + refinement) is that tick with the policy replaced by the
  joint-space line to the goal (one candidate; recovery's policy-free ``retreat`` only): the
  optimiser without the policy, the honest baseline for what the policy adds.
- ``rrt`` (OMPL RRT-Connect on the perceived cloud), ``straight`` (joint-space line to the
  goal) and ``hold`` produce a trajectory that is time-scaled to the URDF velocity limits
  (so it takes as long as it must; it is scored on that time) and then goes through the
  same ``Safety.clamp`` and :class:`Command` as the runtime's own plans.

Computation time (paper, Table I) covers everything from the snapshot to the command: the
runtime's whole tick for the learned methods; point cloud, pruning, k-d tree, planning and
time-scaling for RRT-Connect. Simulation time is never included.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armor_runtime.core.command import Command
from armor_runtime.core.joints import JointHistory
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning.perception import Perception
from armor_runtime.planning.safety import Safety
from armor_runtime.planning.tick import Runtime
from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import policy_constellation
from armor_runtime.service.config import PlannerConfig, RecoveryConfig, RefineConfig, RobotConfig, RuntimeConfig

METHODS = ("armor", "armor_refine", "act", "blind", "rrt", "straight", "straight_refine", "hold")
PERCEIVING = ("armor", "armor_refine", "act", "blind", "rrt", "straight_refine")  # once per rig; others once
POLICY_METHODS = ("armor", "armor_refine", "act", "blind", "straight_refine")  # built on a runtime (a model)
RIGS = ("ego", "exo")
NAMES = {"armor": "ARMOR-Policy (N ranked)", "act": "ACT-Depth (N = 1)", "blind": "ACT-Depth blind",
         "rrt": "RRT-Connect (OMPL)", "straight": "straight line", "hold": "hold",
         "armor_refine": "ARMOR-Policy + refinement", "straight_refine": "straight line + refinement"}


@dataclass(frozen=True)
class Decision:
    command: Command
    seconds: float  # computation time of this decision
    planned: bool  # a plan was made (False: an earlier plan was re-checked and kept)


def snapshot(depth: np.ndarray, valid: np.ndarray, t: float, seq: int) -> Snapshot:
    """A fresh snapshot of simulated readings (every sensor just read): ``depth, valid (M, ...)``."""
    m = len(depth)
    return Snapshot(t=t, depth_m=np.asarray(depth, np.float32).reshape(m, -1),
                    valid=np.asarray(valid, bool).reshape(m, -1), frame_time=np.full(m, t), age_s=np.zeros(m),
                    stale=np.zeros(m, bool), seq=seq)


def blinded(snap: Snapshot) -> Snapshot:
    """The same snapshot with every depth reading invalid (the sensors see nothing)."""
    return dataclasses.replace(snap, depth_m=np.zeros_like(snap.depth_m), valid=np.zeros_like(snap.valid))


def runtime_config(model: Path, constellation: Path | None, candidates: int, refine: bool = False,
                   recovery: RecoveryConfig | None = None) -> RuntimeConfig:
    """The runtime's defaults (``deploy/armor.toml``) with only the model, the rig and N set, and
    ``[refine]`` on only where asked (the paper's rows run without it)."""
    return RuntimeConfig(robot=RobotConfig(constellation=str(constellation or "")),
                         planner=PlannerConfig(model=str(model), candidates=candidates),
                         refine=RefineConfig(enabled=refine), recovery=recovery or RecoveryConfig())


def build_runtime(model: Path, constellation: Path | None, candidates: int,
                  image_size: tuple[int, int] | None = None, refine: bool = False, line: bool = False) -> Runtime:
    """``Runtime.from_config`` on :func:`runtime_config`.

    The tick's deadline check is off: this shared machine's timing is not the robot's, and a
    deadline hold would make the result depend on the load (plan times are reported instead).
    For the cameras, perception gets the rig at the policy's image size (the images are
    downsampled before the policy and the point cloud see them).
    """
    recovery = RecoveryConfig(strategies=("retreat",)) if line else None  # no policy: its policy-free way out
    cfg = runtime_config(model, constellation, candidates, refine, recovery)
    rt = Runtime.from_config(cfg, check_deadline=False)
    if line:  # the policy's candidates replaced by the straight line to the goal (straight line + refinement)
        rt.planner = LinePlanner(rt.planner)
    if image_size is not None:
        rt.perception = Perception.from_config(cfg.perception, rt.robot,
                                               policy_constellation(rt.perception.constellation, image_size))
    return rt


class LinePlanner:
    """A planner whose one candidate is the joint-space straight line from the current pose to the
    goal over one chunk (the free-motion expert's), for "straight line + refinement"; the rest of
    the planner (chunk, rate, the loaded model's metadata) is the wrapped one's."""

    candidates = 1

    def __init__(self, planner):
        self._planner = planner

    def __getattr__(self, name):
        return getattr(self._planner, name)

    def plan(self, qpos: np.ndarray, goal: np.ndarray, snap: Snapshot) -> np.ndarray:
        k = self._planner.chunk
        q = np.asarray(qpos, float)
        return (q + (np.arange(1, k + 1) / k)[:, None] * (np.asarray(goal, float) - q))[None]


def default_safety(robot: RobotModel) -> Safety:
    """The runtime's safety limits from its default configuration (as ``Runtime.from_config`` builds them)."""
    return Safety.from_config(RuntimeConfig().safety, robot)


def time_scaled(path: np.ndarray, vmax: np.ndarray, dt: float, min_steps: int) -> np.ndarray:
    """Targets at ``dt`` along a piecewise-linear joint path ``(W, 14)`` (start first) within ``vmax``.

    Each segment gets the fewest steps that keep every joint within its limit; the whole
    path is then stretched to at least ``min_steps`` (a policy chunk's length), in
    proportion. Returns ``(n, 14)`` targets after the start, ending exactly at the last waypoint.
    """
    path = np.asarray(path, float)
    seg = np.abs(np.diff(path, axis=0)) / (vmax * dt)  # steps each joint needs per segment
    need = np.maximum(np.ceil(seg.max(1) - 1e-9), 0).astype(int)
    keep = need > 0
    path = np.vstack([path[:1], path[1:][keep]])
    need = need[keep]
    if len(need) == 0:
        return np.repeat(path[-1:], min_steps, axis=0)
    total = int(need.sum())
    if total < min_steps:  # stretch to the chunk length: never faster than needed
        need = np.maximum(1, np.round(need * min_steps / total).astype(int))
        while need.sum() < min_steps:
            need[np.argmax(np.abs(np.diff(path, axis=0)).max(1) / need)] += 1
    out = [path[i] + (path[i + 1] - path[i]) * (j / n) for i, n in enumerate(need) for j in range(1, n + 1)]
    return np.asarray(out)


class RuntimeMethod:
    """ARMOR-Policy, ACT-Depth or ACT-Depth blind: the runtime's own tick, unchanged."""

    perceives = True

    def __init__(self, runtime: Runtime, blind: bool = False):
        self.runtime = runtime
        self.blind = blind

    def reset(self) -> None:
        self.runtime.perception.forget()  # an episode's obstacles must not appear in the next one

    def decide(self, snap: Snapshot, history: JointHistory, goal, now: float) -> Decision:
        if self.blind:
            snap = blinded(snap)
        t0 = time.perf_counter()
        res = self.runtime.tick(snap, history, goal, now)
        return Decision(res.command, time.perf_counter() - t0, True)


class TrajectoryMethod:
    """A method that plans a whole trajectory and keeps it until it has to change it.

    The trajectory's remaining points are sent each tick through the runtime's command path
    (``Safety.clamp`` from the current pose, :class:`Command`), so the executor sees the same
    kind of command from every method.
    """

    perceives = False

    def __init__(self, robot: RobotModel, chunk: int, dt: float):
        self.robot = robot
        self.safety = default_safety(robot)
        self.chunk = chunk
        self.dt = dt
        self.seq = 0
        self.reset()

    def reset(self) -> None:
        self.plan_t = None  # tick time the current trajectory starts at
        self.traj = None  # (n, 14) targets at plan_t + dt, plan_t + 2 dt, ...

    def remaining(self, now: float) -> np.ndarray:
        i = int(round((now - self.plan_t) / self.dt))
        return self.traj[min(i, len(self.traj) - 1):] if i < len(self.traj) else self.traj[-1:]

    def command(self, snap: Snapshot, q_now: np.ndarray, traj: np.ndarray | None, reason: str = "") -> Command:
        self.seq += 1
        if traj is None:
            return self.safety.hold(self.seq, snap.t, q_now, self.dt, reason)
        pos, vel, clamped = self.safety.clamp(traj, q_now, self.dt)
        return Command(self.seq, snap.t, self.dt, pos, vel, False, "", 0, clamped)


class StraightLine(TrajectoryMethod):
    """The joint-space line from the start to the goal, at the limits' pace or over one chunk. Blind by design."""

    def decide(self, snap, history, goal, now) -> Decision:
        t0 = time.perf_counter()
        q = history.latest
        planned = self.traj is None
        if planned:
            self.plan_t = now
            self.traj = time_scaled(np.stack([q, self.robot.clip(goal)]), self.safety.vmax, self.dt, self.chunk)
        cmd = self.command(snap, q, self.remaining(now))
        return Decision(cmd, time.perf_counter() - t0, planned)


class Hold(TrajectoryMethod):
    """Stay at the start pose (a third of the test goals lie within 10 cm of it)."""

    def decide(self, snap, history, goal, now) -> Decision:
        t0 = time.perf_counter()
        cmd = self.command(snap, history.latest, None, "hold baseline")
        return Decision(cmd, time.perf_counter() - t0, self.traj is None)


class RRTMethod(TrajectoryMethod):
    """OMPL RRT-Connect on the perceived cloud, time-scaled to the velocity limits.

    Each tick the remaining trajectory is checked against the newest cloud (the same sphere
    model and margin the planner uses); it replans from the current pose only when the check
    fails or no trajectory exists yet, and holds while no path is found.
    """

    perceives = True

    def __init__(self, robot: RobotModel, perception: Perception, chunk: int, dt: float, time_limit_s: float,
                 seed: int = 0):
        from ..baselines.sampling import SamplingPlanner

        self.perception = perception
        super().__init__(robot, chunk, dt)
        self.planner = SamplingPlanner(robot, horizon=chunk, time_limit_s=time_limit_s, seed=seed)

    def reset(self) -> None:
        super().reset()
        self.perception.forget()  # the same obstacle memory as the runtime's, one episode at a time

    def decide(self, snap, history, goal, now) -> Decision:
        from scipy.spatial import cKDTree

        from ..baselines.sampling import prune_points

        t0 = time.perf_counter()
        q = history.latest
        cloud = self.perception.cloud(snap, history.at(snap.frame_time), q)
        planned = False
        if self.traj is not None:
            pts = prune_points(cloud.points)
            tree = cKDTree(pts) if len(pts) else None
            if not self.planner.segment_clear(np.vstack([q, self.remaining(now)]), tree):
                self.traj = None
        if self.traj is None:
            planned = True
            res = self.planner.plan(q, goal, cloud.points)
            if res.solved:
                self.plan_t = now
                self.traj = time_scaled(res.waypoints, self.safety.vmax, self.dt, self.chunk)
        if self.traj is None:
            cmd = self.command(snap, q, None, "RRT-Connect found no path in time")
        else:
            cmd = self.command(snap, q, self.remaining(now))
        return Decision(cmd, time.perf_counter() - t0, planned)
