"""The control loop: one tick per snapshot, perceive -> plan -> rank -> check -> send.

A tick takes the newest snapshot, builds the point cloud with each sensor placed at the
joint state of its frame, asks the policy for N candidates in one batch, ranks them, shapes
the winner into the command stream (executor.py: the command continues the previous one
instead of restarting from rest), applies the safety rules and limits, and sends one
command. When every candidate collides it first refines the candidates and the straight line
against the cloud (refine.py, ``[refine]``) and sends the shortest refined chunk the ranker's
own clearance test passes; when none passes it holds, and after ``[recovery] after_s`` tries a
checked way out (recovery.py). Every stage is timed into a histogram
(stagetiming.py): ``assemble`` (getting the snapshot), ``perceive``, ``infer``, ``rank``,
``refine`` (dead-end ticks only), ``send``, and the whole ``tick``.

:class:`Runtime` is the tick with all I/O outside it (it takes the snapshot, the joint
history, the goal and a clock), so tests and replays drive it directly.
:class:`~armor_runtime.service.loop.ControlLoop` paces it at ``rate_hz`` against a live
snapshot source and the robot link.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from armor_runtime.core.command import Command
from armor_runtime.core.joints import JointHistory
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.core.stagetiming import StageTimes
from armor_runtime.planning.executor import Executor
from armor_runtime.planning.perception import Perception, PointCloud
from armor_runtime.planning.policy import PolicyModel
from armor_runtime.planning.ranker import Ranker, Ranking, finite_rows
from armor_runtime.planning.recovery import Recovery
from armor_runtime.planning.refine import Refiner
from armor_runtime.planning.safety import Safety
from armor_runtime.planning.sampler import Planner
from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import load_constellation
from armor_runtime.sensors.fingerprint import content_hash

if TYPE_CHECKING:  # for the annotation only: planning does not depend on the service (see from_config)
    from armor_runtime.service.config import RuntimeConfig

log = logging.getLogger("armor.control")


@dataclass(frozen=True)
class TickResult:
    command: Command
    cloud: PointCloud | None
    ranking: Ranking | None
    times: dict[str, float]
    candidates: np.ndarray | None = None  # (N, k, 14) the planner's batch (for observers such as the view)
    refined: np.ndarray | None = None  # (k, 14) the refined chunk sent this tick, if one was (for the view)


class Runtime:
    """Everything a tick needs, built once from the configuration.

    :meth:`from_config` builds the configured executor and recovery (defaults: ``retime`` and
    recovery on, refinement as ``[refine]`` says); constructed directly without them, the runtime
    sends each winner as it is (``replan``) and only holds in a dead end, as before issue #15."""

    def __init__(self, robot: RobotModel, perception: Perception, planner: Planner, ranker: Ranker,
                 safety: Safety, deadline_s: float, check_deadline: bool = True, executor: Executor | None = None,
                 recovery: Recovery | None = None, refiner: Refiner | None = None):
        self.robot = robot
        self.perception = perception
        self.planner = planner
        self.ranker = ranker
        self.safety = safety
        self.deadline_s = float(deadline_s)
        self.check_deadline = check_deadline
        self.dt = 1.0 / planner.rate_hz
        self.times = StageTimes()
        self.seq = 0
        self.ticks = 0
        self.holds = 0
        self.deadline_misses = 0
        self.last_hold_reason = ""
        self.executor = executor or Executor("replan", self.dt, safety.vmax, planner.chunk)
        self.recovery = recovery or Recovery(planner, ranker, robot, safety.lower, safety.upper, enabled=False)
        self.refiner = refiner  # None or disabled: a dead end holds (then recovery), as before issue #27
        self.mode = "plan"  # "plan", "refine", "hold" or "recovery:<strategy>" for the last command

    @classmethod
    def from_config(cls, cfg: RuntimeConfig, check_deadline: bool = True) -> Runtime:
        """Every stage built by its own ``from_config`` from its table of ``cfg``.

        ``cfg`` is a :class:`~armor_runtime.service.config.RuntimeConfig`; this module names
        that type for the annotation only. The stages' tables (``PlannerConfig``,
        ``RankerConfig``, ...) live beside the stages, so planning needs nothing of the service
        at run time; only ``[robot]`` (which files to load) and the deadline (from ``[loop]``)
        come from the service's own tables, read here as plain attributes."""
        robot = RobotModel.from_config(cfg.robot)
        const = load_constellation(cfg.robot.constellation or robot.spec.constellation(), robot)
        policy = PolicyModel.from_config(cfg.planner, expected_hash=content_hash(robot, const),
                                         joint_names=robot.joint_names)
        planner = Planner.from_config(cfg.planner, policy)
        planner.warmup()
        ranker = Ranker.from_config(cfg.ranker, robot, where=f"{cfg.path or '<config>'}: [ranker]")
        safety = Safety.from_config(cfg.safety, robot)
        executor = Executor.from_config(cfg.executor, 1.0 / planner.rate_hz, safety.vmax, planner.chunk)
        recovery = Recovery.from_config(cfg.recovery, planner, ranker, robot, safety.lower, safety.upper)
        refiner = Refiner.from_config(cfg.refine, robot, ranker, safety.lower, safety.upper, safety.vmax,
                                      1.0 / planner.rate_hz)
        return cls(robot, Perception.from_config(cfg.perception, robot, const), planner, ranker, safety,
                   cfg.deadline_s, check_deadline, executor, recovery, refiner)

    def _hold(self, t_plan: float, q_now, reason: str) -> Command:
        """A hold command (counted where it is sent: a tick replaces a dead end's hold by a deadline hold)."""
        self.executor.stopped()
        self.mode = "hold"
        if re.sub(r"[-+]?\d+(\.\d+)?", "#", reason) != re.sub(r"[-+]?\d+(\.\d+)?", "#", self.last_hold_reason or ""):
            log.warning("hold: %s", reason)  # once per kind of reason: its numbers (SDF, ms) change every tick
        self.last_hold_reason = reason
        return self.safety.hold(self.seq, t_plan, q_now, self.dt, reason)

    def hold_now(self, q_now, reason: str, t_plan: float = float("nan")) -> Command:
        """A hold outside a tick (start-up, shutdown)."""
        self.seq += 1
        self.holds += 1
        return self._hold(t_plan, q_now, reason)

    def tick(self, snap: Snapshot, history: JointHistory, goal, now: float,
             clock: Callable[[], float] = time.perf_counter, assemble_s: float = 0.0) -> TickResult:
        """Plan one command from ``snap``. ``now`` is host monotonic time (for the joint-state age)."""
        t0 = clock()
        times = {"assemble": assemble_s}
        self.seq += 1
        self.ticks += 1
        q_now = history.latest
        age = now - history.latest_time if q_now is not None else float("inf")
        problem = self.safety.input_problem(q_now, age, goal, snap.n_stale)
        cloud = ranking = cands = refined = None
        if problem is None:
            cloud = self.perception.cloud(snap, history.at(snap.frame_time), q_now)
            t1 = clock()
            cands = self.planner.plan(q_now, goal, snap)
            finite = finite_rows(cands)  # a broken model's NaN rows: never chosen (ranker), never seeds
            broken = not finite.any()
            t2 = clock()
            ranking = self.ranker.rank(cands, cloud.points, goal, q_now)
            t3 = clock()
            times.update(perceive=t1 - t0, infer=t2 - t1, rank=t3 - t2)
            refiner = self.refiner if self.refiner is not None and self.refiner.enabled else None
            if ranking.winner is None and refiner is not None and not broken:
                refined = self._refine(snap, goal, q_now, cloud, cands[finite], ranking.min_sdf[finite], clock)
                times["refine"] = clock() - t3
            if broken:  # the model, not the scene: no refinement or recovery starts from its output
                cmd = self._hold(snap.t, q_now, f"the policy returned non-finite joint values for all {len(cands)} "
                                                "candidates (the model file is broken or was exported wrongly)")
            elif ranking.winner is None and refined is not None:
                cmd = self._move(refined, -1, snap.t, q_now, cloud, "refine")
            elif ranking.winner is None:
                cmd = self._dead_end(snap, history, goal, q_now, cloud, cands, ranking)
            else:
                way = self.recovery.continuing(q_now, np.asarray(goal, float), snap, cloud.points)
                if way is not None:
                    cmd = self._move(way.trajectory, -1, snap.t, q_now, cloud, "recovery:" + way.strategy)
                else:
                    self.recovery.clear()
                    cmd = self._move(cands[ranking.winner], ranking.winner, snap.t, q_now, cloud, "plan")
            elapsed = clock() - t0 + assemble_s
            if self.check_deadline and elapsed > self.deadline_s:
                self.deadline_misses += 1
                cmd = self._hold(snap.t, q_now, f"tick took {elapsed * 1e3:.1f} ms "
                                                f"(deadline {self.deadline_s * 1e3:.1f} ms)")
        else:  # a safety rule: hold now; a dead end's wait keeps running (recovery.due)
            cmd = self._hold(snap.t, q_now, problem)
        if cmd.hold:
            self.holds += 1
        else:
            self.last_hold_reason = ""
        if self.refiner is not None and self.mode != "refine":
            self.refiner.forget()  # the warm start continues only a refined chunk that was sent
        return TickResult(cmd, cloud, ranking, times, cands, refined if self.mode == "refine" else None)

    def _refine(self, snap: Snapshot, goal, q_now, cloud: PointCloud, cands, min_sdf, clock) -> np.ndarray | None:
        """Every candidate collides: refine them and the straight line (refine.py); the chunk to
        send, clear by the ranker's own test, or None (then the dead end goes on as before)."""
        ref = self.refiner
        res = ref.refine(q_now, np.asarray(goal, float), cloud.points, snap.t, cands, min_sdf, clock,
                         seen=self.perception.seen_free)
        if res.trajectory is None:
            if self.mode == "refine":
                log.info("refine: no refined chunk clear (%d seeds, closest SDF %+.3f m)", res.tried, res.min_sdf)
            return None
        if self.mode != "refine":
            log.info("refine: %s seed won (moved %.3f rad, SDF %+.3f m, %d of %d clear, %d iterations)",
                     res.seed, res.moved_rad, res.min_sdf, res.clear, res.tried, res.iterations)
        self.recovery.clear()  # moving again: a later dead end waits its after_s afresh
        ref.won(snap.t, goal, res.trajectory)
        return res.trajectory

    def _move(self, chunk: np.ndarray, candidate: int, t_plan: float, q_now, cloud: PointCloud, mode: str) -> Command:
        """Shape ``chunk`` into the command stream, re-check what the executor made of it, clamp, send."""
        traj, adopted = self.executor.shape(chunk, q_now, t_plan)
        if traj is not chunk:
            sdf = self.ranker.min_sdf(traj[None], cloud.points, q_now)
            if not self.ranker.is_clear(sdf)[0]:  # the shaped trajectory was never ranked: it must be clear too
                self.executor.fallbacks += 1
                self.executor.drop_commitment()
                traj, adopted = chunk, True
        if not np.isfinite(traj).all():  # the last gate before the robot: whatever made it, it does not leave
            self.executor.drop_commitment()
            return self._hold(t_plan, q_now, "the trajectory to send has non-finite joint values")
        pos, vel, clamped = self.safety.clamp(traj, q_now, self.dt)
        self.executor.sent(t_plan, pos, vel, adopted)
        self.mode = mode
        return Command(self.seq, t_plan, self.dt, pos, vel, False, "", candidate, clamped)

    def _dead_end(self, snap: Snapshot, history: JointHistory, goal, q_now, cloud: PointCloud, cands,
                  ranking) -> Command:
        """Every candidate collides: hold, and after ``recovery.after_s`` try a checked way out."""
        margin = f" or comes within {self.ranker.clearance:.3f} m" if self.ranker.clearance > 0 else ""
        closest = f"every candidate collides{margin} (closest SDF {float(ranking.min_sdf.max()):+.3f} m)"
        rec = self.recovery
        if not rec.due(snap.t, goal):
            wait = f"; recovery in {rec.waiting_s(snap.t):.1f} s" if rec.enabled else ""
            return self._hold(snap.t, q_now, closest + wait)
        way, tried = rec.find(q_now, np.asarray(goal, float), snap, cloud.points, ranking, cands, history)
        if way is None:
            return self._hold(snap.t, q_now, closest + "; recovery found no clear way out (" + "; ".join(tried) + ")")
        return self._move(way.trajectory, -1, snap.t, q_now, cloud, "recovery:" + way.strategy)

    def finish(self, result: TickResult, send_s: float, tick_s: float) -> None:
        """Record the send stage and the whole tick's time."""
        self.times.add({**result.times, "send": send_s, "tick": tick_s})

    def status(self) -> dict:
        rec = self.recovery
        return {"ticks": self.ticks, "holds": self.holds, "deadline_misses": self.deadline_misses,
                "last_hold_reason": self.last_hold_reason, "candidates": self.planner.candidates,
                "mode": self.mode, "executor": self.executor.kind, "executor_fallbacks": self.executor.fallbacks,
                "recovery": {"enabled": rec.enabled, "active": rec.active, "dead_ends": rec.episodes,
                             "ticks_by_strategy": dict(rec.uses)},
                "refine": self.refiner.status() if self.refiner is not None else {"enabled": False},
                "ranker": self.ranker.kind, "providers": self.planner.policy.providers,
                "stages": self.times.to_json()}
