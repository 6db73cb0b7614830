"""Tiny datasets in the generator's schema, written with the generator's own ShardWriter."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import load_constellation
from armor_runtime.sensors.fingerprint import content_hash
from armor_train.dataset import ShardSchema, ShardWriter, shard_name

N_TOF = 4  # fewer sensors than the real 40 keeps the tests fast; the model takes any M


@pytest.fixture(scope="session")
def real_hash() -> str:
    robot = RobotModel.load()
    return content_hash(robot, load_constellation(robot=robot))


def write_dataset(directory, n: int, *, kind: str = "reach", chunk: int = 5, seed: int = 0,
                  hash_: str = "sha256:0000000000000000", exo_hw=None, n_tof: int = N_TOF, shard=(0, 1),
                  planned: int | None = None, offset: int = 0) -> None:
    """``kind``: ``reach`` (actions move from qpos toward the goal by an amount set by the
    depth seen by sensor 0: the policy must read the images) or ``bimodal`` (the same
    observations, then + or - a fixed direction at random: only z can tell). ``shard`` (i, n),
    ``planned`` (scenes; more than ``n`` leaves it unfinished) and ``offset`` (its first row's
    index) write one shard of a larger run, mergeable with the others."""
    rng = np.random.default_rng(seed if not offset else (seed, offset))
    qpos = rng.uniform(-1, 1, (n, 14)).astype(np.float32)
    goal = rng.uniform(-1, 1, (n, 14)).astype(np.float32)
    depth = rng.uniform(0.1, 2.0, (n, n_tof, 8, 8)).astype(np.float32)
    valid = rng.random((n, n_tof, 8, 8)) > 0.2
    depth[~valid] = 0.0
    ramp = (np.arange(1, chunk + 1, dtype=np.float32) / chunk)[None, :, None]
    if kind == "reach":
        near = np.where(valid[:, 0], depth[:, 0], 2.0).mean(axis=(1, 2))  # (n,)
        gain = (0.2 + 0.3 * near / 2.0)[:, None, None]
        actions = qpos[:, None] + gain * ramp * (goal - qpos)[:, None]
    else:
        sign = rng.choice([-1.0, 1.0], n).astype(np.float32)[:, None, None]
        direction = np.linspace(-1, 1, 14, dtype=np.float32)[None, None, :]
        actions = qpos[:, None] + 0.5 * sign * ramp * direction
    schema = ShardSchema(chunk=chunk, n_tof=n_tof, n_exo=2 if exo_hw else 0, exo_hw=exo_hw)
    attrs = {"hash": hash_, "exo_hash": "sha256:1111111111111111", "rate_hz": 15.0, "chunk": chunk,
             "generator_version": "test", "config": json.dumps({"kind": kind}), "run_seed": seed,
             "shard": f"{shard[0]}/{shard[1]}", "first_index": offset}
    block = {"qpos": qpos, "goal": goal, "actions": actions.astype(np.float32), "tof_depth": depth,
             "tof_valid": valid, "strategy": np.full(n, 2, np.uint8),
             "seed": np.arange(seed * 100000 + offset, seed * 100000 + offset + n, dtype=np.int64),
             "index": np.arange(offset, offset + n, dtype=np.int64), "clearance": np.full(n, np.inf, np.float32),
             "scene": [json.dumps({"obstacles": []})] * n}
    if exo_hw:
        block["exo_depth"] = rng.uniform(0.3, 3.0, (n, 2, *exo_hw)).astype(np.float32)
        block["exo_valid"] = np.ones((n, 2, *exo_hw), bool)
    with ShardWriter(directory / shard_name(*shard), schema, attrs, planned=planned or n) as w:
        w.append(block)


def fit(directory, steps: int, seed: int = 0, **overrides):
    """Train a tiny policy directly (no CLI) on the train split; returns (policy in eval
    mode, the whole train split as one batch, the last loss terms)."""
    import torch

    from armor_train.policy.configuration_act import preset
    from armor_train.policy.data import PolicyDataset, compute_stats
    from armor_train.policy.modeling_act import ACTObjective, ACTPolicy

    torch.manual_seed(seed)
    ds = PolicyDataset(directory, "train")
    cfg = preset("tiny", n_sensors=N_TOF, chunk=ds.attrs["chunk"], **overrides)
    policy = ACTPolicy(cfg)
    policy.set_stats(compute_stats(ds, cfg.predict_delta))
    objective = ACTObjective(policy)
    opt = torch.optim.AdamW(policy.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        b = ds[torch.randint(0, len(ds), (16,), generator=g)]
        terms = objective(b["qpos"], b["goal"], b["depth"], b["valid"], b["actions"])
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
    return policy.eval(), ds[torch.arange(len(ds))], {k: float(v.detach()) for k, v in terms.items()}
