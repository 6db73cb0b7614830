"""The executors against each other: closed-loop time to reach a goal, per kind of chunk source.

Four planners, each asked again every tick at 15 Hz with the same goal, as the runtime does:
the free-motion expert (``sim.experts``: the chunk interpolates linearly from the current pose
to the goal over k = 15 steps, i.e. it reaches the goal in one second); a chunk from rest
(minimum-jerk pace); the expert's chunk with its first pose 0.065 rad off sideways, the shipped
policy's first-pose guess (executor.py, ``anchor``); and the shipped policy itself (no obstacles,
no depth, z = 0), whose open-loop reference is chunk after chunk, each from the last one's end. The robot is an ideal
position servo at the first point of each command (what ``service.loop.virtual_joint_state``
gives at the next tick). Each executor shapes the chunks, then ``Safety.clamp`` applies the
URDF velocity limits, exactly as in ``Runtime.tick``.

Printed per executor over 48 start/goal pairs (random, as in the ranker benchmark's scenes):
the closed-loop time to bring both hands within 2 cm (and within the paper's 10 cm) of the
goal's hand positions, divided by the open-loop chunk's time to do the same; how many pairs
reached it within 3 s; and the largest joint speed over its URDF limit (must stay <= 1).
Target: ratio <= 1.3 for the executor the runtime uses by default (retime, anchored).
"""

from __future__ import annotations

import numpy as np

from armor_runtime.planning.executor import KINDS, Executor
from armor_runtime.planning.safety import Safety
from armor_runtime.robot.model import RobotModel
from armor_runtime.service.config import ExecutorConfig

RATE_HZ = 15.0
CHUNK = 15
PAIRS = 48
MAX_S = 3.0
TOLERANCES_M = (0.02, 0.10)


def straight_line(q, goal, k=CHUNK):
    """The free-motion expert's chunk from ``q``: ``(k, 14)``."""
    s = (np.arange(1, k + 1) / k)[:, None]
    return q + s * (goal - q)


def min_jerk(q, goal, k=CHUNK):
    """A chunk that starts from rest (minimum-jerk pace, Flash & Hogan 1985), as a human motion
    from standstill does: the case where every re-planned chunk restarts slowly."""
    tau = np.arange(1, k + 1) / k
    s = (10 * tau**3 - 15 * tau**4 + 6 * tau**5)[:, None]
    return q + s * (goal - q)


def guessing(q, goal, k=CHUNK):
    """The expert's chunk with its first pose 0.065 rad off sideways, the offset fading out by its
    end: what the shipped policy does (it sees no velocity and guesses one). The sideways
    direction is fixed per goal, as the policy's guess is a function of the pose and goal."""
    rng = np.random.default_rng(np.abs(goal * 1e6).astype(np.int64) % 2**31)
    side = rng.standard_normal(len(q))
    way = goal - q
    side -= (side @ way) / max(way @ way, 1e-12) * way
    offset = 0.065 * side / np.linalg.norm(side)
    return straight_line(q, goal, k) + (1.0 - np.arange(k) / (k - 1))[:, None] * offset


class ShippedPolicy:
    """The shipped ONNX policy as a planner: no obstacles and no depth (every zone invalid), z = 0."""

    def __init__(self):
        from armor_runtime.planning.policy import PolicyModel

        self.model = PolicyModel.load()
        m, (h, w) = self.model.info.n_sensors, self.model.info.image_hw
        self._empty = np.zeros((m, h, w))
        self._z = np.zeros((1, self.model.info.latent_dim), np.float32)

    def __call__(self, q, goal, k=CHUNK):
        return self.model.run(q, goal, self._empty, self._empty, self._z)[0, :k].astype(np.float64)

    def open_loop(self, q, goal, seconds=MAX_S):
        """Chunk after chunk, each from the last one's end: the policy's own pace."""
        out = []
        for _ in range(int(np.ceil(seconds))):
            c = self(q, goal)
            out.append(c)
            q = c[-1]
        return np.vstack(out)


PLANNERS = {"straight-line expert": straight_line, "minimum-jerk chunk from rest": min_jerk,
            "expert with a sideways first-pose guess": guessing}
