"""Recovery: a checked way out when every candidate collides, instead of holding until the goal times out.

Why: a hold keeps the same view, so the same candidates come back every tick and the robot
freezes in front of an obstacle for good. The hold stays the immediate answer (the tick that
finds every candidate colliding holds), but after ``after_s`` of continuous dead end the
runtime tries, each tick and in this order (``[recovery] strategies``):

1. ``wider_latent``: the planner again, toward the real goal, with the latent samples drawn
   ``widen`` times wider (the CVAE's rarer modes: detours the prior rarely proposes);
2. ``intermediate_goal``: the planner toward waypoints beside the blockage: from the first
   pose where the least-colliding candidate collides, along the joint-space direction that
   increases clearance fastest (finite differences of the SDF to the nearest points) and a few
   random directions across the way, ``waypoint_rad`` times 1, 2, 3 out; waypoints whose two
   straight legs (here to there, there to the goal) are clear rank first (:meth:`Recovery.waypoints`).
   Candidates: the policy's toward the best three and the straight leg to each, and (once a
   waypoint is reached) the straight line to the goal itself. A waypoint, once moving, is kept
   until reached or until none of its candidates is clear;
3. ``retreat``: candidates without the policy that increase clearance: back along the path the
   arms came (the joint history, up to ``retreat_s`` back) and straight away from the nearest
   points (the same clearance direction, at the current pose).

Every candidate of every strategy is scored by the same ranker against the tick's cloud; one
whose smallest SDF is <= 0 is never chosen. The policy-made ways out (wider latent,
intermediate goals) must keep ``clearance_m`` (5 cm) from every point, more than the
perception's self-filter margin (3 cm): points that close to the robot's current pose are
dropped as the robot itself, so an obstacle the arm has come that close to is invisible, and
a way out that hugs an obstacle would walk into it (the demo did, 5 cm deep, before this
margin). Retreats need only SDF > 0, but must end with more clearance than the current pose.
The first strategy with a clear candidate moves the robot; if none has one, the robot keeps
holding and the hold reason says what was tried. Recovery ends the first
tick the ordinary plan has a winner, or when the goal changes. The safety rules before planning
(stale sensors, no goal, joint-state age, deadline) are not touched: they hold within the
tick; they do not restart the dead end's wait.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from armor_runtime.core.settings import setting
from armor_runtime.planning.costkernel import point_sdf
from armor_runtime.planning.ranker import select
from armor_runtime.robot.clearance import is_clear

log = logging.getLogger("armor.control.recovery")  # under armor.control: one level setting for both

STRATEGIES = ("wider_latent", "intermediate_goal", "retreat")


@dataclass(frozen=True)
class RecoveryConfig:
    """``[recovery]`` of the runtime configuration: what to do when every candidate collides."""

    enabled: bool = True
    after_s: float = setting(0.5, ge=0, le=60)  # hold this long before trying a way out
    strategies: tuple[str, ...] = setting(STRATEGIES, each_of=STRATEGIES)  # tried in this order
    widen: float = setting(3.0, ge=1, le=100)  # wider_latent: latent scale factor
    waypoint_rad: float = setting(0.25, gt=0, le=3)  # intermediate_goal: waypoint step along the clearance direction
    retreat_s: float = setting(1.0, gt=0, le=10)  # retreat: how far back along the executed path (seconds of history)
    retreat_rad: float = setting(0.2, gt=0, le=3)  # retreat: how far away from the nearest points
    # wider_latent and intermediate_goal keep this from every point: more than the self-filter
    # margin, within which an obstacle is invisible (docs/runtime.md "Recovery")
    clearance_m: float = setting(0.05, ge=0, le=1)


@dataclass(frozen=True)
class Way:
    """A way out: the trajectory to execute and which strategy found it."""

    trajectory: np.ndarray  # (k, 14)
    strategy: str
    min_sdf: float
    detail: str = ""


class Recovery:
    def __init__(self, planner, ranker, robot, lower, upper, after_s: float = 0.5, widen: float = 3.0,
                 waypoint_rad: float = 0.25, retreat_s: float = 1.0, retreat_rad: float = 0.2,
                 strategies=STRATEGIES, enabled: bool = True, clearance_m: float = 0.05):
        bad = [s for s in strategies if s not in STRATEGIES]
        if bad:
            raise ValueError(f"unknown recovery strategy {bad[0]!r} (known: {', '.join(STRATEGIES)})")
        self.planner = planner
        self.ranker = ranker
        self.robot = robot
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.after_s = float(after_s)
        self.widen = float(widen)
        self.waypoint_rad = float(waypoint_rad)
        self.retreat_s = float(retreat_s)
        self.retreat_rad = float(retreat_rad)
        self.strategies = tuple(strategies)
        self.enabled = bool(enabled)
        self.clearance = float(clearance_m)
        self.stuck_since: float | None = None
        self.active = ""  # the strategy moving the robot now ("" when none)
        self.waypoint: np.ndarray | None = None
        self.goal: np.ndarray | None = None  # the goal of the current dead end
        self._turn = 0  # round-robin over the strategies, from the first at each dead end
        self.uses = {s: 0 for s in STRATEGIES}  # ticks each strategy moved the robot
        self.episodes = 0  # dead ends entered

    @classmethod
    def from_config(cls, table: RecoveryConfig, planner, ranker, robot, lower, upper) -> Recovery:
        """The configured recovery around ``planner`` and ``ranker``, within the joint limits ``lower, upper``."""
        return cls(planner, ranker, robot, lower, upper, table.after_s, table.widen, table.waypoint_rad,
                   table.retreat_s, table.retreat_rad, table.strategies, table.enabled, table.clearance_m)

    # -- state ---------------------------------------------------------------------------
    def clear(self) -> None:
        """The ordinary plan has a winner again (or a safety rule holds): recovery is over."""
        if self.active:
            log.info("recovery: %s done, back to the ordinary plan", self.active)
        self.stuck_since = None
        self.active = ""
        self.waypoint = None
        self._turn = 0

    def due(self, t: float, goal=None) -> bool:
        """Note a dead end at ``t`` toward ``goal``; True once it has lasted ``after_s``.

        A hold for another reason in between (a stale sensor, an old joint state) does not
        restart the wait, so a loaded machine cannot keep recovery from ever starting; a new
        goal does."""
        if goal is not None:
            goal = np.asarray(goal, float)
            if self.goal is not None and (self.goal.shape != goal.shape or np.abs(self.goal - goal).max() > 1e-9):
                self.clear()
            self.goal = goal.copy()
        if self.stuck_since is None:
            self.stuck_since = float(t)
            self.episodes += 1
        return self.enabled and t - self.stuck_since >= self.after_s - 1e-9

    def waiting_s(self, t: float) -> float:
        return max(0.0, self.after_s - (t - (self.stuck_since if self.stuck_since is not None else t)))

    # -- the ways out ----------------------------------------------------------------------
    def find(self, q_now, goal, snap, points, ranking, cands, history) -> tuple[Way | None, list[str]]:
        """A clear way out; also what each tried strategy found.

        Each tick tries the strategy that worked last tick (if any) and then the next one in
        ``strategies`` order, round-robin from the first: at most two per tick, because each
        costs one or more policy runs and a tick has one sensor period (the first tick of a
        dead end tries the first strategy, the next tick the second, ...)."""
        tried = []
        order = []
        if self.active in self.strategies:  # keep going with what worked last tick
            order.append(self.active)
        nxt = self.strategies[self._turn % len(self.strategies)]
        self._turn += 1
        if nxt not in order:
            order.append(nxt)
        for name in order:
            way, note = getattr(self, "_" + name)(q_now, goal, snap, points, ranking, cands, history)
            tried.append(f"{name}: {note}")
            if way is not None:
                if way.strategy != self.active:
                    log.warning("recovery: %s (%s, closest SDF %+.3f m)", way.strategy, way.detail, way.min_sdf)
                self.active = way.strategy
                self.uses[way.strategy] += 1
                return way, tried
        self.active = ""
        return None, tried

    def _best(self, trajs, points, goal, strategy: str, detail: str, q_now, need_gain: float | None = None):
        cost, min_sdf = self.ranker.scored(trajs, points, q_now)
        if need_gain is not None:  # retreats: clear, and ending with more clearance than now
            end_sdf = self.ranker.min_sdf(trajs[:, -1:], points)
            ok = is_clear(min_sdf, 0.0) & is_clear(end_sdf, need_gain)
            if not ok.any():
                return None, f"{len(trajs)} tried, none clear and opening clearance"
            i = int(np.argmax(np.where(ok, end_sdf, -np.inf)))
            return Way(trajs[i], strategy, float(min_sdf[i]), detail), f"clear (end clearance {end_sdf[i]:.3f} m)"
        winner, _, _ = select(cost, min_sdf, trajs[:, -1], goal, self.ranker.goal_slack, self.clearance)
        if winner is None:
            return None, f"{len(trajs)} candidates, closest SDF {float(min_sdf.max()):+.3f} m"
        return Way(trajs[winner], strategy, float(min_sdf[winner]), detail), "clear"

    def _wider_latent(self, q_now, goal, snap, points, ranking, cands, history):
        p = self.planner
        z = p.latents(snap.seq + 0x9E3779B9)  # a different draw than this tick's ordinary one
        z *= self.widen
        trajs = p.policy.run(q_now, goal, *_images(snap), z).astype(np.float64)
        trajs = np.clip(trajs, self.lower, self.upper)
        return self._best(trajs, points, goal, "wider_latent", f"latent scale x{self.widen:g}", q_now)

    def clearance_direction(self, q: np.ndarray, points: np.ndarray, h: float = 0.02) -> np.ndarray | None:
        """Unit joint-space direction that raises the soft-minimum SDF to ``points`` at ``q`` fastest."""
        if len(points) == 0:
            return None
        n = len(q)  # the robot's arm-joint count
        j = np.arange(n)
        qs = np.repeat(q[None], 2 * n, 0)  # each joint stepped up (first n) and down (last n)
        qs[j, j] += h
        qs[n + j, j] -= h
        qs = np.clip(qs, self.lower, self.upper)
        centers = self.robot.sphere_centers(np.vstack([q[None], qs]))  # (2n + 1, S, 3)
        radius = self.robot.spheres.radius
        near = _nearest_points(centers[0], radius, points, 64)
        d = np.stack([point_sdf(near, c, radius) for c in centers])  # (2n + 1, P): each pose's SDF per point
        soft = -0.02 * np.log(np.exp(-(d - d.min()) / 0.02).sum(1))  # soft minimum per pose
        span = qs[j, j] - qs[n + j, j]  # the clipped finite-difference step of each joint
        grad = np.where(span > 0, (soft[1 : n + 1] - soft[n + 1 :]) / np.maximum(span, 1e-9), 0.0)
        n = np.linalg.norm(grad)
        return None if n < 1e-9 else grad / n

    def waypoints(self, q_now, goal, points, ranking, cands, seq: int) -> np.ndarray:
        """Waypoints beside the blockage, best first ``(M, 14)``.

        Around the first colliding pose of the least-colliding candidate: the clearance
        direction there and a few random joint-space directions across the way to the goal,
        each at 1, 2 and 3 times ``waypoint_rad``. A waypoint ranks first when both straight
        legs, here to it and from it to the goal, are clear in this tick's cloud, shorter
        detours before longer; then by the larger smallest SDF of its two legs."""
        i = int(np.argmax(ranking.min_sdf))
        sdf_steps = self.ranker.min_sdf(cands[i][:, None], points)
        hit = np.flatnonzero(sdf_steps <= 0)
        q_hit = cands[i][hit[0]] if hit.size else cands[i][-1]
        dirs = []
        clear_dir = self.clearance_direction(q_hit, points)
        if clear_dir is not None:
            dirs.append(clear_dir)
        way = goal - q_now
        way /= max(np.linalg.norm(way), 1e-9)
        rnd = np.random.default_rng([int(seq) & 0xFFFFFFFF, 15]).standard_normal((6, len(q_now)))
        rnd -= (rnd @ way)[:, None] * way[None]  # across the way to the goal
        dirs += list(rnd / np.linalg.norm(rnd, axis=1, keepdims=True))
        wps = np.clip(np.array([q_hit + self.waypoint_rad * m * d for d in dirs for m in (1, 2, 3)]),
                      self.lower, self.upper)
        k = cands.shape[1]
        s = (np.arange(1, k + 1) / k)[None, :, None]
        leg1 = q_now[None, None] + s * (wps[:, None] - q_now[None, None])
        leg2 = wps[:, None] + s * (goal[None, None] - wps[:, None])
        worst = np.minimum(self.ranker.min_sdf(leg1, points, q_now), self.ranker.min_sdf(leg2, points, wps))
        length = np.linalg.norm(wps - q_now, axis=1) + np.linalg.norm(goal - wps, axis=1)
        order = np.lexsort((length, -worst, ~is_clear(worst, self.clearance)))  # clear both ways, short, roomy
        return wps[order]

    def continuing(self, q_now, goal, snap, points) -> Way | None:
        """While a waypoint is being approached, keep approaching it even when the ordinary plan
        is clear again: the view from half-way round is not the view from the waypoint, and
        turning back to the goal early walks into the same dead end. None when there is no
        waypoint, it is reached, or none of its candidates is clear (recovery is then over)."""
        if self.active != "intermediate_goal" or self.waypoint is None:
            return None
        if np.linalg.norm(self.waypoint - q_now) <= 0.05:
            return None
        p = self.planner
        z = p.latents(snap.seq + 0x7F4A7C15)[: min(4, p.candidates)]
        trajs = p.policy.run(q_now, self.waypoint, *_images(snap), z).astype(np.float64)
        trajs = np.clip(np.concatenate([trajs, _line(q_now, self.waypoint, trajs.shape[1])[None]]), self.lower,
                        self.upper)
        min_sdf = self.ranker.min_sdf(trajs, points, q_now)
        clear = is_clear(min_sdf, self.clearance)
        if not clear.any():
            return None
        i = int(np.argmin(np.where(clear, _path_length(q_now, trajs), np.inf)))
        self.uses["intermediate_goal"] += 1
        return Way(trajs[i], "intermediate_goal", float(min_sdf[i]), "approaching the waypoint")

    def _intermediate_goal(self, q_now, goal, snap, points, ranking, cands, history):
        p = self.planner
        if self.waypoint is not None and np.linalg.norm(self.waypoint - q_now) > 0.05:
            goals = [self.waypoint]
        else:
            self.waypoint = None
            goals = list(self.waypoints(q_now, goal, points, ranking, cands, snap.seq)[:3])
        m = min(4, p.candidates)
        z = p.latents(snap.seq + 0x7F4A7C15)[:m]
        k = cands.shape[1]
        trajs, owners = [], []
        if self.waypoint is None:  # the straight line to the goal itself first: clear from a waypoint reached
            goals = [np.asarray(goal, float)] + goals
            trajs.append(_line(q_now, goals[0], k)[None])
            owners.append(0)
            first = 1
        else:
            first = 0
        for gi in range(first, len(goals)):  # the policy toward each waypoint, and the straight leg
            g = goals[gi]
            trajs.append(p.policy.run(q_now, g, *_images(snap), z).astype(np.float64))
            trajs.append(_line(q_now, g, k)[None])
            owners += [gi] * (m + 1)
        trajs = np.clip(np.concatenate(trajs), self.lower, self.upper)
        cost, min_sdf = self.ranker.scored(trajs, points, q_now)
        clear = is_clear(min_sdf, self.clearance)
        if not clear.any():
            self.waypoint = None
            return None, f"{len(goals)} waypoints, closest SDF {float(min_sdf.max()):+.3f} m"
        # the best-ranked waypoint with a clear candidate; among its candidates the most direct
        # (the cheapest would be the one veering away from every point, and never arrive)
        owners = np.array(owners)
        i = int(np.argmin(np.where(clear, owners * 1e6 + _path_length(q_now, trajs), np.inf)))
        self.waypoint = goals[owners[i]]
        return Way(trajs[i], "intermediate_goal", float(min_sdf[i]),
                   f"waypoint {np.linalg.norm(self.waypoint - q_now):.2f} rad away"), "clear"

    def _retreat(self, q_now, goal, snap, points, ranking, cands, history):
        k = cands.shape[1]
        s = (np.arange(1, k + 1) / k)[:, None]
        trajs = []
        if history is not None and history.n > 1:
            back = history.at(history.latest_time - self.retreat_s * s[:, 0])  # the executed path, reversed
            if np.linalg.norm(back[-1] - q_now) > 1e-3:
                trajs.append(back)
        direction = self.clearance_direction(q_now, points)
        if direction is not None:
            trajs += [q_now + s * (self.retreat_rad * f * direction) for f in (0.5, 1.0)]
        if not trajs:
            return None, "no executed path and no clearance direction"
        trajs = np.clip(np.array(trajs), self.lower, self.upper)
        now_sdf = self.ranker.min_sdf(q_now[None, None], points)
        return self._best(trajs, points, goal, "retreat", "back along the path or away from the nearest points",
                          q_now, need_gain=float(now_sdf[0]))


def _line(q_now, target, k: int) -> np.ndarray:
    """The straight joint-space chunk ``(k, 14)`` from ``q_now`` to ``target`` (the free-motion expert's)."""
    return q_now[None] + (np.arange(1, k + 1) / k)[:, None] * (np.asarray(target, float) - q_now)[None]


def _path_length(q_now, trajs) -> np.ndarray:
    """Joint-space length of each trajectory ``(M, k, 14)`` from ``q_now``."""
    steps = np.diff(np.concatenate([np.repeat(q_now[None, None], len(trajs), 0), trajs], axis=1), axis=1)
    return np.linalg.norm(steps, axis=-1).sum(1)


def _images(snap):
    valid = snap.valid & ~snap.stale[:, None]
    return np.where(valid, snap.depth_m, 0.0), valid


def _nearest_points(centers: np.ndarray, radius: np.ndarray, points: np.ndarray, m: int) -> np.ndarray:
    """The ``m`` points nearest the robot's surface at one pose (the ones clearance depends on)."""
    if len(points) <= m:
        return points
    d = point_sdf(points, centers, radius)
    return points[np.argpartition(d, m)[:m]]
