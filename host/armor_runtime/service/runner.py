"""The service: start-up, systemd notification, signals, status, and a clean stop.

Live (``armor run --config``): open the boards (ingest), the controller link and the policy
(warmed up), tell systemd ``READY=1``, then tick at ``rate_hz``. The watchdog is pinged at
half ``WATCHDOG_USEC`` only while ticks complete, so a wedged loop gets the service
restarted (``Restart=on-failure``). ``STATUS=`` carries a one-line summary. SIGTERM and
SIGINT stop the loop after the tick in flight and send one final hold; the status file then
says ``"stopped"`` and the exit code is 0 for SIGTERM (systemd's stop) and 130 for Ctrl-C.

Replay (``armor run --replay FILE``): the same runtime, fed by the recording's snapshots on
its fixed time grid, with the joint state of an ideal position servo that follows the
runtime's own commands from ``q0`` and a fixed goal. Nothing in it reads a clock (the
deadline check is off), so a recording gives the same commands bit for bit on every run.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
import threading
import time
from collections.abc import Iterable

import numpy as np

from armor_runtime.core.command import Command
from armor_runtime.core.joints import JointHistory
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.core.stagetiming import write_status
from armor_runtime.ingest.assembler import AssemblerConfig
from armor_runtime.links.udp import link_from_config
from armor_runtime.planning.tick import Runtime, TickResult
from armor_runtime.robot.model import ARM_JOINTS
from armor_runtime.service.config import RuntimeConfig, parse_endpoint
from armor_runtime.service.loop import ControlLoop, virtual_joint_state
from armor_runtime.service.sdnotify import Notifier

log = logging.getLogger("armor.service")


class StopFlag:
    """Set by SIGTERM/SIGINT; the loop checks it between ticks."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def install(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._handle)

    def _handle(self, signum, frame) -> None:
        self.signal = signum
        self.event.set()

    def __call__(self) -> bool:
        return self.event.is_set()


