"""The closed-loop demo: simulated robot and boards on one side, the unmodified runtime on the other.

::

    World thread (world.py)                         runtime (armor_runtime, as on the robot)
    SimRobot pose -> MuJoCo -> ToF frame             Ingest (10 pyserial readers, explicit pty paths)
      -> firmware RangePacket x 40 -> 10 ptys  ====>   -> Assembler -> Snapshot      (tap: MCAP recording)
                                                     ControlLoop: Perception -> Planner (ONNX, N z)
    SimRobot (armor_runtime.links.sim)  <== UDP ===     -> Ranker (sum 1/SDF) -> Safety -> ControllerLink
      follows the newest trajectory    === UDP ==>   joint states, goals

The demo's own code only drives the course (sends the next goal when both hands are within
``reach_m`` of the goal's hand positions, or when a goal times out), prints the status line,
keeps a few ticks for the pictures, and writes the summary. A loop failure (a board not found,
a corrupt frame, a crashed thread, a robot that never moved, a tick rate far below the target)
is a *problem* (``loop_ok = False``). A missed goal or a contact between any robot part and an
obstacle is a *failure* of the run: the loop worked, the robot did not do its job. Either makes
:func:`run_demo` report ``ok = False`` (``armor demo`` exits 1). The figures come from this
run only (the model's own metadata says what it was trained on), so a demo with an untrained
or stale model says so by its numbers and its exit status, never by a hard-coded claim.
"""

from __future__ import annotations

import contextlib
import json
import re
import shutil
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from armor_runtime.core.errors import Terminated
from armor_runtime.ingest.assembler import AssemblerConfig
from armor_runtime.ingest.recording import RecordingWriter
from armor_runtime.links.sim import SimRobot
from armor_runtime.links.udp import ControllerLink
from armor_runtime.planning.policy import DEFAULT_MODEL
from armor_runtime.planning.tick import Runtime, TickResult
from armor_runtime.robot.model import ARM_JOINTS
from armor_runtime.sensors.fingerprint import content_hash
from armor_runtime.service.config import config_from_dict
from armor_runtime.service.loop import ControlLoop

from .course import Goal, demo_goals, demo_scene, start_pose

RECORDING = "run.mcap"
SCENE = "scene.mcap"
SUMMARY = "summary.json"
COMMANDS = "commands.jsonl"


@dataclass(frozen=True)
class DemoConfig:
    out: Path = Path("build/demo")
    model: str = str(DEFAULT_MODEL)
    candidates: int = 8  # N latent samples per tick (the robot runs 32 on its GPU; a CPU core affords 8)
    rate_hz: float = 15.0  # sensor frames and control ticks per second
    deadline_s: float = 0.25  # a tick slower than this holds (the robot uses one period)
    goal_timeout_s: float = 10.0  # give up on a goal after this long and take the next
    reach_m: float = 0.10  # a goal is reached when both hands are this close to its hand positions
    goals: int = 0  # run only the first N goals of the course (0: all)
    frames: int = 6  # pictures of the run (PNG); 0: none
    seed: int = 0
    threads: int = 1  # ONNX Runtime intra-op threads (the simulator needs the other core)
    wait_for_boards_s: float = 5.0
    status: bool = True  # print the live status line on stderr
    view: object = None  # an armor_runtime.view.options.LiveView (armor demo --view): the loop streams to it


@dataclass
class GoalResult:
    name: str
    reached: bool
    time_s: float
    start_hand_error_m: float  # the farther hand's distance to its goal position when the goal was sent
    final_hand_error_m: float
    already_there: bool = False  # reached because the hands were within reach when it was sent: no move made it


HOLD_SHARE_TARGET = 0.10  # issue #15: the robot holds in at most 10 % of the ticks


@dataclass
class DemoResult:
    ok: bool
    problems: list[str] = field(default_factory=list)  # loop problems, then result failures
    summary: dict = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    interrupted: KeyboardInterrupt | None = None  # Ctrl-C or SIGTERM: the files cover what ran; re-raise it


class CandidateTap:
    """The runtime's planner, keeping the candidates of the last plan for the pictures."""

    def __init__(self, planner):
        self._planner = planner
        self.last: np.ndarray | None = None

    def __getattr__(self, name):
        return getattr(self._planner, name)

    def plan(self, qpos, goal, snap):
        self.last = self._planner.plan(qpos, goal, snap)
        return self.last


def _runtime_config(cfg: DemoConfig):
    return config_from_dict({
        "planner": {"model": cfg.model, "candidates": cfg.candidates, "providers": ["CPUExecutionProvider"],
                    "intra_op_threads": cfg.threads, "seed": cfg.seed},
        "loop": {"rate_hz": cfg.rate_hz, "deadline_s": cfg.deadline_s, "status_path": ""},
        "ingest": {"wait_for_boards_s": cfg.wait_for_boards_s},
    }, "<demo>")


