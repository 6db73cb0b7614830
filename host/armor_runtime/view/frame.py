"""What one tick hands to the view, and each sensor's state (fresh, stale, error).

A :class:`ViewFrame` holds references, not copies: every array in it (snapshot, cloud,
candidates, command) is built anew by its tick and never written again, so handing it to
another thread costs a few attribute reads on the tick's side.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armor_runtime.core.snapshot import Snapshot

FRESH, STALE, ERROR = 0, 1, 2
STATE_NAMES = ("fresh", "stale", "error")


@dataclass(frozen=True)
class ViewFrame:
    """One tick as the view sees it. ``q``/``goal`` ``(14,)`` or None; ``candidates (N, k, 14)``."""

    tick: int
    snapshot: Snapshot
    q: np.ndarray | None
    goal: np.ndarray | None
    cloud: object | None = None  # perception.PointCloud
    ranking: object | None = None  # ranker.Ranking
    candidates: np.ndarray | None = None
    command: object | None = None  # core.command.Command
    times: dict = field(default_factory=dict)  # stage -> seconds
    latency_s: float = float("nan")  # command sent minus the median frame time of the fresh sensors
    faults: np.ndarray | None = None  # (M,) bool: the board reports the sensor in fault
    refined: np.ndarray | None = None  # (k, 14) the refined chunk the tick sent (planning/refine.py), if any


def sensor_states(snap: Snapshot, faults: np.ndarray | None = None) -> np.ndarray:
    """``(M,)`` of FRESH / STALE / ERROR: error when the board's HEALTH reports a fault, else stale
    when the snapshot says so (too old or never seen), else fresh."""
    state = np.where(snap.stale, STALE, FRESH)
    if faults is not None:
        state = np.where(np.asarray(faults, bool), ERROR, state)
    return state.astype(np.int8)


def board_faults(assembler) -> np.ndarray:
    """``(M,) bool`` from each placed board's last HEALTH: the slot's state is ``fault`` (protocol)."""
    const = assembler.constellation
    faults = np.zeros(len(const), bool)
    for p in assembler.ports.values():
        if p.board is None or p.health is None:
            continue
        for slot, sh in enumerate(p.health.slots):
            s = const.sensor_at(p.board, slot)
            if s is not None and sh.state == 2:
                faults[s.id] = True
    return faults


def latency_s(snap: Snapshot, now: float) -> float:
    """Sensor-to-command latency: ``now`` minus the median frame time of the fresh sensors."""
    fresh = ~snap.stale
    return float(now - np.median(snap.frame_time[fresh])) if fresh.any() else float("nan")
