"""Refused datagrams, counted by reason and reported where an operator looks.

A controller with the wrong key, a clock off by seconds or a typo in its JSON sees nothing but
"no joint state" holds: the runtime refuses every datagram it sends. So each refusal is counted
under its reason (:data:`REASONS`), the counts go into ``status.json`` and ``armor doctor``'s
runtime section, and the log gets a line at once and then at most one line every
:data:`LOG_EVERY_S` seconds summing up what was refused since (a flood of bad datagrams cannot
flood the journal, and one bad datagram is never silent).
"""

from __future__ import annotations

import logging
import math
import time

log = logging.getLogger("armor.interface")

REASONS = ("sender", "auth", "replay", "malformed", "future", "old")
LOG_EVERY_S = 10.0
#: what to check, by reason, in the log line (docs/runtime.md, "Threat model and sender policy")
HINTS = {
    "sender": "not an allowed controller address ([interface] allow_from)",
    "auth": "both ends must use the same auth_key_file",
    "replay": "the controller's seq must be its wall clock in ns, increasing, within 5 s of the runtime's",
    "malformed": "see the schema in docs/runtime.md",
    "future": "joint-state 't' must be CLOCK_MONOTONIC seconds on this host",
    "old": "joint states must not go back in time",
}


class Refusals:
    """Counts per reason (``counts``), the last refusal's sentence (``last``), rate-limited log lines."""

    def __init__(self, clock=time.monotonic, every_s: float = LOG_EVERY_S):
        self.clock = clock
        self.every_s = every_s
        self.counts = dict.fromkeys(REASONS, 0)
        self.total = 0
        self.last = ""
        self._unlogged = dict.fromkeys(REASONS, 0)
        self._next_log = -math.inf

    def add(self, reason: str, why: str) -> None:
        self.counts[reason] += 1
        self.total += 1
        self._unlogged[reason] += 1
        self.last = f"{reason}: {why}"
        self.report()

    def report(self, now: float | None = None) -> None:
        """Log what was refused since the last line, if the interval has passed (cheap otherwise)."""
        now = self.clock() if now is None else now
        if now < self._next_log or not any(self._unlogged.values()):
            return
        parts = [f"{r} {n}" for r, n in self._unlogged.items() if n]
        worst = max(self._unlogged, key=self._unlogged.get)
        log.warning("refused %d datagrams (%s; last %s); %s; totals in status.json and armor doctor",
                    sum(self._unlogged.values()), ", ".join(parts), self.last, HINTS[worst])
        self._unlogged = dict.fromkeys(REASONS, 0)
        self._next_log = now + self.every_s

    def to_json(self) -> dict:
        return {"total": self.total, **self.counts, "last": self.last}
