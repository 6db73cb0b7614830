"""The hand-off from the tick thread to the logging thread: never wait, drop old view frames.

The tick calls :meth:`ViewPublisher.__call__` right after its command is sent. That call
builds a :class:`~.frame.ViewFrame` from references (no copies), appends it to a deque of
``depth`` slots under a lock held for the append alone, and returns; when the deque is full
the oldest frame falls out and is counted in :attr:`dropped`. A logging thread takes frames
off and hands them to the sink (Rerun). A slow viewer, a slow network or a slow sink therefore
costs view frames, never command latency; frames above ``max_hz`` are skipped on the tick's
side before anything is built. What the hand-off and the logging thread's competition for
the interpreter cost the tick is measured by ``python -m benchmarks bench_tick``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

from armor_runtime.view.frame import ViewFrame, latency_s

log = logging.getLogger("armor.view")


class ViewPublisher:
    """Observer for the control loop; ``sink(frame)`` runs on the publisher's own thread."""

    def __init__(self, sink: Callable[[ViewFrame], None], depth: int = 2, max_hz: float = 15.0,
                 faults: Callable[[], object] | None = None, clock: Callable[[], float] = time.monotonic,
                 block: bool = False):
        if depth < 1:
            raise ValueError("depth must be at least 1")
        self.sink = sink
        self.faults = faults  # called on the logging thread (it may take the ingest lock)
        self.min_period = 1.0 / max_hz if max_hz and max_hz > 0 else 0.0
        self.clock = clock
        self.block = block  # offline (replays): wait for room instead of dropping, so every frame is drawn
        self._q: deque[ViewFrame] = deque(maxlen=depth)
        self._cv = threading.Condition()
        self._stop = False
        self._busy = False
        self._next: float | None = None  # earliest time of the next view frame
        self.offered = self.skipped = self.dropped = self.logged = self.failed = 0
        self.cpu_s = 0.0  # CPU time the logging thread spent on frames (time.thread_time)
        self.last_error = ""
        self._thread = threading.Thread(target=self._run, name="armor-view", daemon=True)
        self._thread.start()

    def __call__(self, snap, result, q_now, goal, times) -> None:
        """The control loop's hook: ``result`` is a TickResult; returns at once and never raises
        (the view must not stop the loop that calls it)."""
        try:
            self._hand_off(snap, result, q_now, goal, times)
        except Exception as e:
            self.failed += 1
            self.last_error = f"hand-off: {e}"

    def _hand_off(self, snap, result, q_now, goal, times) -> None:
        now = self.clock()
        self.offered += 1
        if self._next is None:
            self._next = now
        if now + 1e-9 < self._next:
            self.skipped += 1
            return
        # on a fixed schedule (not "period after the last one"), so 15 Hz ticks give 10 frames/s at max_hz 10
        self._next = max(self._next, now - self.min_period) + self.min_period
        # offline (block), no host clock relates to the snapshot's: the latency is its age at assembly
        lat = latency_s(snap, snap.t if self.block else now)
        frame = ViewFrame(self.offered, snap, q_now, goal, result.cloud, result.ranking,
                          getattr(result, "candidates", None), result.command, times, lat,
                          refined=getattr(result, "refined", None))
        self.offer(frame)

    def offer(self, frame: ViewFrame) -> None:
        with self._cv:
            while self.block and len(self._q) == self._q.maxlen and self._thread.is_alive():
                self._cv.wait(0.1)
            if len(self._q) == self._q.maxlen:
                self.dropped += 1
            self._q.append(frame)
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._q and not self._stop:
                    self._cv.wait()
                if not self._q:
                    return
                frame = self._q.popleft()
                self._busy = True
                self._cv.notify_all()
            cpu0 = time.thread_time()
            try:
                if self.faults is not None:
                    frame = _with_faults(frame, self.faults())
                self.sink(frame)
                self.logged += 1
            except Exception as e:  # the view must never take the runtime down
                self.failed += 1
                if str(e) != self.last_error:
                    log.warning("view: cannot log a frame: %s", e)
                self.last_error = str(e)
            finally:
                self.cpu_s += time.thread_time() - cpu0
                with self._cv:
                    self._busy = False

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until every queued frame is logged (tests, recordings); True when the queue ran dry."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._cv:
                if not self._q and not self._busy:
                    return True
            time.sleep(0.01)
        return False

    def close(self, timeout: float = 10.0) -> None:
        """Log what is queued, then stop the thread."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout)

    def stats(self) -> dict:
        return {"offered": self.offered, "skipped": self.skipped, "dropped": self.dropped, "logged": self.logged,
                "failed": self.failed, "cpu_ms_per_frame": 1e3 * self.cpu_s / max(self.logged + self.failed, 1)}


def _with_faults(frame: ViewFrame, faults) -> ViewFrame:
    from dataclasses import replace

    return replace(frame, faults=faults)
