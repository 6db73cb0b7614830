"""Soak: the whole runtime on ten emulated boards at ten times their rate, with chaos.

Ten :class:`pty_board.PtyBoard` (one per constellation board, four sensors each) stream over
pseudo-terminals at ``speed`` x 15 Hz into the real ingest (pyserial readers, assembler); the
real runtime (policy, ranker, safety) ticks at 15 Hz against a :class:`SimRobot` controller over
the UDP interface, which alternates between two goals. Meanwhile: a random board is unplugged
for 0.2-2 s and replugged every few seconds, garbage (MicroPython-style text and random bytes)
is written between frames, a few frames are corrupted on purpose, and one board reboots every
minute (new boot id, counters and ticks from 0, its boot TEXT and HELLO lost). Reported: frames
sent, applied and lost (beyond the ones corrupted on purpose), decoder and link counters,
reboots made and detected, resident memory over time, holds by reason, exceptions.

    python tests/ingest/soak.py --minutes 10 --json build/soak.json   (make soak)
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import os
import random
import re
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pty_board import PtyBoard  # noqa: E402

from armor_runtime.ingest.aggregator import Ingest  # noqa: E402
from armor_runtime.links.sim import SimRobot  # noqa: E402
from armor_runtime.links.udp import ControllerLink  # noqa: E402
from armor_runtime.planning.tick import Runtime
from armor_runtime.service.config import RuntimeConfig  # noqa: E402
from armor_runtime.service.loop import ControlLoop  # noqa: E402

GARBAGE = (b"Traceback (most recent call last):\r\n  File \"main.py\", line 1\r\nMemoryError\r\n",
           b"MicroPython v1.29.0 on 2026-01-01; Seeed XIAO ESP32S3 with ESP32S3\r\n>>> ")


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


class _Errors(logging.Handler):
    def __init__(self):
        super().__init__(logging.ERROR)
        self.records: list[str] = []

    def emit(self, record):
        self.records.append(record.getMessage()[:300])


def _reason(text: str) -> str:
    return re.sub(r"[-+]?\d[\d.e+-]*", "N", text)[:80] or "-"


def soak(seconds: float, speed: float = 10.0, seed: int = 0, reboot_every_s: float = 60.0,
         unplug_every_s: float = 6.0, garbage_every_s: float = 0.5, corrupt_every_s: float = 5.0,
         progress: bool = False, reboots: int | None = None, min_frames: int = 0,
         max_seconds: float | None = None) -> dict:
    """Run for ``seconds``, then on until the counted events have happened: ``reboots`` reboots
    made (no more are made after that) and each one detected, and ``min_frames`` frames sent, up to
    ``max_seconds`` (default 8 x ``seconds``). A test asks for events, not for what a number of
    wall-clock seconds yields: on a loaded machine the same seconds hold fewer of them."""
    max_seconds = 8 * seconds if max_seconds is None else max_seconds
    rng = random.Random(seed)
    errors = _Errors()
    logging.getLogger().addHandler(errors)
    thread_exc: list[str] = []
    old_hook = threading.excepthook
    threading.excepthook = lambda a: thread_exc.append(f"{a.thread.name}: {a.exc_type.__name__}: {a.exc_value}")
    cfg = RuntimeConfig()
    runtime = Runtime.from_config(cfg)
    robot, const = runtime.robot, runtime.perception.constellation
    mid = 0.5 * (robot.lower + robot.upper)
    goals = [mid + 0.15 * (robot.upper - robot.lower) * s for s in (-1, 1)]
    tmp = tempfile.mkdtemp(prefix="armor-soak-")
    boards = [PtyBoard(b, os.path.join(tmp, f"board{b}"), rate_hz=15.0 * speed, dtr_gated=True)
              for b in const.boards]
    link = ControllerLink(("127.0.0.1", 0), ("127.0.0.1", 9))
    sim = SimRobot(("127.0.0.1", 0), link.address, q0=mid)
    link.controller = sim.address
    sim.start()
    ing = Ingest(const, [b.link for b in boards]).start()
    loop = ControlLoop(runtime, ing.latest_snapshot, link, cfg.loop.rate_hz)
    holds: collections.Counter = collections.Counter()
    memory = [(0.0, rss_mb())]
    events = collections.Counter()
    stop = threading.Event()
    t0 = time.monotonic()

    def chaos():
        next_unplug = t0 + unplug_every_s * rng.uniform(0.5, 1.5)
        next_garbage = t0 + garbage_every_s
        next_corrupt = t0 + corrupt_every_s
        next_reboot = t0 + reboot_every_s
        boot_s = 9.0 / speed  # a board's silence while it restarts
        rebooted_at: dict[int, float] = {}
        next_goal = t0
        next_mem = t0 + 10.0
        g = 0
        while not stop.wait(0.02):
            now = time.monotonic()
            if now >= next_goal:
                sim.send_goal(goals[g % 2])
                g += 1
                next_goal = now + 8.0
            if now >= next_unplug:
                # a board unplugged before its first frame after a reboot looks like a fresh plug-in
                # (the open resets what the host knew of it), so its reboot cannot be detected:
                # unplug only boards whose reboot, if any, has shown
                settled = [x for x in boards if now - rebooted_at.get(id(x), -1e9) > boot_s + 0.5] or boards
                b = rng.choice(settled)
                b.unplug()
                events["unplugs"] += 1
                stop.wait(rng.uniform(0.2, 2.0))
                b.replug()
                next_unplug = time.monotonic() + unplug_every_s * rng.uniform(0.5, 1.5)
            if now >= next_garbage:
                rng.choice(boards).inject(rng.choice(GARBAGE) if rng.random() < 0.5
                                          else bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))))
                events["garbage"] += 1
                next_garbage = now + garbage_every_s
            if now >= next_corrupt:
                rng.choice(boards).corrupt_next()
                next_corrupt = now + corrupt_every_s
            room = events["reboots"] < reboots if reboots is not None else now - t0 < seconds - boot_s - 1.0
            if now >= next_reboot and room:  # room to show itself
                b = boards[events["reboots"] % len(boards)]
                b.reboot(boot_s=boot_s)
                rebooted_at[id(b)] = now
                events["reboots"] += 1
                next_reboot = now + reboot_every_s
            if now >= next_mem:
                memory.append((now - t0, rss_mb()))
                next_mem = now + 10.0
                if progress:
                    print(f"  {now - t0:6.0f} s  rss {memory[-1][1]:.1f} MB  ticks {runtime.ticks}  holds "
                          f"{runtime.holds}", file=sys.stderr, flush=True)

    def after_tick(res):
        if res.command.hold:
            holds[_reason(res.command.reason)] += 1

    def counted() -> bool:  # every event asked for has happened (and every reboot has shown)
        if reboots is not None:
            with ing.lock:
                detected = sum(p.counters.reboots for p in ing.assembler.ports.values())
            if events["reboots"] < reboots or detected < events["reboots"]:
                return False
        return sum(b.frames_total for b in boards) >= min_frames

    def finished() -> bool:
        elapsed = time.monotonic() - t0
        return elapsed >= max_seconds or (elapsed >= seconds and counted())

    ch = threading.Thread(target=chaos, name="soak-chaos", daemon=True)
    loop_error = ""
    ch.start()
    try:
        loop.run(finished, after_tick)
    except Exception as e:  # noqa: BLE001 - counted: the soak's figure is zero of these
        loop_error = f"{type(e).__name__}: {e}"
    finally:
        stop.set()
        ch.join(timeout=5)
        wall = time.monotonic() - t0
        for b in boards:  # stop writing, keep the ports open, let ingest read what is in flight
            b._stop.set()
            b._thread.join(timeout=2)
        last, settle = -1, time.monotonic() + 10
        while time.monotonic() < settle:
            with ing.lock:
                now_applied = int(ing.assembler.frames.sum())
            if now_applied == last:
                break
            last = now_applied
            time.sleep(0.5)
        ing.stop()
        sim.stop()
        link.close()
        for b in boards:
            b.close()
        threading.excepthook = old_hook
        logging.getLogger().removeHandler(errors)
    memory.append((wall, rss_mb()))
    asm = ing.assembler
    ports = list(asm.ports.values())
    sent = sum(b.frames_total for b in boards)
    corrupted = sum(b.corrupted for b in boards)
    applied = int(asm.frames.sum())
    dec = [p.decoder.stats for p in ports]
    cnt = [p.counters for p in ports]
    readers = [r.stats for r in ing.readers.values()]
    after_1min = next((m for t, m in memory if t >= 60), memory[-1][1])
    return {
        "seconds": round(wall, 1), "speed": speed, "boards": len(boards),
        "frames_sent": sent, "frames_applied": applied, "frames_corrupted_on_purpose": corrupted,
        "frames_lost": sent - applied, "frames_lost_beyond_corrupted": sent - applied - corrupted,
        "crc_errors": sum(d.crc_errors for d in dec), "malformed": sum(d.malformed for d in dec),
        "resyncs": sum(d.resyncs for d in dec), "seq_gaps": sum(c.seq_gaps for c in cnt),
        "out_of_order": sum(c.out_of_order for c in cnt), "duplicates": sum(c.duplicates for c in cnt),
        "late": sum(c.late for c in cnt), "unplaced": sum(c.unplaced for c in cnt),
        "reboots_made": sum(b.reboots for b in boards), "reboots_detected": sum(c.reboots for c in cnt),
        "refused": sum(c.refused for c in cnt),
        "dropped_chunks": sum(r.dropped_chunks for r in readers), "unplugs": events["unplugs"],
        "garbage_injections": events["garbage"], "reader_failures": sum(r.failures for r in readers),
        "ticks": runtime.ticks, "holds": runtime.holds, "holds_by_reason": dict(holds.most_common()),
        "interface_refused": dict(link.refused), "rss_mb_start": round(memory[0][1], 1),
        "rss_mb_after_1min": round(after_1min, 1), "rss_mb_end": round(memory[-1][1], 1),
        "rss_mb_samples": [(round(t), round(m, 1)) for t, m in memory],
        "exceptions": thread_exc + ([loop_error] if loop_error else []), "error_log_records": errors.records[:20],
        "tap_error": ing.tap_error,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--speed", type=float, default=10.0, help="board rate as a multiple of 15 Hz (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    res = soak(args.minutes * 60, args.speed, args.seed, progress=True)
    text = json.dumps(res, indent=1)
    print(text)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    ok = not res["exceptions"] and res["reboots_detected"] == res["reboots_made"]
    return 0 if ok else 1


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
