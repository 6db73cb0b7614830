"""Policy inference in ONNX Runtime on this CPU, and training throughput.

Inference: ``small`` and ``full``, both layouts (``act``: the observation is re-encoded for
each of N candidates; ``shared``: encoded once), and ``small`` shared with the path clearance input
(policy/pathclear.py: computed once per observation, not per candidate), alone and with the path bent
in 8 steps and the push head, N = 1 and N = 32, median and p90 ms. The
weights are random: speed does not depend on their values. Budgets (the paper's RTX 4090
anchor, ARMOR Sec. IV): 50 ms for one pass, 240 ms for N candidates with ranking; the
planner's ranker needs part of the 240 ms, so the N = 32 policy call is held to 200 ms.

Training: samples/s of one optimiser step (L1 + KL, AdamW) for ``small`` at batch 32 on
synthetic 40 x 8 x 8 inputs (no budget: it says how long a training run takes here).

``python -m benchmarks bench_policy`` (ARMOR_BENCH_FULL=0 skips the 84 M model, whose two
exports take about a minute; ARMOR_BENCH_THREADS sets ONNX Runtime's intra-op threads,
default 2: on a busy machine 1 is often faster than 2 oversubscribed ones).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from armor_runtime.core.contract import INPUT_NAMES
from armor_runtime.robot.model import ARM_JOINTS, RobotModel
from armor_runtime.sensors.constellation import load_constellation
from armor_train.policy.configuration_act import preset
from armor_train.policy.export import example_inputs, export
from armor_train.policy.modeling_act import ACTObjective, ACTPolicy
from armor_train.policy.train import save_checkpoint

from .timing import report, time_calls

BUDGET_ONE_PASS_S = 0.050  # paper: 50 ms per pass (RTX 4090)
BUDGET_N32_S = 0.200  # paper: 240 ms with ranking; leave 40 ms for the ranker


#: The path clearance input alone, and with the bent path and its push head (policy/pathclear.py).
PATH = {"path_clearance": True}
BENT = {"path_clearance": True, "path_bend_steps": 8, "path_push_head": True}


def _label(extra: dict) -> str:
    bend = extra.get("path_bend_steps")
    return f"path clearance, bent {bend} steps" if bend else "path clearance"


def _export(cfg, directory: Path) -> Path:
    policy = ACTPolicy(cfg)
    robot = RobotModel.load()
    policy.set_kinematics(robot, load_constellation(robot=robot))
    policy.depth_mean.fill_(1.0)
    ck = directory / f"{cfg.name}-{cfg.layout}.pt"
    save_checkpoint(ck, config=cfg.to_dict(), model=policy.state_dict(), hash="sha256:bench", rate_hz=15.0,
                    joint_names=list(ARM_JOINTS), data={}, step=0, epoch=0)
    out = directory / f"{cfg.name}-{cfg.layout}.onnx"
    export(ck, out, check=False)
    return out, policy.eval()


def bench_inference(name: str, directory: Path) -> None:
    variants = [("act", {}), ("shared", {})] + ([("shared", PATH), ("shared", BENT)] if name == "small" else [])
    for layout, extra in variants:
        cfg = preset(name, layout=layout, **extra)
        path, policy = _export(cfg, directory)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(os.environ.get("ARMOR_BENCH_THREADS", "2"))
        opts.inter_op_num_threads = 1
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        for n in (1, 32):
            feeds = {k: v.numpy() for k, v in zip(INPUT_NAMES, example_inputs(policy, n))}
            repeat = 50 if name == "small" else (20 if n == 1 else 5)
            t = time_calls(lambda feeds=feeds, sess=sess: sess.run(["actions"], feeds), repeat=repeat, warmup=2,
                           min_seconds=0.0)
            budget = BUDGET_ONE_PASS_S if n == 1 else BUDGET_N32_S
            label = f"{layout} + {_label(extra)}" if extra else layout
            report(f"ORT CPU {name:5s} layout {label:6s} N={n:2d}", t, budget)


def median_train_step(policy, objective, cfg, batch: int, steps: int, invalid_share: float = 0.0) -> float:
    """Median seconds of one AdamW step on random inputs (two warm-up steps not counted)."""
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr)
    g = torch.Generator().manual_seed(0)
    q, goal = torch.randn(batch, cfg.n_joints, generator=g), torch.randn(batch, cfg.n_joints, generator=g)
    depth = torch.rand(batch, cfg.n_sensors, *cfg.image_hw, generator=g) * 2
    valid = (torch.rand(batch, cfg.n_sensors, *cfg.image_hw, generator=g) >= invalid_share).float()
    actions = q[:, None] + 0.1 * torch.randn(batch, cfg.chunk, cfg.n_joints, generator=g)
    times = []
    for i in range(steps + 2):
        t0 = time.perf_counter()
        loss = objective(q, goal, depth, valid, actions)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_training(name: str = "small", batch: int = 32, steps: int = 6, **extra) -> None:
    cfg = preset(name, **extra)
    policy = ACTPolicy(cfg).train()
    if cfg.needs_kinematics:
        robot = RobotModel.load()
        policy.set_kinematics(robot, load_constellation(robot=robot))
    objective = ACTObjective(policy)
    med = median_train_step(policy, objective, cfg, batch, steps, invalid_share=0.0)
    label = f"{name} + {_label(extra)}" if extra else name
    print(f"train {label} batch {batch} (torch {torch.get_num_threads()} threads): median step {med * 1e3:.0f} ms = "
          f"{batch / med:.0f} samples/s")


def main() -> None:
    names = ["small"] + ([] if os.environ.get("ARMOR_BENCH_FULL", "1") == "0" else ["full"])
    with tempfile.TemporaryDirectory() as d:
        for name in names:
            bench_inference(name, Path(d))
    bench_training("small")
    bench_training("small", **PATH)
    bench_training("small", **BENT)
