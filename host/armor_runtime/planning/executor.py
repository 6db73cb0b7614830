"""The executor: how a stream of chosen chunks becomes one smooth command stream at the tick rate.

Why it exists: the policy's chunks are one second long and start at the current pose with the
pace of the expert data (the free-motion expert covers the distance to the goal in one chunk,
a human motion starts from wherever it is). Re-planned every tick with the same goal, each new
chunk again spreads the remaining distance over a whole second, and the robot only ever
executes its first, slowest fifteenth: the straight-line expert approaches its goal by 1/15
of the remaining distance per tick and never arrives (48/48 open-loop successes, 27/48
re-planned). Four ways to execute, chosen by ``[executor] kind``:

- ``replan``: send the new winner as it is (the old behaviour; the baseline of the benchmark).
- ``ensemble``: ACT's temporal ensembling (Zhao et al. 2023, "Learning Fine-Grained Bimanual
  Manipulation with Low-Cost Hardware", Sec. III-C): every future step is the weighted mean of
  what all chunks still covering it predicted, weight ``exp(-m * i)`` with ``i = 0`` the
  oldest chunk.
- ``commit``: execute ``commit_steps`` steps of a chosen chunk before taking a new one; each
  tick the committed remainder is re-checked against the new cloud, and a remainder that now
  collides is dropped at once for the new winner.
- ``retime`` (default): condition on the current velocity. The new chunk's *path* is kept, its
  *pace* is not restarted: the speed along the path continues from the speed the previous
  command had at this moment, is never slower than the chunk's own pace, accelerates towards
  the chunk's peak pace at ``accel`` and brakes at ``decel`` so as to stop exactly at the
  chunk's last pose (a goal reached, or an emergency-stop pose the policy chose). Every joint
  stays within its velocity limit by slowing the whole step, so the path is unchanged.
  With ``anchor`` (default) the path starts at the current pose: the chunk's offset at its
  first pose is faded out linearly over the chunk (its last pose is kept). Why: the policy
  sees poses, not velocities, so its first pose is a guess at where a moving arm will be one
  step on, the data's typical speed in a direction of its own. The shipped policy's first
  pose lies about 0.065 rad from the current one at 0.4-0.6 cosine to the way to the goal,
  while the rest of the chunk heads for the goal (cosine 0.95). Run as a path, that first
  segment was all the robot ever executed of each chunk, and in the demo it stalled 0.2 m
  short of *reach forward* while moving every tick (docs/runtime.md, "Executor").

Whatever the executor emits (other than the winner itself) is a trajectory the ranker has not
scored; :class:`~armor_runtime.planning.tick.Runtime` re-checks it against the tick's cloud and uses
the winner instead if any of its poses has SDF <= 0.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from armor_runtime.core.settings import setting

KINDS = ("retime", "ensemble", "commit", "replan")


@dataclass(frozen=True)
class ExecutorConfig:
    """``[executor]`` of the runtime configuration (docs/runtime.md, "Executor"): the kinds above."""

    kind: str = setting("retime", choices=KINDS)
    # retime: speed-up towards the chunk's peak pace (joint-space norm)
    accel_rad_s2: float = setting(4.0, gt=0, le=1000)
    decel_rad_s2: float = setting(6.0, gt=0, le=1000)  # retime: braking to stop at the chunk's last pose
    ensemble_m: float = setting(0.1, ge=0, le=10)  # ensemble: weight exp(-m * i), i = 0 the oldest chunk
    commit_steps: int = setting(5, ge=1, le=1000)  # commit: steps executed before a new chunk is taken
    anchor: bool = True  # retime: the path starts at the current pose (the first pose's offset fades out)


class Executor:
    """Keeps what was commanded and shapes the next command. ``vmax (14,)`` rad/s, ``dt`` s."""

    def __init__(self, kind: str, dt: float, vmax: np.ndarray, chunk: int, ensemble_m: float = 0.1,
                 commit_steps: int = 5, accel: float = 4.0, decel: float = 6.0, anchor: bool = True):
        if kind not in KINDS:
            raise ValueError(f"executor kind must be one of {', '.join(KINDS)}, got {kind!r}")
        self.kind = kind
        self.dt = float(dt)
        self.vmax = np.asarray(vmax, float)
        self.chunk = int(chunk)
        self.ensemble_m = float(ensemble_m)
        self.commit_steps = int(commit_steps)
        self.accel = float(accel)
        self.decel = float(decel)
        self.anchor = bool(anchor)
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, positions, velocities) sent
        self._chunks: deque[tuple[float, np.ndarray]] = deque(maxlen=max(1, self.chunk))  # ensemble
        self._commit: tuple[float, np.ndarray] | None = None
        self.fallbacks = 0  # shaped trajectories that failed the re-check

    @classmethod
    def from_config(cls, table: ExecutorConfig, dt: float, vmax: np.ndarray, chunk: int) -> Executor:
        """The configured executor for commands every ``dt`` s within ``vmax`` from chunks of ``chunk`` steps."""
        return cls(table.kind, dt, vmax, chunk, table.ensemble_m, table.commit_steps, table.accel_rad_s2,
                   table.decel_rad_s2, table.anchor)

    # -- what was sent ------------------------------------------------------------------
    def sent(self, t: float, positions: np.ndarray, velocities: np.ndarray, adopted: bool) -> None:
        """Record the command sent at ``t``; ``adopted``: a new chunk was taken for ``commit``."""
        self._last = (float(t), np.asarray(positions, float), np.asarray(velocities, float))
        if adopted:
            self._commit = (float(t), np.asarray(positions, float))

    def stopped(self) -> None:
        """A hold: the robot is at rest; nothing of the previous chunks carries over."""
        self._last = None
        self._commit = None
        self._chunks.clear()

    def _steps_since(self, t0: float, t: float) -> int:
        return max(0, int(round((t - t0) / self.dt)))

    def velocity_now(self, t: float) -> np.ndarray:
        """The commanded joint velocity (rad/s) of the previous command at ``t`` (0 after a hold)."""
        if self._last is None:
            return np.zeros(len(self.vmax))
        t0, _, vel = self._last
        j = self._steps_since(t0, t)
        return vel[j].copy() if j < len(vel) else np.zeros(len(self.vmax))

    # -- shaping -----------------------------------------------------------------------
    def shape(self, chunk: np.ndarray, q_now: np.ndarray, t: float) -> tuple[np.ndarray, bool]:
        """The trajectory to send for the winner ``chunk (k, 14)`` at ``t`` from ``q_now``.

        Returns ``(trajectory (k, 14), adopted)``: ``adopted`` is False only when ``commit``
        keeps executing its committed chunk."""
        chunk = np.asarray(chunk, float)
        q_now = np.asarray(q_now, float)
        if self.kind == "replan":
            return chunk, True
        if self.kind == "ensemble":
            self._chunks.append((float(t), chunk))
            return self._ensemble(t, len(chunk)), True
        if self.kind == "commit":
            rem = self.committed_remainder(t, len(chunk))
            return (chunk, True) if rem is None else (rem, False)
        if self.anchor:
            chunk = anchored(chunk, q_now)
        return self.retime(chunk, q_now, self.velocity_now(t)), True

    def committed_remainder(self, t: float, k: int) -> np.ndarray | None:
        """``commit``: the rest of the committed chunk (padded with its last pose), or None once
        ``commit_steps`` of it have been executed."""
        if self._commit is None:
            return None
        t0, pos = self._commit
        j = self._steps_since(t0, t)
        if j >= min(self.commit_steps, len(pos)):
            return None
        rem = pos[j:]
        return np.vstack([rem, np.repeat(rem[-1:], k - len(rem), 0)]) if len(rem) < k else rem[:k]

    def drop_commitment(self) -> None:
        """The committed remainder failed its re-check: take the new winner now."""
        self._commit = None

    def _ensemble(self, t: float, k: int) -> np.ndarray:
        acc = np.zeros((k, len(self.vmax)))
        wsum = np.zeros(k)
        for age_rank, (tc, c) in enumerate(self._chunks):  # oldest first: i = 0 weighs most (ACT)
            off = self._steps_since(tc, t)
            m = np.arange(k) + off
            ok = m < len(c)
            if not ok.any():
                continue
            w = np.exp(-self.ensemble_m * age_rank)
            acc[ok] += w * c[m[ok]]
            wsum[ok] += w
        return acc / wsum[:, None]  # the newest chunk covers every step, so wsum > 0

    def retime(self, chunk: np.ndarray, q_now: np.ndarray, v_now: np.ndarray) -> np.ndarray:
        """The chunk's path from ``q_now`` at a pace that continues ``v_now`` (rad/s): see the module doc."""
        dt = self.dt
        path = np.vstack([q_now, chunk])
        seg = np.diff(path, axis=0)  # (k, 14)
        length = np.linalg.norm(seg, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(length)])
        total = cum[-1]
        k = len(chunk)
        if total <= 1e-12:
            return np.repeat(q_now[None], k, 0)
        # the fastest each segment may be run, per second, with every joint within its limit
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.abs(seg) > 1e-15, self.vmax[None] * length[:, None] / np.abs(seg), np.inf)
        seg_vmax = ratio.min(1)
        nominal = length / dt  # the chunk's own pace, per segment
        peak = nominal.max()
        # only the part of the current velocity along the new path carries over: a chunk that
        # turns away (another detour, another latent sample) starts its turn slowly
        first = seg[np.argmax(length > 1e-12)]
        speed = max(0.0, float(np.dot(v_now, first)) / float(np.linalg.norm(first)))
        target = max(speed, peak)
        out = np.empty_like(chunk)
        s = 0.0
        for j in range(k):
            i = min(int(np.searchsorted(cum, s, side="right")) - 1, k - 1)
            v = min(target, speed + self.accel * dt)
            v = max(v, nominal[i])  # never slower than the chunk itself
            v = min(v, np.sqrt(2.0 * self.decel * max(total - s, 0.0)))  # stop at the chunk's end
            v = min(v, seg_vmax[i])
            s_next = min(s + v * dt, total)
            # a step that crosses segments is a chord: slow it until every joint is within its limit
            p = _along(path, cum, s_next)
            prev = _along(path, cum, s)
            step = np.abs(p - prev)
            over = (step / (self.vmax * dt)).max()
            if over > 1.0:
                s_next = s + (s_next - s) / over
                p = _along(path, cum, s_next)
            out[j] = p
            speed = (s_next - s) / dt
            s = s_next
        return out


def anchored(chunk: np.ndarray, q_now: np.ndarray) -> np.ndarray:
    """``chunk (k, 14)`` shifted to start at ``q_now``: its first pose's offset from ``q_now``
    fades out linearly, so the last pose and the shape of the motion stay the chunk's."""
    k = len(chunk)
    if k < 2:
        return chunk
    fade = (1.0 - np.arange(k) / (k - 1))[:, None]
    return chunk - fade * (chunk[0] - q_now)[None]


def _along(path: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    """The pose at arc length ``s`` along the polyline ``path`` (cumulative lengths ``cum``)."""
    i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(path) - 2)
    i = max(i, 0)
    seg = cum[i + 1] - cum[i]
    w = 0.0 if seg <= 0 else min(max((s - cum[i]) / seg, 0.0), 1.0)
    return path[i] + w * (path[i + 1] - path[i])