VARIANTS = [(k, k, True) for k in KINDS] + [("retime, no anchor", "retime", False)]  # (label, kind, anchor)


def pairs(robot, rng, n=PAIRS):
    span = robot.upper - robot.lower
    out = []
    for _ in range(n):
        q0 = robot.lower + span * rng.uniform(0.35, 0.65, robot.n_joints)
        goal = np.clip(q0 + rng.normal(0, 0.4, robot.n_joints), robot.lower, robot.upper)
        out.append((q0, goal))
    return out


def first_within(robot, traj, goal, tol) -> int | None:
    """Index of the first pose of ``traj (T, 14)`` with both hands within ``tol`` of the goal's."""
    err = np.linalg.norm(robot.hand_positions(traj) - robot.hand_positions(goal)[None], axis=-1).max(1)
    hit = np.flatnonzero(err <= tol)
    return int(hit[0]) if hit.size else None


def closed_loop(robot, safety, executor, q0, goal, max_s=MAX_S, planner=straight_line):
    """Executed poses ``(T, 14)`` (one per tick, after the tick's command) from ``q0``."""
    dt = 1.0 / RATE_HZ
    q = q0.copy()
    executed = []
    for i in range(int(round(max_s * RATE_HZ))):
        t = i * dt
        chunk = planner(q, goal)
        traj, adopted = executor.shape(chunk, q, t)
        pos, vel, _ = safety.clamp(traj, q, dt)
        executor.sent(t, pos, vel, adopted)
        q = pos[0].copy()
        executed.append(q)
    return np.array(executed)


def compare(robot, variants=VARIANTS, seed=0, planner=straight_line):
    """Per executor ``(label, kind, anchor)``: ratios per tolerance (NaN where never reached), max speed ratio."""
    safety = Safety(robot)
    dt = 1.0 / RATE_HZ
    cfg = ExecutorConfig()
    work = pairs(robot, np.random.default_rng(seed))
    out = {}
    for label, kind, anchor in variants:
        ratios = {tol: [] for tol in TOLERANCES_M}
        vmax_ratio = 0.0
        for q0, goal in work:
            ex = Executor(kind, dt, safety.vmax, CHUNK, cfg.ensemble_m, cfg.commit_steps, cfg.accel_rad_s2,
                          cfg.decel_rad_s2, anchor)
            run = closed_loop(robot, safety, ex, q0, goal, planner=planner)
            speeds = np.abs(np.diff(np.vstack([q0, run]), axis=0)) / dt
            vmax_ratio = max(vmax_ratio, float((speeds / robot.velocity_limit).max()))
            open_loop = planner.open_loop(q0, goal) if hasattr(planner, "open_loop") else planner(q0, goal)
            for tol in TOLERANCES_M:
                i_open = first_within(robot, open_loop, goal, tol)
                i_closed = first_within(robot, run, goal, tol)
                if i_open is None:  # the expert itself does not get there (limits): not a pair to judge
                    continue
                ratios[tol].append(np.nan if i_closed is None else (i_closed + 1) / (i_open + 1))
        out[label] = (ratios, vmax_ratio)
    return out


def main() -> None:
    robot = RobotModel.load()
    for name, planner in PLANNERS.items():
        _report(robot, name, planner)
    _report(robot, "shipped policy (no obstacles, z = 0)", ShippedPolicy())


def _report(robot, name, planner) -> None:
    print(f"{name}, {PAIRS} start/goal pairs, {RATE_HZ:g} Hz, chunk {CHUNK}; time to reach relative to the "
          f"open-loop chunk (target <= 1.3), pairs reached within {MAX_S:g} s")
    for kind, (ratios, vmax_ratio) in compare(robot, planner=planner).items():
        parts = []
        for tol, r in ratios.items():
            r = np.array(r)
            ok = np.isfinite(r)
            med = np.median(r[ok]) if ok.any() else np.nan
            worst = np.max(r[ok]) if ok.any() else np.nan
            parts.append(f"{tol * 100:.0f} cm: reached {ok.sum()}/{len(r)}, ratio median {med:.2f} max {worst:.2f}")
        print(f"  {kind:17s} " + " | ".join(parts) + f" | peak joint speed {vmax_ratio:.2f} x limit")
