"""Expert data generation speed: generator v5 beside v4 in one run, rows per second, and where the time goes.

Budget (issue #26): 50 000 ToF rows within 60 minutes on a 2-core machine, i.e. at least
50000 / 3600 = 13.9 rows/s from two workers (6.9 rows/s per core), and, for the paper-sized set
(about 312k training sequences, paper Sec. IV), under an hour on a 16-core workstation. v4 is timed
from the git history (the last v4 commit, extracted to a temporary folder and run in a subprocess on
the same machine, alternating with v5 in rounds, so a change of load hits both); without git it is
skipped and said so. Also timed: one 40-sensor ToF frame (3x3 sub-rays per zone) and one
four-camera D435 frame at policy size and at full 1280 x 720, and a profile of one default-mix run
(which functions the time goes to: expert search, rendering, checks).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .timing import report, time_calls

PAPER_SEQUENCES = 312_000
CORES = 16
BUDGET_S = 3600.0
ROWS_BUDGET = 50_000  # ToF rows ...
ROWS_BUDGET_S = 3600.0  # ... within an hour ...
ROWS_CORES = 2  # ... on this kind of machine (issue #26)
N_PER_STRATEGY = 10  # per round
ROUNDS = 3  # v5 and v4 alternate, so a change in the machine's load hits both alike
V4_COMMIT = "60afe00"  # the last commit with generator version 4
ROOT = Path(__file__).resolve().parents[1]

# Times the default-mix strategies of whatever armor_train is on sys.path; prints one JSON line.
_TIMER = """
import json, sys, time
import numpy as np
from armor_train.datagen import DatagenConfig, SampleFactory
n, first = int(sys.argv[1]), int(sys.argv[2])
out = {}
for k, name in enumerate(("avoidance", "estop", "free")):
    f = SampleFactory(DatagenConfig(mix=tuple(1.0 if i == k else 0.0 for i in range(3))))
    f.sample(10_000)
    rows, t = 0, []
    for s in range(first, first + n):
        t0 = time.perf_counter()
        r = f.samples(s) if hasattr(f, "samples") else [f.sample(s)]
        t.append(time.perf_counter() - t0)
        rows += len(r)
    out[name] = {"s_per_scene": float(np.mean(t)), "rows_per_scene": rows / n}
print(json.dumps(out))
"""


def _time_tree(pythonpath: list[Path], n: int, first: int) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(map(str, pythonpath)), "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-c", _TIMER, str(n), str(first)], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _merge(parts: list[dict]) -> dict:
    return {k: {f: float(np.mean([p[k][f] for p in parts])) for f in parts[0][k]} for k in parts[0]}


def _both(n: int, rounds: int) -> tuple[dict, dict | None]:
    """v5 (this tree) and v4 (from git), alternating in ``rounds`` rounds of ``n`` scenes per strategy."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            tar = subprocess.run(["git", "-C", str(ROOT), "archive", V4_COMMIT, "host", "training"],
                                 capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=tar, check=True)
            old_path = [Path(tmp) / "host", Path(tmp) / "training"]
        except (OSError, subprocess.CalledProcessError):
            old_path = None
        new, old = [], []
        for r in range(rounds):
            new.append(_time_tree([ROOT / "host", ROOT / "training"], n, r * n))
            if old_path:
                old.append(_time_tree(old_path, n, r * n))
    return _merge(new), (_merge(old) if old else None)


def _rows(t: dict, mix) -> float:
    w = np.asarray(mix, float) / sum(mix)
    return float(sum(wi * t[k]["rows_per_scene"] for wi, k in zip(w, ("avoidance", "estop", "free"))))