def run_live(cfg: RuntimeConfig, stop: StopFlag | None = None, notifier: Notifier | None = None,
             sim_robot: bool = False, max_ticks: int | None = None, view=None, link_factory=None) -> int:
    """Run the service until stopped. Returns the exit code. ``view``: an ``armor_runtime.view.options.LiveView``.

    ``link_factory(cfg, goals)`` builds another robot link around the UDP goal link (``--robot
    grx``); by default commands go out on the UDP interface."""
    from armor_runtime.ingest.aggregator import Ingest

    stop = stop or StopFlag()
    notifier = notifier or Notifier()
    notifier.status("loading the policy and the robot model")
    runtime = Runtime.from_config(cfg)
    const = runtime.perception.constellation
    udp = link = link_from_config(cfg.interface, joint_names=runtime.robot.joint_names)
    if link_factory is not None:
        link = link_factory(cfg, link)
    sim = None
    if sim_robot:
        from armor_runtime.links.sim import SimRobot

        # signs with the service's key when there is one: unsigned, every datagram was refused
        sim = SimRobot(parse_endpoint(cfg.interface.controller), udp.address, joint_names=runtime.robot.joint_names,
                       key=udp.key).start()
    if not cfg.ingest.board_map:
        log.warning("no [ingest] board_map: boards are placed by the id they claim (pinned to the first uid seen); "
                    "pin them with 'armor boards pair' (docs/ingest.md, Identity)")
    ing = Ingest.for_ports(const, cfg.ingest.ports, config=AssemblerConfig.from_config(cfg.ingest)).start()
    final_state = "failed"

    def save_status(state: str, st: dict | None = None) -> None:
        """status.json for `armor doctor`: the loop's counters, the boards' problems, and the
        interface's refusals by reason (a controller with the wrong key shows up there)."""
        if not cfg.loop.status_path:
            return
        try:
            write_status(cfg.loop.status_path, {"pid": os.getpid(), "state": state, "time": time.monotonic(),
                                                "problems": ing.problems(), **(st or runtime.status()),
                                                "interface": udp.status()})
        except OSError as e:
            log.warning("cannot write %s: %s", cfg.loop.status_path, e)
    try:
        for p in ing.wait_for_boards(cfg.ingest.wait_for_boards_s):
            log.warning("%s", p)
        observer = None
        if view is not None:
            from armor_runtime.view.frame import board_faults

            def faults():
                with ing.lock:
                    return board_faults(ing.assembler)

            observer = view.observer(runtime.robot, const, faults=faults)
        loop = ControlLoop(runtime, ing.latest_snapshot, link, cfg.loop.rate_hz, observer)
        state = {"last_ping": 0.0, "last_status": 0.0, "last_log": time.monotonic()}

        def after_tick(res: TickResult) -> None:
            now = time.monotonic()
            if notifier.watchdog_s and loop.healthy and now - state["last_ping"] >= notifier.watchdog_s / 2:
                notifier.watchdog()
                state["last_ping"] = now
            if now - state["last_status"] >= 1.0:
                state["last_status"] = now
                st = runtime.status()
                tick = runtime.times.stages["tick"]
                notifier.status(f"ticks {st['ticks']}, holds {st['holds']}, tick p50 "
                                f"{tick.percentile(50) * 1e3:.1f} ms, mode {st['mode']}, "
                                f"last hold: {st['last_hold_reason'] or '-'}")
                save_status("running", st)
            if now - state["last_log"] >= cfg.loop.log_interval_s:
                state["last_log"] = now
                log.info("%s", runtime.times.summary())

        def should_stop() -> bool:
            return stop() or (max_ticks is not None and runtime.ticks >= max_ticks)

        notifier.ready(f"running: {runtime.planner.candidates} candidates on {runtime.planner.policy.providers[0]}")
        loop.run(should_stop, after_tick)
        notifier.stopping()
        cmd = loop.final_hold("runtime stopping" + (f" (signal {stop.signal})" if stop.signal else ""))
        log.info("sent final hold #%d; %s", cmd.seq, runtime.times.summary())
        final_state = "stopped"
        return 130 if stop.signal == signal.SIGINT else 0
    finally:
        save_status(final_state)  # never leave "running" behind for `armor doctor` to show
        ing.stop()
        if sim is not None:
            sim.stop()
        link.close()
        notifier.close()


def replay_commands(runtime: Runtime, snapshots: Iterable[Snapshot], q0, goal, observer=None) -> Iterable[Command]:
    """Commands for each snapshot, joint state from an ideal servo that follows them (deterministic).
    ``observer``: as ``ControlLoop``'s, called after each tick (the view)."""
    history = JointHistory()
    q = np.asarray(q0, float).copy()
    last, t_last, q_last = None, 0.0, q.copy()
    for snap in snapshots:
        q = virtual_joint_state(last, t_last, q_last, snap.t)
        history.add(snap.t, q)
        res = runtime.tick(snap, history, goal, snap.t, clock=_zero_clock)
        runtime.finish(res, 0.0, 0.0)
        if observer is not None:
            observer(snap, res, q, goal, res.times)
        last, t_last, q_last = res.command, snap.t, q
        yield res.command


def _zero_clock() -> float:
    return 0.0


def command_digest(cmds: Iterable[Command], out=None, joint_names: tuple[str, ...] = ARM_JOINTS) -> tuple[str, int]:
    """sha256 over the commands' JSON (floats printed exactly); also writes JSON lines to ``out``.
    ``joint_names``: the robot's (``RobotModel.joint_names``), named in each command."""
    h = hashlib.sha256()
    n = 0
    for c in cmds:
        line = json.dumps(c.to_json(joint_names), sort_keys=True, separators=(",", ":"))
        h.update(line.encode())
        if out is not None:
            out.write(line + "\n")
        n += 1
    return "sha256:" + h.hexdigest()[:16], n
