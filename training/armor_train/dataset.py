"""The expert dataset on disk: HDF5 shards, their writer and reader, and the seed-based splits.

Schema (the contract in ``docs/interfaces.md``, "Dataset (HDF5)"). One shard file
``DIR/shard-IIIII-of-NNNNN.h5`` holds S samples:

==============================  ====================  ==============================================
dataset                         shape, dtype          meaning
==============================  ====================  ==============================================
``qpos``                        (S, 14) f4            current joints (ARM_JOINTS order, rad)
``goal``                        (S, 14) f4            goal joints
``actions``                     (S, k, 14) f4         expert joint targets for the next k steps
``tof_depth``, ``tof_valid``    (S, M, 8, 8) f4/bool  ToF images, metres, 0 where invalid; zone
                                                      ``i`` of the sensor is pixel ``[i // 8, i % 8]``
``exo_depth``, ``exo_valid``    (S, 4, H, W) f4/bool  downsampled D435 images (``--exo``, or added
                                                      later by ``--add-exo``)
``strategy``                    (S,) u1               0 avoidance, 1 emergency stop, 2 free motion
``seed``                        (S,) i8               the sample's own seed: rebuilds scene and motion
``scene``                       (S,) UTF-8 JSON       ``armor_train.sim.scene.Scene`` JSON
``index``                       (S,) i8               global sample index in the run (for merges)
``clearance``                   (S,) f4               min robot-obstacle distance along the expert
                                                      chunk (m; v5: the clearance rule, sphere model
                                                      vs true primitives; v4: MuJoCo geometry;
                                                      inf: no obstacles)
``mode``, ``n_modes``           (S,) u1               generator v4: this row's expert among the
                                                      ``n_modes`` clear expert paths of its scene
                                                      (rows of one scene share seed, index and
                                                      observation)
``straight_clearance``          (S,) f4               v4: min distance along the straight joint-space
                                                      line start -> goal (< 0: it collides)
``source``                      (S,) u1               v4: motion from 0 the built-in generator, 1 AMASS
``fallback``                    (S,) bool             v4: the drawn strategy never fitted; free motion
``time_scale``                  (S,) f4               v4: how much slower the motion was played to stay
                                                      within the velocity limits (1: not at all)
``rejected``                    (S,) u1               v4: motion windows rejected (self-collision,
                                                      speed, no fitting scene) before this one
==============================  ====================  ==============================================

Rows versus scenes (v4): one seed makes one scene and one row per expert path, so a shard
holds more rows than scenes. ``planned`` and ``scenes_written`` count scenes, ``written``
counts rows.

File attributes: ``hash``, ``exo_hash``, ``rate_hz``, ``chunk``, ``generator_version``,
``joint_names`` (JSON), ``config`` (JSON of the generation config), ``run_seed``, ``shard``
(``"i/n"``), ``first_index``, ``planned`` (scenes this shard will hold), ``written`` (rows
complete so far), ``scenes_written`` (scenes complete so far; the resume point), ``complete``
(set when ``scenes_written == planned``), ``count`` (scenes in the whole run), ``strategies``
(JSON names of the strategy codes), ``exo_size`` (``[W, H]``, only with exo images).

Why the extra ``written`` counter instead of the dataset length: datasets are resized before
a block is written, so after a crash the length can run ahead of the data; ``written`` is set
only after the block's data is flushed, and the writer truncates back to it when resuming.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armor_runtime.core.errors import InputError
from armor_runtime.robot.model import ARM_JOINTS, N_ARM_JOINTS

from .strategies import AVOIDANCE

SPLITS = ("train", "val", "test")
#: Split shares by seed (the paper holds out a test set of avoidance sequences; 90/5/5 here).
SPLIT_FRACTIONS = (0.90, 0.05, 0.05)
SHARD_RE = re.compile(r"^shard-(\d{5})-of-(\d{5})\.h5$")
REQUIRED = ("qpos", "goal", "actions", "tof_depth", "tof_valid", "strategy", "seed", "scene", "index", "clearance")
CONSISTENT_ATTRS = ("hash", "exo_hash", "rate_hz", "chunk", "generator_version", "joint_names", "config", "run_seed")


def shard_name(i: int, n: int) -> str:
    return f"shard-{i:05d}-of-{n:05d}.h5"


def complete_shards(directory: str | Path) -> list[Path]:
    """The shards of ``directory`` a datagen has finished: every planned scene written and no
    writer holding the file (HDF5's lock: a datagen keeps its shard open while it writes).

    Why: a trainer that runs beside a datagen (``armor-train train --follow``) takes up shards as
    they complete and must never read one half-written (its rows would change under it)."""
    import h5py

    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: no such dataset directory")
    out = []
    for path in sorted(q for q in directory.iterdir() if SHARD_RE.match(q.name)):
        try:
            with h5py.File(path, "r") as f:
                written = int(f.attrs.get("scenes_written", f.attrs.get("written", 0)))
                planned = int(f.attrs.get("planned", written))
        except (BlockingIOError, OSError):  # being written (locked), or not yet a readable HDF5 file
            continue
        if written >= planned:
            out.append(path)
    return out


def _mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser: a well-spread 64-bit hash of each integer (vectorised)."""
    z = np.asarray(x).astype(np.uint64)
    with np.errstate(over="ignore"):
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def split_code(seed, strategy=AVOIDANCE, n_obstacles=1) -> np.ndarray:
    """Split of each sample as 0 train, 1 val, 2 test. ``seed, strategy, n_obstacles: (S,)`` -> (S,).

    The bucket depends on the seed only, so a sample keeps its split however the data are
    sharded or merged. Test holds only collision-avoidance samples with obstacles (paper
    Sec. IV); other samples that hash into the test bucket go to train.
    """
    u = (_mix64(seed) >> np.uint64(11)).astype(np.float64) / float(1 << 53)
    code = np.where(u < SPLIT_FRACTIONS[0], 0, np.where(u < SPLIT_FRACTIONS[0] + SPLIT_FRACTIONS[1], 1, 2))
    eligible = (np.asarray(strategy) == AVOIDANCE) & (np.asarray(n_obstacles) > 0)
    return np.where((code == 2) & ~eligible, 0, code).astype(np.int8)


def split_of(seed: int, strategy: int = AVOIDANCE, n_obstacles: int = 1) -> str:
    """``"train"``, ``"val"`` or ``"test"`` for one sample (see :func:`split_code`)."""
    return SPLITS[int(split_code(np.array([seed]), np.array([strategy]), np.array([n_obstacles]))[0])]


@dataclass(frozen=True)
class ShardSchema:
    """Which datasets a shard holds and their per-sample shapes and dtypes: M ToF sensors with
    ``tof_hw`` zones, optional exo images, the generator-v4 columns.

    Not called a layout: in HDF5 a dataset's *layout* is its storage (contiguous, chunked,
    compact; the writer below chunks), and the policy's ``layout`` option (``act`` or
    ``shared``, ``armor.layout`` in the ONNX metadata) is another thing again.
    """

    chunk: int
    n_tof: int = 40
    tof_hw: tuple[int, int] = (8, 8)
    n_exo: int = 0
    exo_hw: tuple[int, int] | None = None  # (H, W) of the downsampled exo image
    v4: bool = False  # the generator-v4 columns (mode, n_modes, straight_clearance, ...)

    def shapes(self) -> dict[str, tuple[tuple[int, ...], str]]:
        s = {
            "qpos": ((N_ARM_JOINTS,), "f4"),
            "goal": ((N_ARM_JOINTS,), "f4"),
            "actions": ((self.chunk, N_ARM_JOINTS), "f4"),
            "tof_depth": ((self.n_tof, *self.tof_hw), "f4"),
            "tof_valid": ((self.n_tof, *self.tof_hw), "bool"),
            "strategy": ((), "u1"),
            "seed": ((), "i8"),
            "index": ((), "i8"),
            "clearance": ((), "f4"),
        }
        if self.v4:
            s.update({"mode": ((), "u1"), "n_modes": ((), "u1"), "straight_clearance": ((), "f4"),
                      "source": ((), "u1"), "fallback": ((), "bool"), "time_scale": ((), "f4"),
                      "rejected": ((), "u1")})
        if self.n_exo:
            s["exo_depth"] = ((self.n_exo, *self.exo_hw), "f4")
            s["exo_valid"] = ((self.n_exo, *self.exo_hw), "bool")
        return s


class ShardWriter:
    """Appends blocks of samples to one shard file, resumably.

    Open with the shard's attributes; if the file exists with the same identity (attributes
    in :data:`CONSISTENT_ATTRS`, shard and plan), writing resumes after ``written`` samples,
    otherwise it is refused rather than overwritten. Chunked, gzip level 4, shuffled:
    the ToF images (mostly zeros and smooth depths) compress about 3-5x.
    """

    BLOCK = 64  # samples per HDF5 chunk along the sample axis

    def __init__(self, path: str | Path, schema: ShardSchema, attrs: dict, planned: int):
        import h5py

        self.path = Path(path)
        self.schema = schema
        self.planned = int(planned)
        attrs = {**attrs, "planned": self.planned, "joint_names": json.dumps(list(ARM_JOINTS))}
        if schema.n_exo:
            attrs["exo_size"] = [schema.exo_hw[1], schema.exo_hw[0]]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            try:
                self.f = h5py.File(self.path, "r+")
            except BlockingIOError:
                raise InputError(f"{self.path}: is open in another process (another datagen on this shard?)") from None
            except OSError as e:
                raise InputError(
                    f"{self.path}: cannot resume, the file is not readable HDF5 ({e}); delete it") from None
            for k in (*CONSISTENT_ATTRS, "shard", "planned", "first_index"):
                old, new = _attr(self.f, k), attrs.get(k)
                if _norm(old) != _norm(new):
                    self.f.close()
                    raise InputError(
                        f"{self.path}: exists from another run ({k} = {old!r}, this run {new!r}); "
                        "use another --out or delete it"
                    )
            self.written = int(self.f.attrs.get("written", 0))
            self.scenes_written = int(self.f.attrs.get("scenes_written", self.written))
            for name in self.f:
                if self.f[name].shape[0] > self.written:
                    self.f[name].resize(self.written, axis=0)
        else:
            self.f = h5py.File(self.path, "w", track_order=False)
            for k, v in attrs.items():
                self.f.attrs[k] = v
            str_t = h5py.string_dtype("utf-8")
            for name, (shape, dtype) in schema.shapes().items():
                self.f.create_dataset(
                    name, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype,
                    chunks=(min(self.BLOCK, max(1, self.planned)), *shape), compression="gzip",
                    compression_opts=4, shuffle=True, track_times=False,
                )
            self.f.create_dataset("scene", shape=(0,), maxshape=(None,), dtype=str_t,
                                  chunks=(min(self.BLOCK, max(1, self.planned)),), track_times=False)
            self.written = 0
            self.scenes_written = 0
            self.f.attrs["written"] = 0
            self.f.attrs["scenes_written"] = 0
            self.f.flush()

    @property
    def done(self) -> bool:
        return self.scenes_written >= self.planned

    def append(self, block: dict[str, np.ndarray | list]) -> None:
        """Write one block (every dataset in the schema, plus ``scene`` as a list of str).

        ``block["scenes"]`` says how many scenes its rows complete (default: one per row).
        """
        n = len(block["seed"])
        end = self.written + n
        for name, (shape, dtype) in self.schema.shapes().items():
            arr = np.asarray(block[name], dtype=dtype)
            if arr.shape != (n, *shape):
                raise ValueError(f"block {name!r} has shape {arr.shape}, expected {(n, *shape)}")
            ds = self.f[name]
            ds.resize(end, axis=0)
            ds[self.written:end] = arr
        ds = self.f["scene"]
        ds.resize(end, axis=0)
        ds[self.written:end] = list(block["scene"])
        self.f.flush()
        self.written = end
        self.scenes_written += int(block.get("scenes", n))
        self.f.attrs["written"] = end
        self.f.attrs["scenes_written"] = self.scenes_written
        self.f.flush()

    def close(self) -> None:
        if self.f:
            self.f.close()
            self.f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _attr(f, k):
    v = f.attrs.get(k)
    return v.item() if isinstance(v, np.generic) else v


def _norm(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return list(v)
    return v


class DatasetReader:
    """All complete samples of one or more shards (a directory, files, or a mix), read lazily.

    Shards must agree on the attributes in :data:`CONSISTENT_ATTRS` (same robot, sensors,
    rate, chunk, generator and config), which is what makes shards made on many machines
    mergeable: the reader simply concatenates them in global-index order.

    >>> ds = DatasetReader("build/data")
    >>> train = ds.indices("train")
    >>> batch = ds.read(["qpos", "goal", "tof_depth", "actions"], train[:256])
    """

    def __init__(self, *paths: str | Path):
        import h5py

        files: list[Path] = []
        for p in paths:
            p = Path(p)
            if p.is_dir():
                found = sorted(q for q in p.iterdir() if SHARD_RE.match(q.name))
                if not found:
                    raise InputError(f"{p}: no shard-IIIII-of-NNNNN.h5 files in this directory")
                files += found
            elif p.is_file():
                files.append(p)
            else:
                raise InputError(f"{p}: no such dataset file or directory")
        if not files:
            raise InputError("no dataset given")
        self.files = files
        self._h5 = []
        self.counts = []
        ref = None
        for f in files:
            try:
                h = h5py.File(f, "r")
            except BlockingIOError:
                raise InputError(f"{f}: is open for writing by another process (a datagen still running?); "
                                 "wait for it to finish") from None
            except OSError:
                raise InputError(f"{f}: not a readable HDF5 file (not HDF5, or truncated)") from None
            missing = [k for k in REQUIRED if k not in h]
            if missing or "written" not in h.attrs:
                h.close()
                raise InputError(f"{f}: not an ARMOR dataset shard (missing {', '.join(missing) or 'written'})")
            attrs = {k: _norm(_attr(h, k)) for k in CONSISTENT_ATTRS}
            if ref is None:
                ref = attrs
            else:
                for k in CONSISTENT_ATTRS:
                    if attrs[k] != ref[k]:
                        h.close()
                        raise InputError(f"{f}: {k} = {attrs[k]!r} differs from {files[0]} ({ref[k]!r}); not mergeable")
            self._h5.append(h)
            self.counts.append(int(h.attrs["written"]))
        self.attrs = {k: _norm(_attr(self._h5[0], k)) for k in self._h5[0].attrs}
        self.chunk = int(self.attrs["chunk"])
        self.rate_hz = float(self.attrs["rate_hz"])
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)])
        self.has_exo = all("exo_depth" in f for f in self._h5)  # every shard (an --add-exo pass may be under way)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def column(self, name: str) -> np.ndarray:
        """One dataset of every complete sample, concatenated: ``(N, ...)``."""
        if name == "scene":
            return np.array([s.decode() if isinstance(s, bytes) else s
                             for h, n in zip(self._h5, self.counts) for s in h["scene"][:n]], dtype=object)
        return np.concatenate([h[name][:n] for h, n in zip(self._h5, self.counts)])

    def n_obstacles(self) -> np.ndarray:
        return np.array([len(json.loads(s)["obstacles"]) for s in self.column("scene")])

    def indices(self, split: str, one_per_scene: bool = False) -> np.ndarray:
        """Sample positions (0..len-1) in ``split`` ("train", "val", "test").

        ``one_per_scene``: only the first row (``mode`` 0) of each scene, e.g. for evaluation,
        where the further expert rows of a multimodal scene (generator v4) repeat its start,
        goal and obstacles.
        """
        if split not in SPLITS:
            raise InputError(f"unknown split {split!r} (use one of {', '.join(SPLITS)})")
        code = split_code(self.column("seed"), self.column("strategy"), self.n_obstacles())
        keep = code == SPLITS.index(split)
        if one_per_scene and "mode" in self._h5[0]:
            keep &= self.column("mode") == 0
        return np.flatnonzero(keep)

    def read(self, names, positions) -> dict[str, np.ndarray]:
        """Rows ``positions: (B,)`` of each dataset in ``names`` (sorted reads per shard)."""
        positions = np.asarray(positions, dtype=np.int64)
        if positions.size and (positions.min() < 0 or positions.max() >= len(self)):
            raise IndexError(f"positions outside 0..{len(self) - 1}")
        order = np.argsort(positions, kind="stable")
        sp = positions[order]
        shard = np.searchsorted(self.offsets, sp, side="right") - 1
        out = {}
        for name in names:
            parts = []
            for s in np.unique(shard):
                local = sp[shard == s] - self.offsets[s]
                u, inv = np.unique(local, return_inverse=True)
                rows = self._h5[s][name][u]
                parts.append(rows[inv])
            arr = np.concatenate(parts) if parts else np.empty((0,))
            res = np.empty_like(arr)
            res[order] = arr
            if name == "scene":
                res = np.array([x.decode() if isinstance(x, bytes) else x for x in res], dtype=object)
            out[name] = res
        return out

    def close(self) -> None:
        for h in self._h5:
            h.close()
        self._h5 = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