def _profile(n: int = 60) -> None:
    """Where one default-mix worker's time goes (cProfile, cumulative), grouped by stage."""
    import cProfile
    import pstats

    from armor_train.datagen import DatagenConfig, SampleFactory

    f = SampleFactory(DatagenConfig())
    f.sample(10_000)
    prof = cProfile.Profile()
    prof.enable()
    for s in range(n):
        f.samples(s)
    prof.disable()
    st = pstats.Stats(prof).stats

    def cum(name: str, file: str = "") -> float:
        return sum(v[3] for k, v in st.items() if k[2] == name and k[0].endswith(file))

    total = cum("samples", "datagen.py")
    stages = (("expert search, avoidance (candidates, blocker, clutter, final check)", cum("avoidance", "experts.py")),
              ("  of which the clearance rule (sphere model vs primitives)", cum("sphere_gaps")),
              ("  of which self-collision checks of candidate paths (MuJoCo)", cum("_feasible", "experts.py")),
              ("  of which the blocker's placement (k-d tree gaps, sizing)", cum("_place_blocker", "experts.py")),
              ("  of which clutter pushed to its target clearance", cum("_place_clutter", "experts.py")),
              ("  of which obstacle SDFs (all of the above)", cum("signed_distance", "scene.py")),
              ("expert search, emergency stop", cum("estop", "experts.py")),
              ("motion windows (generator + self-collision)", cum("_window", "datagen.py")),
              ("ToF rendering (40 sensors, 9 sub-rays per zone)", cum("tof_depth")),
              ("scene build for rendering (MuJoCo model from XML)", cum("set_scene")))
    print(f"profile of {n} default-mix scenes, one worker, cProfile on: {total:.2f} s")
    for label, t in stages:
        print(f"  {label:72s} {t:6.2f} s  {100 * t / max(total, 1e-9):5.1f} %")


def _mix_time(t: dict, mix) -> float:
    w = np.asarray(mix, float) / sum(mix)
    return float(sum(wi * t[k]["s_per_scene"] for wi, k in zip(w, ("avoidance", "estop", "free"))))


def main() -> None:
    from armor_train.datagen import DatagenConfig, SampleFactory

    mix = DatagenConfig().mix
    v5, v4 = _both(N_PER_STRATEGY, ROUNDS)
    for name in ("avoidance", "estop", "free"):
        line = (f"datagen {name:9s} v5: {1 / v5[name]['s_per_scene']:5.1f} scenes/s per core "
                f"({v5[name]['rows_per_scene']:.2f} rows per scene)")
        if v4:
            ratio = v5[name]["s_per_scene"] / v4[name]["s_per_scene"]
            line += (f"; v4: {1 / v4[name]['s_per_scene']:5.1f} scenes/s ({v4[name]['rows_per_scene']:.2f} rows "
                     f"per scene; v5 costs {ratio:.2f}x per scene)")
        print(line)
    t5, r5 = _mix_time(v5, mix), _rows(v5, mix)
    rate = ROWS_CORES * r5 / t5
    need = ROWS_BUDGET / ROWS_BUDGET_S
    print(f"default mix {mix}: v5 {1 / t5:.1f} scenes/s = {r5 / t5:.1f} ToF rows/s per core; on {ROWS_CORES} cores "
          f"{rate:.1f} rows/s: {ROWS_BUDGET} rows in {ROWS_BUDGET / rate / 60:.0f} min (budget "
          f"{ROWS_BUDGET_S / 60:.0f} min, {need:.1f} rows/s: {need / rate:.2f}x of budget)")
    total = PAPER_SEQUENCES * t5 / CORES
    print(f"{PAPER_SEQUENCES} scenes on {CORES} cores: {total / 60:.0f} min (budget {BUDGET_S / 60:.0f} min: "
          f"{total / BUDGET_S:.2f}x of budget)")
    if v4:
        t4, r4 = _mix_time(v4, mix), _rows(v4, mix)
        print(f"default mix: v4 {1 / t4:.1f} scenes/s = {r4 / t4:.1f} rows/s per core; v5 costs {t5 / t4:.2f}x v4 per "
              f"scene and {(t5 / r5) / (t4 / r4):.2f}x per stored row")
    else:
        print(f"v4 baseline: not timed (needs the git history with commit {V4_COMMIT})")
    _profile()

    f = SampleFactory(DatagenConfig(exo=True))
    sim = f.sim
    sim.set_joints(f.generator.rest_pose())
    rng = np.random.default_rng(0)
    report("ToF frame, 40 sensors x 64 zones x 9 sub-rays", time_calls(lambda: sim.tof_frame(rng), repeat=50))
    report("D435 x4 policy images (80 x 45)", time_calls(lambda: sim.exo_depth(rng), repeat=50))
    report("D435 x4 full 1280 x 720", time_calls(lambda: sim.exo_depth(rng, full=True), repeat=2, warmup=0,
                                                min_seconds=0))
