"""The ``armor doctor`` table: per-board link health and per-sensor rates, ages and HEALTH.

Rendering is a pure function of the assembler's state and the previous sample of its
counters (rates are differences over the refresh interval), so it is tested on real
assembled streams without a terminal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armor_runtime.ingest.assembler import Assembler
from armor_runtime.ingest.protocol import SENSOR_STATE_NAMES
from armor_runtime.ingest.readers import ReaderStats


@dataclass
class _Sample:
    t: float
    port_bytes: dict
    port_frames: dict
    sensor_frames: np.ndarray


PORT_WIDTH = 22


def port_label(port: str, width: int = PORT_WIDTH) -> str:
    """A port as the table shows it. A device path keeps its last ``width`` characters (the
    distinguishing tail of /dev/serial/by-id/...); a client URL (socket://HOST:PORT, rfc2217://)
    is shown whole, since its scheme and host are what tell two network boards apart."""
    return port if "://" in port else port[-width:]


class DoctorView:
    """Keeps the previous counter sample; :meth:`render` returns the table as one string."""

    def __init__(self) -> None:
        self._prev: _Sample | None = None

    def render(self, asm: Assembler, t: float, readers: dict[str, ReaderStats] | None = None) -> str:
        readers = readers or {}
        ports = sorted(asm.ports.values(), key=lambda p: (p.board is None, p.board if p.board is not None else 0,
                                                          p.port))
        cur = _Sample(t, {p.port: p.decoder.stats.bytes for p in ports},
                      {p.port: p.decoder.stats.frames for p in ports}, asm.frames.copy())
        prev = self._prev
        dt = (t - prev.t) if prev and t > prev.t else None
        self._prev = cur

        def rate(now, before):
            return (now - before) / dt if dt else float("nan")

        labels = [port_label(p) for p in [*(q.port for q in ports), *readers]]
        w = max([PORT_WIDTH, *map(len, labels)])

        lines = [f"armor doctor  constellation {asm.constellation.name}  {len(asm.constellation)} sensors, "
                 f"boards {asm.boards}",
                 "",
                 f"{'board':>5} {'port':{w}s} {'uid':16s} {'fw':8s} {'link':5s} {'kB/s':>6} {'fr/s':>6} "
                 f"{'crc':>4} {'bad':>4} {'resync':>6} {'gap':>4} {'dup':>4} {'ooo':>4} {'late':>4} {'drop':>4} "
                 f"{'up s':>6} {'loop us':>11} {'free kB':>7}"]
        for p in ports:
            st, c = p.decoder.stats, p.counters
            fw = ".".join(map(str, p.hello.firmware)) if p.hello else "-"
            h = p.health
            rs = readers.get(p.port)
            link = "up" if p.connected else "down"
            kbs = rate(st.bytes, prev.port_bytes.get(p.port, 0)) / 1e3 if prev else float("nan")
            fps = rate(st.frames, prev.port_frames.get(p.port, 0)) if prev else float("nan")
            board = "?" if p.board is None else str(p.board)
            lines.append(
                f"{board:>5} {port_label(p.port):{w}s} {p.uid or '-':16s} {fw:8s} {link:5s} {kbs:6.1f} {fps:6.1f} "
                f"{st.crc_errors:4d} {st.malformed:4d} {st.resyncs:6d} {c.seq_gaps:4d} {c.duplicates:4d} "
                f"{c.out_of_order:4d} {c.late:4d} {rs.dropped_chunks if rs else 0:4d} "
                + (f"{h.uptime_s:6d} {h.loop_us_avg:5d}/{h.loop_us_max:<5d} {h.free_mem // 1024:7d}" if h else
                   f"{'-':>6} {'-':>11} {'-':>7}"))
        for port, rs in sorted(readers.items()):
            if port not in asm.ports and rs.failures:
                lines.append(f"{'?':>5} {port_label(port):{w}s} cannot open: {rs.last_error[:90]}")
        lines += ["", f"{'id':>3} {'board':>5} {'slot':>4} {'Hz':>5} {'age ms':>7} {'valid':>6} {'state':6s} "
                      f"{'i2c err':>7} {'reinit':>6}  stale"]
        snap = asm.snapshot(t)
        health = {p.board: p.health for p in ports if p.board is not None and p.health is not None}
        hz = (cur.sensor_frames - prev.sensor_frames) / dt if prev and dt else np.full(len(asm.frames), np.nan)
        valid_frac = snap.valid.mean(axis=1)
        for s in asm.constellation.sensors:
            if s.board is None:
                continue
            h = health.get(s.board)
            sh = h.slots[s.slot] if h is not None and s.slot < len(h.slots) else None
            age = snap.age_s[s.id] * 1e3
            lines.append(
                f"{s.id:3d} {s.board:5d} {s.slot:4d} {hz[s.id]:5.1f} "
                + (f"{age:7.0f}" if np.isfinite(age) else f"{'never':>7}")
                + f" {100 * valid_frac[s.id]:5.0f}% "
                + (f"{SENSOR_STATE_NAMES.get(sh.state, str(sh.state)):6s} {sh.i2c_errors:7d} {sh.reinits:6d}" if sh
                   else f"{'-':6s} {'-':>7} {'-':>6}")
                + ("  STALE" if snap.stale[s.id] else ""))
        problems = asm.problems(t)
        texts = [(p.board, p.port, p.texts[-1]) for p in ports if p.texts]
        if texts:
            lines += ["", "last board messages:"] + [f"  {b if b is not None else '?'} {port}: {t_[:100]}"
                                                     for b, port, t_ in texts]
        lines += [""] + ([f"problem: {m}" for m in problems] or ["all boards placed"])
        return "\n".join(lines)
