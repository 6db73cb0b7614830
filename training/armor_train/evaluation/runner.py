"""The whole evaluation: every method with every perception rig, on every sequence source.

Sources (``sequences.py``): the held-out test split (collision avoidance with obstacles, as
in the paper), the scene families the evaluation builds itself (``families.py``) and an
external scene file. The sensors are simulated live at every observation, so closed-loop
methods see the world they changed. Results are kept per (family, rig, method, mode); the
methods that do not perceive (straight line, hold) run once, under rig ``-``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armor_runtime.core.errors import InputError
from armor_runtime.planning.perception import Perception
from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import EXO_CONSTELLATION
from armor_runtime.service.config import PerceptionConfig

from ..sim.simulator import Simulator
from .episodes import EpisodeResult, run_episode
from .families import FAMILIES, FamilyBuilder
from .methods import (
    METHODS,
    PERCEIVING,
    POLICY_METHODS,
    RIGS,
    Hold,
    RRTMethod,
    RuntimeMethod,
    StraightLine,
    build_runtime,
    policy_constellation,
)
from .sequences import Sequence, from_test_split, load_scenes

MODES = ("open", "closed")
NO_RIG = "-"  # rig of the methods that do not perceive


@dataclass(frozen=True)
class EvalConfig:
    data: Path | None  # dataset whose test split is used; None: regenerate run_seed's test split
    models: dict[str, Path]  # rig -> ONNX policy trained on that rig
    sequences: int = 24  # from the test split (0: none)
    methods: tuple[str, ...] = METHODS
    rigs: tuple[str, ...] = RIGS
    modes: tuple[str, ...] = MODES
    candidates: int = 32
    sampling_time_s: float = 1.0
    seed: int = 0
    run_seed: int = 0  # with data=None: the data-generation run whose test seeds are rebuilt
    families: tuple[str, ...] = ()
    family_sequences: int = 0  # per family
    scenes: Path | None = None  # an external scene set (docs/interfaces.md)
    horizon: int = 0  # closed-loop ticks per episode; 0: two policy chunks

    def __post_init__(self):
        for name, allowed, got in (("method", METHODS, self.methods), ("rig", RIGS, self.rigs),
                                   ("mode", MODES, self.modes), ("family", FAMILIES, self.families)):
            bad = [g for g in got if g not in allowed]
            if bad:
                raise InputError(f"eval: unknown {name} {bad[0]!r} (choose from {', '.join(allowed)})")
        if self.sequences < 0 or self.family_sequences < 0 or self.horizon < 0:
            raise InputError("eval: --sequences, --family-sequences and --horizon must not be negative")
        if self.sequences == 0 and not (self.families and self.family_sequences) and self.scenes is None:
            raise InputError("eval: nothing to evaluate (no test sequences, families or --scenes)")
        if self.candidates < 1:
            raise InputError("eval: --candidates must be at least 1")
        if not 0 < self.sampling_time_s <= 60:
            raise InputError("eval: --sampling-time must be in (0, 60] seconds")
        if any(m in POLICY_METHODS for m in self.methods):
            for rig in self.rigs:
                if rig not in self.models:
                    raise InputError(f"eval: no policy model given for the {rig} rig (--{rig}-model)")


@dataclass
class Cell:
    """Results of one (family, rig, method, mode) over its sequences."""

    episodes: list[EpisodeResult] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.episodes)

    @property
    def collided(self) -> int:
        return sum(e.score.collided for e in self.episodes)

    @property
    def colliding_poses(self) -> int:
        return sum(e.score.colliding_poses for e in self.episodes)

    @property
    def successes(self) -> int:
        return sum(e.score.success for e in self.episodes)

    @property
    def clean_successes(self) -> int:
        return sum(e.score.clean_success for e in self.episodes)

    @property
    def plan_seconds(self) -> np.ndarray:
        return np.array([t for e in self.episodes for t in e.plan_seconds])

    @property
    def holds(self) -> int:
        return sum(e.holds for e in self.episodes)

    @property
    def motion_seconds(self) -> np.ndarray:
        return np.array([e.motion_s for e in self.episodes])

    def parts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for e in self.episodes:
            for body, n in e.score.parts:
                out[body] = out.get(body, 0) + n
        return out


@dataclass
class EvalResult:
    config: EvalConfig
    cells: dict[tuple[str, str, str, str], Cell]  # (family, rig, method, mode)
    sequences: list[Sequence]
    model_info: dict[str, dict]
    wall_s: float
    k: int
    dt: float

    @property
    def families(self) -> list[str]:
        return list(dict.fromkeys(s.family for s in self.sequences))

    def count(self, family: str) -> int:
        return sum(s.family == family for s in self.sequences)


def collect_sequences(cfg: EvalConfig, sim: Simulator, k: int) -> list[Sequence]:
    seqs: list[Sequence] = []
    if cfg.scenes is not None:
        seqs += load_scenes(cfg.scenes, sim.robot)
    if cfg.sequences:
        seqs += from_test_split(cfg.data, cfg.run_seed, cfg.sequences)
    if cfg.families and cfg.family_sequences:
        builder = FamilyBuilder(sim, k, cfg.seed)
        for f in cfg.families:
            seqs += builder.build(f, cfg.family_sequences)
    return seqs


def build_methods(cfg: EvalConfig, robot: RobotModel, sim: Simulator) -> tuple[dict, dict, int, float]:
    """``{(rig, method): method}``, model info per rig, chunk k and control period dt."""
    k, rate = 15, 15.0
    info, methods = {}, {}
    for rig in cfg.rigs:
        cons = None if rig == "ego" else EXO_CONSTELLATION
        image = None if rig == "ego" else sim.exo_size
        if any(m in POLICY_METHODS for m in cfg.methods):
            for m in POLICY_METHODS:
                if m in cfg.methods:
                    n = cfg.candidates if m in ("armor", "armor_refine") else 1
                    rt = build_runtime(cfg.models[rig], cons, n, image, refine=m.endswith("_refine"),
                                       line=m == "straight_refine")
                    methods[rig, m] = RuntimeMethod(rt, blind=m == "blind")
                    k, rate = rt.planner.chunk, rt.planner.rate_hz
            pol = rt.planner.policy
            info[rig] = {"path": str(cfg.models[rig]), "hash": pol.info.hash, "chunk": pol.info.chunk}
    dt = 1.0 / rate
    for rig in cfg.rigs:
        if "rrt" in cfg.methods:
            seen = sim.constellation if rig == "ego" else policy_constellation(sim.exo, sim.exo_size)
            perception = Perception.from_config(PerceptionConfig(), robot, seen)
            methods[rig, "rrt"] = RRTMethod(robot, perception, k, dt, cfg.sampling_time_s, cfg.seed)
    if "straight" in cfg.methods:
        methods[NO_RIG, "straight"] = StraightLine(robot, k, dt)
    if "hold" in cfg.methods:
        methods[NO_RIG, "hold"] = Hold(robot, k, dt)
    order = {m: i for i, m in enumerate(METHODS)}
    methods = dict(sorted(methods.items(), key=lambda kv: (kv[0][0] == NO_RIG, kv[0][0], order[kv[0][1]])))
    return methods, info, k, dt


def evaluate(cfg: EvalConfig, progress=None) -> EvalResult:
    t_start = time.perf_counter()
    logging.getLogger("armor.control").setLevel(logging.ERROR)  # holds are counted, not logged per tick
    robot = RobotModel.load()
    sim = Simulator(robot=robot, exo=True)
    methods, info, k, dt = build_methods(cfg, robot, sim)
    seqs = collect_sequences(cfg, sim, k)
    horizon = cfg.horizon or 2 * k
    cells: dict[tuple[str, str, str, str], Cell] = {}
    total = len(seqs) * len(methods) * len(cfg.modes)
    done = 0
    for seq in seqs:
        for (rig, name), method in methods.items():
            for mode in cfg.modes:
                res = run_episode(sim, method, rig, seq, mode, k, dt, horizon)
                cells.setdefault((seq.family, rig, name, mode), Cell()).episodes.append(res)
                done += 1
                if progress:
                    progress(done, total)
    return EvalResult(cfg, cells, seqs, info, time.perf_counter() - t_start, k, dt)


__all__ = ["EvalConfig", "EvalResult", "Cell", "MODES", "NO_RIG", "PERCEIVING", "evaluate"]