class Status:
    """The live status line: one line a second (rewritten in place on a terminal)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = 0.0
        self.ticks_at_last = 0

    def show(self, now: float, ticks: int, text_fn) -> None:
        if not self.enabled or now - self.last < 1.0:
            return
        rate = (ticks - self.ticks_at_last) / (now - self.last) if self.last else 0.0
        self.last, self.ticks_at_last = now, ticks
        line = f"{rate:5.1f} Hz | " + text_fn()
        print(("\r" + line + "\033[K") if self.tty else line, end="" if self.tty else "\n", file=sys.stderr,
              flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr)


def run_demo(cfg: DemoConfig) -> DemoResult:
    """Run the course once; write the recording, commands, pictures and summary into ``cfg.out``."""
    from ..sim.simulator import Simulator
    from .boards import BoardSet
    from .world import World

    t_start = time.monotonic()
    out = Path(cfg.out)
    rcfg = _runtime_config(cfg)
    runtime = Runtime.from_config(rcfg)  # loads and checks the model first: a missing one fails here
    tap = CandidateTap(runtime.planner)
    runtime.planner = tap
    robot, const = runtime.robot, runtime.perception.constellation
    goals: list[Goal] = demo_goals()[: cfg.goals or None]
    scene = demo_scene()

    out.mkdir(parents=True, exist_ok=True)
    for name in (RECORDING, SCENE, SUMMARY, COMMANDS):
        (out / name).unlink(missing_ok=True)
    frames_dir = out / "frames"
    shutil.rmtree(frames_dir, ignore_errors=True)

    sim = Simulator(robot, const, exo=False)
    sim.set_scene(scene)
    boards = BoardSet(const, cfg.rate_hz)
    sim_robot = SimRobot(("127.0.0.1", 0), ("127.0.0.1", 9), q0=start_pose(), rate_hz=100.0)
    link = ControllerLink(("127.0.0.1", 0), sim_robot.address)
    sim_robot.runtime = link.address  # both ends on ephemeral localhost ports: demos never clash
    writer = RecordingWriter(out / RECORDING, {
        "constellation_name": const.name, "constellation_hash": content_hash(robot, const),
        "constellation_path": str(const.path), "ports": " ".join(boards.paths), "board_map": "",
        "source": "armor demo (simulated GR1T2, firmware packet encoder on ptys)", "scene": scene.to_json()})
    from armor_runtime.ingest.aggregator import Ingest

    ingest = Ingest(const, boards.sources(),
                    config=AssemblerConfig(accepted_status=frozenset(rcfg.ingest.accept_status)), tap=writer.write)
    world = World(sim, boards, lambda: sim_robot.q, cfg.rate_hz, cfg.seed)
    problems: list[str] = []
    last_snap = {}

    def source(t: float):
        snap = ingest.latest_snapshot(t)
        last_snap["snap"] = snap
        return snap

    observer = None
    if cfg.view is not None:
        observer = cfg.view.observer(robot, const)
        cfg.view.sink.obstacles(scene)
    loop = ControlLoop(runtime, source, link, cfg.rate_hz, observer)
    status = Status(cfg.status)
    captured: list[dict] = []
    hold_kinds: dict[str, int] = {}
    series: list[tuple] = []  # per tick: t, clearance, hand error, hold, collision frames so far, goal index
    goal_results: list[GoalResult] = []
    state = {"goal": 0, "goal_t0": 0.0, "last_goal_send": 0.0, "moving": 0, "latency": [], "travel": 0.0,
             "last_hold": ""}
    commands = open(out / COMMANDS, "w")  # noqa: SIM115 - closed in the finally below
    from .foxglove import SceneRecorder

    foxglove = SceneRecorder(out / SCENE, robot, scene)
    sim_robot.start()
    ingest.start()
    world.start()
    missing: list[str] = []
    interrupted = None
    t_setup = t_loop = 0.0
    state["goal_t0_run"] = time.monotonic()
    try:
        missing = ingest.wait_for_boards(cfg.wait_for_boards_s)
        problems += missing
        t_setup = time.monotonic() - t_start
        goal_hands = [robot.hand_positions(g.q) for g in goals]
        capture_every = max(1, int(round(cfg.rate_hz)))  # one tick a second is kept for pictures
        state["goal_t0"] = time.monotonic()
        sim_robot.send_goal(goals[0].q)

        def hand_error() -> float:
            return float(np.linalg.norm(robot.hand_positions(sim_robot.q) - goal_hands[state["goal"]], axis=-1).max())

        state["hands"] = robot.hand_positions(sim_robot.q)
        state["err0"] = hand_error()

        def after_tick(res: TickResult) -> None:
            now = time.monotonic()
            cmd = res.command
            commands.write(json.dumps(cmd.to_json(ARM_JOINTS), separators=(",", ":")) + "\n")
            snap = last_snap.get("snap")
            if not cmd.hold:
                state["moving"] += 1
            else:  # tallied by kind: numbers in the reason (ms, SDF, ages) replaced by '#'
                kind = re.sub(r"[-+]?\d+(\.\d+)?", "#", cmd.reason)
                hold_kinds[kind] = hold_kinds.get(kind, 0) + 1
                state["last_hold"] = cmd.reason
            if snap is not None:
                fresh = ~snap.stale
                if fresh.any():
                    state["latency"].append(now - float(np.median(snap.frame_time[fresh])))
            i = state["goal"]
            err = hand_error()
            hands = robot.hand_positions(sim_robot.q)
            state["travel"] += float(np.linalg.norm(hands - state["hands"], axis=-1).sum())
            state["hands"] = hands
            series.append((now - state["goal_t0_run"], world.stats.clearance_m, err, cmd.hold,
                           world.stats.collision_frames, i))
            if res.cloud is not None:
                foxglove.tick(now, sim_robot.q, res.cloud.points, tap.last, None if cmd.hold else cmd.positions,
                              goals[i].q)
            if runtime.ticks % capture_every == 0 and res.cloud is not None:
                captured.append({"t": now - state["goal_t0_run"], "q": sim_robot.q.copy(), "goal": goals[i].q,
                                 "goal_name": goals[i].name, "points": res.cloud.points.copy(),
                                 "candidates": None if tap.last is None else tap.last.copy(),
                                 "winner": cmd.candidate, "positions": cmd.positions.copy(), "hold": cmd.hold,
                                 "reason": cmd.reason, "clearance": world.stats.clearance_m,
                                 "collisions": world.stats.collision_frames})
            reached = err <= cfg.reach_m
            if reached or now - state["goal_t0"] > cfg.goal_timeout_s:
                goal_results.append(GoalResult(goals[i].name, reached, now - state["goal_t0"], state["err0"], err,
                                               reached and state["err0"] <= cfg.reach_m))
                state["goal"] = i + 1
                if state["goal"] < len(goals):
                    state["goal_t0"] = now
                    state["err0"] = hand_error()
                    sim_robot.send_goal(goals[state["goal"]].q)
            elif now - state["last_goal_send"] > 1.0:  # a controller repeats its goal (UDP may drop one)
                state["last_goal_send"] = now
                sim_robot.send_goal(goals[i].q)

            def line() -> str:
                tick = runtime.times.stages["tick"]
                lat = state["latency"][-15:]
                with world.lock:
                    ws = world.stats
                    clear, cmin, coll = ws.clearance_m, ws.min_clearance_m, ws.contact_events
                reached_n = sum(g.reached for g in goal_results)
                name = goals[min(state["goal"], len(goals) - 1)].name
                lat_ms = np.mean(lat) * 1e3 if lat else 0.0
                return (f"tick p50 {tick.percentile(50) * 1e3:5.1f} ms | latency {lat_ms:5.1f} ms"
                        f" | clearance {clear:6.3f} m (min {cmin:6.3f}) | collisions {coll} | goals "
                        f"{reached_n}/{len(goals)} ({name}, hand {err:.2f} m) | holds {runtime.holds}")

            status.show(now, runtime.ticks, line)

        state["goal_t0_run"] = state["goal_t0"]
        if not missing:
            try:
                loop.run(lambda: state["goal"] >= len(goals) or world.error is not None, after_tick)
            except Exception:  # a fault inside the runtime is the demo's finding: report it, keep the files
                problems.append("the control loop raised:\n" + traceback.format_exc())
            loop.final_hold("demo finished")
        t_loop = time.monotonic() - state["goal_t0_run"]
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: stop the robot, then summarise what ran
        interrupted = e
        t_loop = time.monotonic() - state["goal_t0_run"]
        with contextlib.suppress(Exception):
            loop.final_hold("demo interrupted")
    finally:
        status.close()
        world.stop()
        ingest.stop()
        writer.close()
        sim_robot.stop()
        link.close()
        commands.close()
        foxglove.close()
        boards.close()

    if world.error:
        problems.append("the simulated world failed:\n" + world.error)
    asm = ingest.assembler
    dec = [p.decoder.stats for p in asm.ports.values()]
    crc, malformed = sum(d.crc_errors for d in dec), sum(d.malformed for d in dec)
    if crc or malformed:
        problems.append(f"ingest saw {crc} CRC errors and {malformed} malformed frames from the simulated boards")
    ticks = runtime.ticks
    rate = ticks / t_loop if t_loop > 0 else 0.0
    if not missing and not interrupted and state["moving"] == 0:
        problems.append(f"the runtime never moved the robot in {ticks} ticks (last hold: {state['last_hold']})")
    if not missing and not interrupted and rate < 0.5 * cfg.rate_hz:
        problems.append(f"the loop ran at {rate:.1f} Hz, less than half the {cfg.rate_hz:g} Hz target")
    ws = world.stats
    tick = runtime.times.stages["tick"]
    lat = np.array(state["latency"]) if state["latency"] else np.array([np.nan])
    failures = _failures(goal_results, goals, ws)
    info = runtime.planner.policy.info
    rstat = runtime.status()
    summary = {
        "ok": not problems and not failures and not interrupted, "loop_ok": not problems, "problems": problems,
        "failures": failures,
        "interrupted": None if interrupted is None else "SIGTERM" if isinstance(interrupted, Terminated) else "SIGINT",
        "model": str(runtime.planner.policy.path), "model_version": info.version, "model_hash": info.hash,
        "model_data": info.data, "candidates": cfg.candidates,
        "executor": rstat["executor"], "executor_fallbacks": rstat["executor_fallbacks"],
        "recovery": rstat["recovery"], "refine": rstat["refine"],
        "hold_share": sum(hold_kinds.values()) / ticks if ticks else None,  # share of the ticks that held
        "hold_share_target": HOLD_SHARE_TARGET,
        "goals_missed": [g.name for g in goal_results if not g.reached] + [g.name for g in goals[len(goal_results):]],
        "contacts_any_robot_part": ws.contact_events,
        "rate_hz_target": cfg.rate_hz, "rate_hz": rate, "setup_s": t_setup, "loop_s": t_loop, "ticks": ticks,
        "moving_ticks": state["moving"], "holds": runtime.holds, "deadline_misses": runtime.deadline_misses,
        "last_hold_reason": state["last_hold"], "hold_reasons": hold_kinds,
        "stage_ms_mean": {k: h.total / h.n * 1e3 if h.n else None for k, h in runtime.times.stages.items()},
        "tick_p50_ms": tick.percentile(50) * 1e3, "tick_p99_ms": tick.percentile(99) * 1e3,
        "latency_ms_median": float(np.nanmedian(lat) * 1e3),
        "goals": [asdict(g) for g in goal_results], "goals_reached": sum(g.reached for g in goal_results),
        # a goal reached only because an earlier move (or a failed one) left the hands within reach of it
        "goals_reached_by_moving": sum(g.reached and not g.already_there for g in goal_results),
        "goals_total": len(goals), "hand_travel_m": state["travel"],
        "collision_frames": ws.collision_frames, "contact_events": ws.contact_events,
        "max_penetration_m": ws.max_penetration_m, "min_clearance_m": ws.min_clearance_m,
        "touched": sorted(f"{a} ~ {b}" for a, b in ws.touched), "world_frames": ws.frames,
        "world_late_frames": ws.late_frames, "render_ms_mean": ws.render_s / max(ws.frames, 1) * 1e3,
        "encode_ms_mean": boards.encode_s / max(ws.frames, 1) * 1e3,
        "sensor_frames_sent": sum(b.frames for b in boards.boards), "sensor_frames_applied": int(asm.frames.sum()),
        "recording": {"path": str(out / RECORDING), "messages": writer.messages, "bytes": writer.bytes},
        "scene": json.loads(scene.to_json()),
    }
    files = [str(out / RECORDING), str(out / SCENE), str(out / COMMANDS)]
    if cfg.frames and captured and series:
        from .render import render_frames, render_timeline

        files += render_frames(captured, robot, scene, goals, frames_dir, cfg.frames)
        files.append(render_timeline(np.array(series, float), goals, out / "timeline.png"))
    summary["files"] = files
    (out / SUMMARY).write_text(json.dumps(summary, indent=2, default=float) + "\n")
    files.append(str(out / SUMMARY))
    return DemoResult(summary["ok"], problems + failures, summary, files, interrupted)


def _failures(goal_results: list[GoalResult], goals: list[Goal], ws) -> list[str]:
    """What the run failed at: each goal missed (or never sent), and contacts with any robot part."""
    out = [f"goal '{g.name}' not reached: the farther hand was {g.final_hand_error_m:.2f} m from it after "
           f"{g.time_s:.1f} s" for g in goal_results if not g.reached]
    out += [f"goal '{g.name}' never sent (the run stopped first)" for g in goals[len(goal_results):]]
    if ws.contact_events:
        out.append(f"{ws.contact_events} contacts between the robot and an obstacle over {ws.collision_frames} "
                   f"frames (deepest {ws.max_penetration_m * 1e3:.0f} mm): "
                   + ", ".join(sorted(f"{a} ~ {b}" for a, b in ws.touched)))
    return out
