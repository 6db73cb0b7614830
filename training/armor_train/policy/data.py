"""The training view of a generated dataset: HDF5 shards -> torch samples, split by seed.

Schema: docs/interfaces.md "Dataset (HDF5)". Reading and the split rule belong to the data
generator (``armor_train.dataset.DatasetReader``, ``split_of``): the split is a function of
the seed, so train, validation and test never share a scene.
Normalisation statistics come from the train split only.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from armor_runtime.core.errors import InputError
from armor_runtime.robot.model import ARM_JOINTS

from ..dataset import DatasetReader
from ..strategies import STRATEGIES

SENSOR_KEYS = {"tof": ("tof_depth", "tof_valid", "hash"), "exo": ("exo_depth", "exo_valid", "exo_hash")}
# Floors on standard deviations, so a joint that never moves in the data does not divide by ~0.
_STD_FLOOR = {"qpos": 1e-2, "action": 1e-3, "depth": 1e-2}


class PolicyDataset(Dataset):
    """Samples of one split, held in memory: ``dict(qpos (14,), goal (14,), depth (M, H, W),
    valid (M, H, W) float 0/1, actions (k, 14), strategy ())``.

    ``sensor`` picks the egocentric ToF images (``tof``) or the exocentric rig (``exo``);
    ``limit`` keeps only the split's first samples (small-data experiments).
    Memory: about 21 kB per ToF sample (50 k samples ~ 1 GB).
    """

    def __init__(self, directory: str | Path | list, split: str, sensor: str = "tof", limit: int | None = None):
        if sensor not in SENSOR_KEYS:
            raise InputError(f"sensor must be one of {', '.join(SENSOR_KEYS)}, got {sensor!r}")
        depth_key, valid_key, hash_key = SENSOR_KEYS[sensor]
        self.split, self.sensor = split, sensor
        sources = [Path(p) for p in directory] if isinstance(directory, (list, tuple)) else [Path(directory)]
        if not sources:
            raise InputError("no dataset shards given")
        self.directory = sources[0]
        with DatasetReader(*sources) as reader:
            if sensor == "exo" and not reader.has_exo:
                raise InputError(f"{directory}: not every shard has exocentric images "
                                 f"(add them: armor-train datagen --add-exo {directory})")
            self.shards = list(reader.files)
            rows = reader.indices(split)
            if limit is not None:
                rows = rows[:limit]  # the first samples of the split: what 'measure --limit' reads too
            self.rows = rows
            self._parts = [(self.shards, rows)]  # (shards, their rows), in order: scenes() reads each from its own
            if rows.size == 0:
                raise InputError(f"{directory}: no samples in split {split!r}")
            a = reader.read(["qpos", "goal", "actions", depth_key, valid_key, "strategy"], rows)
            # generator v4: how many expert paths the row's scene has (1 before v4)
            multi = "n_modes" in reader._h5[0]
            n_modes = reader.read(["n_modes"], rows)["n_modes"] if multi else np.ones(len(rows), np.uint8)
            joint_names = reader.attrs["joint_names"]
            self.attrs = {"hash": str(reader.attrs[hash_key]), "rate_hz": reader.rate_hz, "chunk": reader.chunk,
                          "joint_names": json.loads(joint_names) if isinstance(joint_names, str) else joint_names,
                          "generator_version": str(reader.attrs.get("generator_version", ""))}
        if tuple(self.attrs["joint_names"]) != ARM_JOINTS:
            raise InputError(f"{self.shards[0]}: joint_names differ from ARM_JOINTS (another robot's data?)")
        self.qpos = torch.from_numpy(a["qpos"].astype(np.float32))
        self.goal = torch.from_numpy(a["goal"].astype(np.float32))
        self.actions = torch.from_numpy(a["actions"].astype(np.float32))
        self.depth = torch.from_numpy(a[depth_key].astype(np.float32))
        self.valid = torch.from_numpy(a[valid_key].astype(np.float32))
        self.strategy = torch.from_numpy(a["strategy"].astype(np.int64))
        self.n_modes = torch.from_numpy(np.asarray(n_modes).astype(np.int64))
        #: after :meth:`load_obstacles`: each row's true obstacles as padded tensors (policy/collision.py),
        #: for the v2 objective's clearance term; batches then carry them as ``obs_*``
        self.obstacles = None

    def __len__(self) -> int:
        return self.qpos.shape[0]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        out = {"qpos": self.qpos[i], "goal": self.goal[i], "depth": self.depth[i], "valid": self.valid[i],
               "actions": self.actions[i], "strategy": self.strategy[i], "n_modes": self.n_modes[i]}
        if self.obstacles is not None:
            out.update({f"obs_{k}": v[i] for k, v in self.obstacles.items()})
        return out

    def load_obstacles(self) -> PolicyDataset:
        """Read every row's scene into :attr:`obstacles` (the v2 objective needs them; about 60 B per row)."""
        from .collision import obstacle_tensors

        self.obstacles = obstacle_tensors(self.scenes(range(len(self))))
        return self

    def scenes(self, positions) -> list[str]:
        """The stored scene JSON (docs/interfaces.md) of samples at ``positions`` in this split."""
        positions = [int(i) for i in positions]
        out: dict[int, str] = {}
        first = 0
        for shards, rows in self._parts:
            mine = [i for i in positions if first <= i < first + len(rows)]
            if mine:
                with DatasetReader(*shards) as reader:
                    column = reader.column("scene")
                out.update({i: column[rows[i - first]] for i in mine})
            first += len(rows)
        return [out[i] for i in positions]

    def extend(self, other: PolicyDataset) -> PolicyDataset:
        """Append ``other``'s rows (the same split and sensor, from shards finished since).

        Why: a trainer beside a running datagen (``armor-train train --follow``) takes up each
        shard as it completes; the shards must be mergeable with the ones the run started on
        (the dataset reader's own check) and the images the same shape."""
        if (other.split, other.sensor) != (self.split, self.sensor):
            raise ValueError(f"cannot extend {self.split}/{self.sensor} rows with {other.split}/{other.sensor}")
        DatasetReader(*self.shards, *other.shards).close()  # one robot, sensors, generator and config
        if other.image_shape != self.image_shape:
            raise InputError(f"{other.shards[0]}: images {other.image_shape}, the run's are {self.image_shape}")
        if self.obstacles is not None and other.obstacles is None:
            other.load_obstacles()
        for name in ("qpos", "goal", "actions", "depth", "valid", "strategy", "n_modes"):
            setattr(self, name, torch.cat([getattr(self, name), getattr(other, name)]))
        if self.obstacles is not None:
            self.obstacles = {k: torch.cat([v, other.obstacles[k]]) for k, v in self.obstacles.items()}
        self._parts += other._parts
        self.shards += other.shards
        return self

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(M, H, W)`` of the depth images."""
        return tuple(self.depth.shape[1:])

    def strategy_mix(self) -> dict[str, int]:
        counts = Counter(self.strategy.tolist())
        return {name: int(counts.get(i, 0)) for i, name in enumerate(STRATEGIES)}


def compute_stats(ds: PolicyDataset, predict_delta: bool) -> dict[str, np.ndarray]:
    """Normalisation statistics of one (training) split.

    Joint positions (qpos and goal together, they live in the same space) and actions (as
    offsets from qpos when ``predict_delta``) per joint; depth as one scalar over valid zones.
    """
    joints = torch.cat([ds.qpos, ds.goal]).double()
    act = ds.actions.double()
    if predict_delta:
        act = act - ds.qpos.double()[:, None, :]
    act = act.reshape(-1, act.shape[-1])
    d = ds.depth[ds.valid > 0.5].double()
    if d.numel() == 0:
        d = torch.ones(1, dtype=torch.float64)
    return {
        "qpos_mean": joints.mean(0).float().numpy(),
        "qpos_std": joints.std(0).clamp_min(_STD_FLOOR["qpos"]).float().numpy(),
        "action_mean": act.mean(0).float().numpy(),
        "action_std": act.std(0).clamp_min(_STD_FLOOR["action"]).float().numpy(),
        "depth_mean": np.float32(d.mean()),
        "depth_std": np.float32(max(float(d.std()) if d.numel() > 1 else 1.0, _STD_FLOOR["depth"])),
    }


def data_summary(train: PolicyDataset, val: PolicyDataset) -> dict:
    """What a model was trained on, for its metadata and model card."""
    return {"samples": {"train": len(train), "val": len(val)}, "strategy_mix_train": train.strategy_mix(),
            "sensor": train.sensor, "image_shape": list(train.image_shape), "shards": len(train.shards),
            "hash": train.attrs["hash"], "rate_hz": train.attrs["rate_hz"], "chunk": train.attrs["chunk"],
            "generator_version": train.attrs["generator_version"]}
