"""Per-stage timing histograms of the control loop, and the status file ``armor doctor`` reads.

Histograms, not lists: a service that runs for days must not grow, and a percentile from
fixed log-spaced bins (10 per decade, 10 us to 10 s) is accurate to about 12 %, which is
what "is the tick within its 66 ms" needs. The running service writes its status as JSON to
``[loop] status_path`` (``/run/armor/status.json``, atomically by rename) every second;
``armor doctor`` renders it with :func:`render_status` when the file is there.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

STAGES = ("assemble", "perceive", "infer", "rank", "refine", "send", "tick")  # refine: dead-end ticks only
_EDGES = np.logspace(-5, 1, 61)  # seconds; bin i holds [edge i-1, edge i)


class Histogram:
    """Counts of durations in log-spaced bins, with exact count, sum and max."""

    def __init__(self) -> None:
        self.counts = np.zeros(len(_EDGES) + 1, np.int64)
        self.n = 0
        self.total = 0.0
        self.max = 0.0

    def add(self, seconds: float) -> None:
        self.counts[np.searchsorted(_EDGES, seconds, side="right")] += 1
        self.n += 1
        self.total += seconds
        self.max = max(self.max, seconds)

    def percentile(self, q: float) -> float:
        """The upper edge of the bin holding the q-th percentile (an upper bound), seconds."""
        if self.n == 0:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.counts), q / 100 * self.n, side="left"))
        return float(_EDGES[min(i, len(_EDGES) - 1)])

    def to_json(self) -> dict:
        def pct(q):
            return self.percentile(q) if self.n else None

        return {"n": self.n, "mean_s": self.total / self.n if self.n else None, "max_s": self.max,
                "p50_s": pct(50), "p90_s": pct(90), "p99_s": pct(99),
                "counts": {f"{_EDGES[i]:.3g}": int(c) for i, c in enumerate(self.counts[:-1]) if c}}


class StageTimes:
    """One histogram per stage of :data:`STAGES`."""

    def __init__(self) -> None:
        self.stages = {s: Histogram() for s in STAGES}

    def add(self, times: dict[str, float]) -> None:
        for k, v in times.items():
            self.stages[k].add(v)

    def to_json(self) -> dict:
        return {k: h.to_json() for k, h in self.stages.items()}

    def summary(self) -> str:
        """One log line: median/p99 per stage in ms."""
        parts = [f"{k} {h.percentile(50) * 1e3:.1f}/{h.percentile(99) * 1e3:.1f}"
                 for k, h in self.stages.items() if h.n]
        return "stage p50/p99 ms: " + ", ".join(parts)


def write_status(path: str | Path, status: dict) -> None:
    """Write ``status`` as JSON to ``path`` atomically (readers never see half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(status, indent=1, allow_nan=False, default=_plain))
    os.replace(tmp, path)


def _plain(v):
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    raise TypeError(type(v).__name__)


def read_status(path: str | Path) -> dict | None:
    """The service's last status, or None if there is none (not running, or never wrote)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def render_status(status: dict) -> str:
    """The runtime section of ``armor doctor``: loop state, counters and per-stage percentiles."""
    lines = [f"runtime  pid {status.get('pid')}  state {status.get('state')}  ticks {status.get('ticks')}  "
             f"holds {status.get('holds')}  deadline misses {status.get('deadline_misses')}  "
             f"last hold: {status.get('last_hold_reason') or '-'}",
             f"{'stage':9s} {'n':>7s} {'p50 ms':>8s} {'p90 ms':>8s} {'p99 ms':>8s} {'max ms':>8s}"]
    for name, h in (status.get("stages") or {}).items():
        def ms(v):
            return f"{v * 1e3:8.2f}" if isinstance(v, (int, float)) else f"{'-':>8s}"
        lines.append(f"{name:9s} {h.get('n', 0):7d} {ms(h.get('p50_s'))} {ms(h.get('p90_s'))} "
                     f"{ms(h.get('p99_s'))} {ms(h.get('max_s'))}")
    iface = status.get("interface")
    if isinstance(iface, dict):  # a controller whose every datagram is refused shows up here
        ref = iface.get("refused") or {}
        counts = ", ".join(f"{k} {v}" for k, v in ref.items() if k not in ("total", "last") and v)
        lines.append(f"interface  {iface.get('mode')} on {iface.get('listen')}  received {iface.get('received')}  "
                     f"refused {ref.get('total', 0)}" + (f" ({counts}; last {ref.get('last')})" if counts else ""))
    return "\n".join(lines)


DEFAULT_STATUS_PATH = "/run/armor/status.json"


def runtime_section(path: str | Path = DEFAULT_STATUS_PATH) -> str:
    """What ``armor doctor`` appends: the running service's stage table, or "" when none runs."""
    status = read_status(path)
    return "" if status is None else "\n\n" + render_status(status)
