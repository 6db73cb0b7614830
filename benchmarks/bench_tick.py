"""Tick latency, snapshot to command (perceive + infer + rank + safety), for N = 1, 8, 32.

With the shipped model (host/armor_runtime/models/armor_small.onnx) when it exists; until
then an untrained `small` policy exported through the real pipeline (armor_train), which
costs the same to run. The snapshot is a room at 0.8-2.5 m seen by all 40 sensors.

Refinement (issue #27, ``[refine]``): the same room with a blob of points round every candidate's
hands half-way, so that every candidate collides and each tick refines the configured seeds; budget
p99 < 50 ms at N = 32 with the refinement's share printed.

Budgets: the whole tick under one sensor period (66 ms) at N = 32 on this CPU, p99 included
(issue #15); candidate overhead N = 32 over N = 1 well under the paper's 4.8x (240 ms over
50 ms, RTX 4090). Run with the ranker the runtime picks (``auto``: the compiled kernel where
numba is installed) and, at N = 32, with the numpy fast path it replaces, in the same run.
The machine is shared: the load average is printed with the timings.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from armor_runtime.core.joints import JointHistory
from armor_runtime.core.snapshot import Snapshot
from armor_runtime.planning.policy import DEFAULT_MODEL
from armor_runtime.planning.tick import Runtime
from armor_runtime.robot.model import ARM_JOINTS, N_ARM_JOINTS, RobotModel
from armor_runtime.sensors.constellation import load_constellation
from armor_runtime.sensors.fingerprint import content_hash
from armor_runtime.service.config import config_from_dict

from .timing import report, time_calls

BUDGET_S = 1 / 15
PAPER_RATIO = 240 / 50


def _models(tmp: Path) -> list[tuple[Path, str]]:
    if DEFAULT_MODEL.is_file():
        return [(DEFAULT_MODEL, f"shipped model {DEFAULT_MODEL.name}")]
    return [_export(tmp, layout) for layout in ("shared", "act")]


def _export(tmp: Path, layout: str) -> tuple[Path, str]:
    from armor_train.policy.configuration_act import preset
    from armor_train.policy.export import export
    from armor_train.policy.modeling_act import ACTPolicy
    from armor_train.policy.train import save_checkpoint

    robot = RobotModel.load()
    constellation = load_constellation(robot=robot)
    h = content_hash(robot, constellation)
    cfg = preset("small", n_sensors=40, chunk=15, layout=layout)
    pol = ACTPolicy(cfg)
    pol.set_kinematics(robot, constellation)
    save_checkpoint(tmp / f"{layout}.pt", config=cfg.to_dict(), model=pol.state_dict(), hash=h, rate_hz=15.0,
                    joint_names=list(ARM_JOINTS), data={"samples": {"train": 0, "val": 0}, "sensor": "tof"},
                    step=0, epoch=0, sensor="tof")
    export(tmp / f"{layout}.pt", tmp / f"{layout}.onnx", expected_hash=h, check=False)
    return tmp / f"{layout}.onnx", f"untrained 'small', {layout} layout, exported by armor_train (no shipped model yet)"


def main() -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.8, 2.5, (40, 64)).astype(np.float32)
    valid = rng.random((40, 64)) < 0.95
    snap = Snapshot(10.0, np.where(valid, depth, 0), valid, np.full(40, 9.97), np.full(40, 0.03),
                    np.zeros(40, bool), seq=1)
    hist = JointHistory()
    hist.add(9.0, np.zeros(N_ARM_JOINTS))
    hist.add(10.0, np.zeros(N_ARM_JOINTS))
    goal = np.zeros(N_ARM_JOINTS)
    goal[[ARM_JOINTS.index("left_shoulder_pitch_joint"), ARM_JOINTS.index("right_shoulder_pitch_joint")]] = -0.8
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    with tempfile.TemporaryDirectory() as tmp:
        for path, what in _models(Path(tmp)):
            print(f"model: {what}")
            _ticks(path, snap, hist, goal)
            refine_ticks(path, snap, hist, goal)  # refinement (#27), section at the end of this file
            view_overhead(path, snap, hist, goal)  # live view (#20), section at the end of this file


def _ticks(path: Path, snap: Snapshot, hist: JointHistory, goal: np.ndarray) -> None:
    medians = {}
    for n, kind in ((1, "auto"), (8, "auto"), (32, "auto"), (32, "fast")):
        rt = Runtime.from_config(config_from_dict({"planner": {"model": str(path), "candidates": n},
                                                   "ranker": {"kind": kind}}), check_deadline=False)
        res = rt.tick(snap, hist, goal, now=10.0)
        times = time_calls(lambda rt=rt: rt.tick(snap, hist, goal, now=10.0), repeat=40, warmup=2, min_seconds=1.0)
        if kind == "auto":
            medians[n] = float(np.median(times))
        report(f"tick N={n:2d} ranker {rt.ranker.kind:6s} ({len(res.cloud)} points)", times, BUDGET_S)
        print(f"    p99 {np.percentile(times, 99) * 1e3:.1f} ms (target < {BUDGET_S * 1e3:.0f}); "
              f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
        stages = {k: [] for k in ("perceive", "infer", "rank")}
        for _ in range(8):
            r = rt.tick(snap, hist, goal, now=10.0)
            for k in stages:
                stages[k].append(r.times[k])
        print("    stages median ms: " + ", ".join(f"{k} {np.median(v) * 1e3:.1f}" for k, v in stages.items()))
    print(f"candidate overhead N=32 / N=1: {medians[32] / medians[1]:.2f}x (paper {PAPER_RATIO:.1f}x)")


# ---- live view overhead (issue #20, armor_runtime.view) -------------------------------------------
# A separate section so that other changes to this file merge cleanly. Ticks paced at 15 Hz (the
# runtime's rate) with the view off, logging to an .rrd file, and streaming to a served viewer (the
# `rerun --serve-web` process, no browser attached); every tick is handed to the view (max_hz 0, the
# worst case). Blocks of the three alternate so that load from other processes falls on all of them.
# "tick" is Runtime.tick alone, "hand-off" the observer call the loop makes after sending.

VIEW_RATE_HZ = 15.0
VIEW_BLOCK_S = 2.0
VIEW_BLOCKS = 4
VIEW_CANDIDATES = 8


def view_overhead(path: Path, snap: Snapshot, hist: JointHistory, goal: np.ndarray) -> None:
    import time

    try:
        from armor_runtime.view.options import LiveView
        from armor_runtime.view.server import ViewServer
    except ImportError as e:  # pragma: no cover - the [view] extra is optional
        print(f"view overhead: skipped ({e}; pip install 'armor-runtime[view]')")
        return
    try:
        import rerun  # noqa: F401
    except ImportError:
        print("view overhead: skipped (rerun-sdk not installed; pip install 'armor-runtime[view]')")
        return
    rt = Runtime.from_config(config_from_dict({"planner": {"model": str(path), "candidates": VIEW_CANDIDATES}}),
                             check_deadline=False)
    const = rt.perception.constellation
    q = hist.latest
    with tempfile.TemporaryDirectory() as tmp:
        views = {"rrd file": LiveView("bench", None, str(Path(tmp) / "bench.rrd")),
                 "served viewer": LiveView("bench", ViewServer(grpc_port=0, web_port=0), None)}
        observers = {"view off": None, **{k: v.observer(rt.robot, const, max_hz=0) for k, v in views.items()}}
        ticks: dict[str, list] = {k: [] for k in observers}
        hand: dict[str, list] = {k: [] for k in observers}
        for _ in range(3):
            rt.tick(snap, hist, goal, now=10.0)  # warm-up
        for _ in range(VIEW_BLOCKS):
            for name, obs in observers.items():
                period, next_t = 1.0 / VIEW_RATE_HZ, time.perf_counter()
                end = next_t + VIEW_BLOCK_S
                while time.perf_counter() < end:
                    t0 = time.perf_counter()
                    res = rt.tick(snap, hist, goal, now=10.0)
                    t1 = time.perf_counter()
                    if obs is not None:
                        obs(snap, res, q, goal, {**res.times, "tick": t1 - t0})
                        hand[name].append(time.perf_counter() - t1)
                    ticks[name].append(t1 - t0)
                    next_t += period
                    time.sleep(max(0.0, next_t - time.perf_counter()))
        for obs in observers.values():
            if obs is not None:
                obs.flush()
        stats = {k: o.stats() for k, o in observers.items() if o is not None}
        for v in views.values():
            v.close()
    print(f"live view: {VIEW_CANDIDATES} candidates, ticks paced at {VIEW_RATE_HZ:g} Hz, "
          f"{VIEW_BLOCKS} x {VIEW_BLOCK_S:g} s blocks per condition, every tick handed to the view")
    base = np.median(ticks["view off"])
    for name, ts in ticks.items():
        report(f"  tick, {name}", np.asarray(ts), BUDGET_S)
        if name != "view off":
            p50, p99 = np.median(ts), np.percentile(ts, 99)
            p99_off = np.percentile(ticks["view off"], 99)
            print(f"    tick median {100 * (p50 / base - 1):+.1f} %, p99 {100 * (p99 / p99_off - 1):+.1f} % vs off; "
                  f"hand-off median {np.median(hand[name]) * 1e6:.0f} us, max {np.max(hand[name]) * 1e6:.0f} us; "
                  f"frames logged {stats[name]['logged']}, dropped {stats[name]['dropped']} of "
                  f"{stats[name]['offered']}; logging thread CPU {stats[name]['cpu_ms_per_frame']:.1f} ms/frame "
                  f"({stats[name]['cpu_ms_per_frame'] * 10 / 1e3:.1%} of a core at the default 10 frames/s)")
# ---- end of the live view section ------------------------------------------------------------------


# ---- refinement on a dead end (issue #27, planning/refine.py) ------------------------------------
# The room above plus a blob of points round every candidate's hands half-way through its chunk
# (6 points at 2 cm each), added to the cloud perception makes: every candidate of N = 32 collides,
# so every tick ranks them, then refines the configured seeds ([refine] defaults) and sends the winner.

REFINE_BUDGET_S = 0.050  # issue #27: the whole tick, p99, N = 32 ranked and the seeds refined


def refine_ticks(path: Path, snap: Snapshot, hist: JointHistory, goal: np.ndarray) -> None:
    from dataclasses import replace

    rt = Runtime.from_config(config_from_dict({"planner": {"model": str(path), "candidates": 32}}),
                             check_deadline=False)
    res = rt.tick(snap, hist, goal, now=10.0)
    mid = rt.robot.hand_positions(res.candidates[:, 7]).reshape(-1, 3)  # (64, 3): every candidate's hands
    u = np.random.default_rng(1).standard_normal((len(mid) * 6, 3))
    blob = np.repeat(mid, 6, 0) + 0.02 * u / np.linalg.norm(u, axis=1, keepdims=True)
    cloud = rt.perception.cloud

    def with_blob(*a, **kw):
        c = cloud(*a, **kw)
        return replace(c, points=np.vstack([c.points, blob]),
                       sensor=np.concatenate([c.sensor, np.zeros(len(blob), int)]))

    rt.perception.cloud = with_blob
    res = rt.tick(snap, hist, goal, now=10.0)
    ticks, share, wins = [], [], 0
    for _ in range(60):
        rt.refiner.forget()  # every tick from scratch: no warm start from the last one
        t0 = time.perf_counter()
        res = rt.tick(snap, hist, goal, now=10.0)
        total = time.perf_counter() - t0
        ticks.append(total)
        share.append(res.times.get("refine", 0.0) / total)
        wins += rt.mode == "refine"
    times = np.array(ticks)
    report(f"tick N=32 dead end + refine ({len(res.cloud)} points, {rt.refiner.cfg.seeds} seeds)", times,
           REFINE_BUDGET_S)
    last = rt.refiner.last
    print(f"    p99 {np.percentile(times, 99) * 1e3:.1f} ms (target < {REFINE_BUDGET_S * 1e3:.0f}); refine share "
          f"median {np.median(share) * 100:.0f} %; refined chunk won {wins} of {len(ticks)} ticks "
          f"(last: seed {last.seed or '-'}, {last.iterations} iterations, stopped by {last.stopped}); "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
