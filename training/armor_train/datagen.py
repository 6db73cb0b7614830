"""Expert data generation: samples from seeds, in parallel, into resumable, mergeable shards.

A run is ``(run_seed, count, config)``. Sample ``i`` of the run has its own seed
``sample_seed(run_seed, i)``; everything about the sample (strategy, motion, scene, expert,
sensor noise) is drawn from ``np.random.default_rng(sample_seed)`` alone, so

- the same run seed gives the same bytes, whatever the number of workers or shards;
- a stored sample is rebuilt from its ``seed`` column and the file's ``config`` attribute
  (:func:`rebuild`), which is how evaluation re-creates a test scene;
- shards ``i/n`` cover disjoint, contiguous index ranges and can be made on different
  machines (e.g. an array job with ``--shard $TASK/$N``) and read together by
  :class:`armor_train.dataset.DatasetReader`.

Workers each build one :class:`Simulator`; the parent writes blocks in index order, so an
interrupted shard resumes where its ``written`` attribute says.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import select
import signal
import threading
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from armor_runtime.core.errors import InputError, Terminated, require_free
from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import EXO_CONSTELLATION, load_constellation
from armor_runtime.sensors.fingerprint import content_hash

from .dataset import ShardSchema, ShardWriter, shard_name
from .motions import CONTROL_RATE_HZ
from .sim.d435 import POLICY_SIZE
from .sim.experts import Expert, ExpertConfig, densify, swept_gaps
from .sim.simulator import Simulator
from .strategies import AVOIDANCE, STRATEGIES

GENERATOR_VERSION = "5"
MAX_TRIES = 20  # per sample: fresh motion windows until the strategy's scene fits


@dataclass(frozen=True)
class DatagenConfig:
    """Everything besides the seed that decides a sample's content (stored in the file)."""

    mix: tuple[float, float, float] = (0.6, 0.2, 0.2)  # avoidance, e-stop, free motion
    exo: bool = False  # also render the four-D435 rig (policy-size images)
    amass: tuple[str, ...] = ()  # AMASS .npz files or folders; empty: built-in generator only
    amass_share: float = 0.0  # share of samples whose motion comes from AMASS
    motion_seconds: float = 4.0  # length of each generated motion (a window is cut from it)
    expert: ExpertConfig = field(default_factory=ExpertConfig)

    def __post_init__(self):
        if len(self.mix) != 3 or min(self.mix) < 0 or sum(self.mix) <= 0:
            raise InputError(f"mix must be three non-negative shares (avoidance, estop, free), got {self.mix}")
        if not 0 <= self.amass_share <= 1 or (self.amass_share > 0 and not self.amass):
            raise InputError("amass_share must be in [0, 1] and needs --amass files")

    def to_json(self) -> str:
        d = asdict(self)
        defaults = {f.name: f.default for f in fields(ExpertConfig)}
        for k in ExpertConfig.LATER_FIELDS:  # written only when set (v5 files unchanged)
            if d["expert"][k] == defaults[k]:
                del d["expert"][k]
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> DatagenConfig:
        d = json.loads(text)
        d["expert"] = ExpertConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["expert"].items()})
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def sample_seed(run_seed: int, index) -> np.ndarray:
    """Per-sample 63-bit seeds: ``index (...)`` -> ``(...) int64``. Independent streams by index."""
    index = np.atleast_1d(np.asarray(index, dtype=np.uint64))
    out = np.empty(index.shape, np.int64)
    for k, i in enumerate(index.ravel()):
        st = np.random.SeedSequence([int(run_seed), int(i)]).generate_state(2, np.uint64)
        out.flat[k] = int(st[0] >> np.uint64(1))
    return out


class SampleFactory:
    """Everything one worker needs to turn a seed into a sample."""

    def __init__(self, config: DatagenConfig, robot: RobotModel | None = None, quiet: bool = False):
        from .motions.generator import MotionGenerator

        self.config = config
        self.sim = Simulator(robot, exo=bool(config.exo))
        self.expert = Expert(self.sim, config.expert)
        self.generator = MotionGenerator(self.sim.robot, self.sim.self_collisions)
        self.amass = None
        if config.amass_share > 0:
            from .motions.amass import AmassLibrary

            self.amass = AmassLibrary.load(config.amass, self.sim.robot, collides=self.sim.self_collisions,
                                           window=config.expert.chunk + 1, quiet=quiet)
        self.mix = np.asarray(config.mix, float) / sum(config.mix)

    def _window(self, rng: np.random.Generator) -> tuple[np.ndarray | None, int, float]:
        """A motion window ``(chunk+1, 14)`` (None if it self-collides), its source and time scale.

        Source 0 is the built-in generator, 1 AMASS. Windows faster than the URDF velocity
        limits are played slower (time scale > 1), never clipped; a window that touches the
        robot itself anywhere, start and goal included, is rejected (the caller counts it).
        """
        n = self.config.expert.chunk + 1
        if self.amass is not None and rng.random() < self.config.amass_share:
            w, scale = self.amass.window(rng, n, self.config.expert.speed_limit * self.sim.robot.velocity_limit)
            source = 1
        else:
            motion = self.generator.generate(rng, max(self.config.motion_seconds, n / CONTROL_RATE_HZ))
            scale = self.generator.last_time_scale
            start = int(rng.integers(0, len(motion) - n + 1))
            w, source = motion[start:start + n], 0
        if self.sim.self_collisions(densify(w, 2)).any():
            return None, source, scale
        return w, source, scale

    def _fast(self, ex) -> bool:
        """Whether every expert chunk of ``ex`` (from its start pose) is within the velocity limits."""
        lim = self.config.expert.speed_limit * self.sim.robot.velocity_limit
        for a in (ex.actions, *ex.alternatives):
            v = np.abs(np.diff(np.concatenate([ex.qpos[None], a]), axis=0)) * CONTROL_RATE_HZ
            if np.any(v > lim + 1e-9):
                return False
        return True

    def samples(self, seed: int) -> list[dict]:
        """The dataset rows of one seed: one per expert path of its scene (see the module docstring).

        All rows of a seed share the observation (start pose, goal, scene, sensor images)
        and differ in the expert chunk: ``mode`` numbers them, ``n_modes`` counts them.
        """
        rng = np.random.default_rng(int(seed))
        strategy = int(rng.choice(3, p=self.mix))
        rejected, fallback, ex = 0, False, None
        for _ in range(MAX_TRIES):
            w, source, scale = self._window(rng)
            if w is not None:
                ex = self.expert.make(strategy, w, rng)
                if ex is not None and self._fast(ex):
                    break
            ex = None
            rejected += 1
        if ex is None:  # the strategy never fitted (rare): free motion on a clear window, recorded as a fallback
            fallback = True
            for _ in range(MAX_TRIES):
                w, source, scale = self._window(rng)
                if w is not None:
                    break
            if w is None:
                w = np.repeat(self.generator.rest_pose()[None], self.config.expert.chunk + 1, 0)
                source, scale = 0, 1.0
            ex = self.expert.make(2, w, rng)
        sim = self.sim
        scene = ex.scene.canonical()  # sense the scene exactly as stored, so rebuilds match bit for bit
        if sim.scene != scene:  # the expert usually leaves exactly this scene built
            sim.set_scene(scene)
        straight = ex.straight_clearance
        if len(scene) and ex.strategy != AVOIDANCE:  # avoidance measured it already
            s = np.linspace(0.0, 1.0, self.config.expert.chunk + 1)[:, None]
            straight = float(swept_gaps(sim.robot, scene.obstacles, ex.qpos + s * (ex.goal - ex.qpos),
                                        self.config.expert.substeps).min())
        sim.set_joints(ex.qpos.astype(np.float32).astype(float))  # the stored pose: add_exo renders from it too
        noise = np.random.default_rng([int(seed), 1])
        depth, valid = sim.tof_depth(noise)
        hw = (sim.constellation.uniform_optics.height, sim.constellation.uniform_optics.width)
        common = {
            "qpos": ex.qpos, "goal": ex.goal,
            "tof_depth": depth.reshape(-1, *hw), "tof_valid": valid.reshape(-1, *hw),
            "strategy": ex.strategy, "seed": int(seed), "scene": scene.to_json(),
            "straight_clearance": straight, "n_modes": 1 + len(ex.alternatives),
            "source": source, "fallback": fallback, "time_scale": scale, "rejected": min(rejected, 255),
        }
        if self.config.exo:
            common["exo_depth"], common["exo_valid"] = exo_images(sim, seed)
        actions = (ex.actions, *ex.alternatives)
        clear = (ex.clearance, *ex.alt_clearance)
        return [{**common, "actions": a, "clearance": c, "mode": k} for k, (a, c) in enumerate(zip(actions, clear))]

    def sample(self, seed: int) -> dict:
        """The first row (mode 0) of :meth:`samples`: one observation and its primary expert."""
        return self.samples(seed)[0]


def exo_images(sim: Simulator, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The four D435 policy images of a sample at the simulator's current scene and joints. Their
    noise has its own stream (``[seed, 2]``), so the images are the same bytes whether rendered
    with the sample (``--exo``) or later by :func:`add_exo` (generator v5)."""
    return sim.exo_depth(np.random.default_rng([int(seed), 2]))


def rebuild(seed: int, config: DatagenConfig, factory: SampleFactory | None = None, mode: int = 0) -> dict:
    """Regenerate a stored sample (row ``mode`` of its seed) from its seed and its file's config (bit-identical)."""
    return (factory or SampleFactory(config)).samples(seed)[mode]


_FACTORY: SampleFactory | None = None


def _init_worker(config_json: str, pool: bool = False, parent: int | None = None) -> None:
    global _FACTORY
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if pool:  # Ctrl-C and SIGTERM reach the parent, which stops the pool: no tracebacks from workers
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if hasattr(signal, "SIGPIPE"):  # a result sent to a parent that has gone: end quietly, like a Unix tool
            signal.signal(signal.SIGPIPE, signal.SIG_DFL)
        if parent is not None:
            threading.Thread(target=_exit_with, args=(parent,), name="exit-with-parent", daemon=True).start()
    _FACTORY = SampleFactory(DatagenConfig.from_json(config_json), quiet=pool)  # the parent reports AMASS clips


def _exit_with(pid: int) -> None:
    """End an idle pool worker once the parent process is gone (SIGKILL included): it would wait for
    a task forever, since under forkserver its parent is the fork server, which waits for it."""
    try:
        fd = os.pidfd_open(pid)  # Linux 5.3+: readable once the process has exited
    except ProcessLookupError:
        os._exit(0)
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        select.select([fd], [], [])
    else:  # pragma: no cover - other systems: poll
        while True:
            time.sleep(1.0)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
    os._exit(0)


# HDF5 (through h5py) cannot fail cleanly when a write hits a full disk: its reference counts go
# wrong and the process segfaults. So the run stops, the shard consistent at its last flushed
# block and resumable, before a block could not fit: a margin for HDF5's metadata, plus twice the
# block's uncompressed size.
DISK_MARGIN = 1 << 20


def _disk_need(block: dict) -> int:
    return DISK_MARGIN + 2 * sum(np.asarray(v).nbytes for k, v in block.items() if k != "scenes")


def _make_block(args) -> dict:
    indices, seeds = args
    per_seed = [_FACTORY.samples(s) for s in seeds]
    rows = [r for rs in per_seed for r in rs]
    block = {k: [r[k] for r in rows] for k in rows[0]}
    block["index"] = [i for i, rs in zip(indices, per_seed) for _ in rs]
    block["scenes"] = len(seeds)
    return block


def shard_range(count: int, shard: int, n_shards: int) -> tuple[int, int]:
    """Contiguous index range ``[start, stop)`` of shard ``shard`` of ``n_shards``."""
    return count * shard // n_shards, count * (shard + 1) // n_shards


def schema_for(config: DatagenConfig, sim_constellation_len: int = 40) -> ShardSchema:
    return ShardSchema(chunk=config.expert.chunk, n_tof=sim_constellation_len, tof_hw=(8, 8), v4=True,
                       n_exo=4 if config.exo else 0, exo_hw=(POLICY_SIZE[1], POLICY_SIZE[0]) if config.exo else None)


def run(out: str | Path, count: int, run_seed: int, config: DatagenConfig, shard: tuple[int, int] = (0, 1),
        workers: int | None = None, block: int = 16, progress: bool = True) -> Path:
    """Generate (or resume) one shard of a run. Returns the shard's path."""
    from tqdm import tqdm

    i, n = shard
    if not (0 <= i < n):
        raise InputError(f"--shard {i}/{n}: need 0 <= i < n")
    if count < 1:
        raise InputError(f"--count must be positive, got {count}")
    start, stop = shard_range(count, i, n)
    robot = RobotModel.load()
    tof = load_constellation(robot=robot)
    exo = load_constellation(EXO_CONSTELLATION, robot)
    attrs = {
        "hash": content_hash(robot, tof), "exo_hash": content_hash(robot, exo),
        "rate_hz": CONTROL_RATE_HZ, "chunk": config.expert.chunk, "generator_version": GENERATOR_VERSION,
        "config": config.to_json(), "run_seed": int(run_seed), "shard": f"{i}/{n}", "first_index": start,
        "strategies": json.dumps(list(STRATEGIES)), "count": int(count),
    }
    path = Path(out) / shard_name(i, n)
    require_free(path, DISK_MARGIN)
    # the CLI's own handler (armor_runtime.cli) is kept: it also survives signals landing in finalizers
    own = _main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    previous = signal.signal(signal.SIGTERM, _terminate) if own else None
    try:
        writer = ShardWriter(path, schema_for(config, len(tof)), attrs, stop - start)
    except BaseException:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        raise
    try:
        todo = np.arange(start + writer.scenes_written, stop)
        seeds = sample_seed(run_seed, todo) if todo.size else np.empty(0, np.int64)
        jobs = [(todo[k:k + block], seeds[k:k + block]) for k in range(0, len(todo), block)]
        workers = max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))
        if workers > 1 and config.amass_share > 0:  # name left-out clips once, and fail early if none is usable
            from .motions.amass import AmassLibrary

            AmassLibrary.load(config.amass, robot, collides=Simulator(robot, exo=False).self_collisions,
                              window=config.expert.chunk + 1)
        bar = tqdm(total=stop - start, initial=writer.scenes_written, unit="scene", disable=None if progress else True,
                   desc=f"datagen shard {i}/{n}", smoothing=0.05)
        with bar:
            if workers == 1:
                _init_worker(config.to_json())
                results = map(_make_block, jobs)
                for b in results:
                    require_free(path, _disk_need(b))
                    writer.append(b)
                    bar.update(b["scenes"])
            else:
                ctx = mp.get_context("spawn" if os.name == "nt" else "forkserver")
                init = (config.to_json(), True, os.getpid())
                with _start_pool(ctx, workers, init) as pool:
                    for b in pool.imap(_make_block, jobs):
                        require_free(path, _disk_need(b))
                        writer.append(b)
                        bar.update(b["scenes"])
        if writer.done:
            writer.f.attrs["complete"] = True
    finally:
        writer.close()  # complete blocks are on disk; the same command resumes after them
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return path


def _exo_block(args) -> tuple[int, np.ndarray, np.ndarray]:
    """Render the D435 images of one block of rows: ``(start, qpos (B, 14), seeds (B,), scenes)``."""
    start, qpos, seeds, scenes = args
    from .sim.scene import Scene

    sim = _FACTORY.sim
    depth, valid = [], []
    for q, seed, sc in zip(qpos, seeds, scenes):
        scene = Scene.from_json(sc)
        if sim.scene != scene:
            sim.set_scene(scene)
        sim.set_joints(np.asarray(q, float))
        d, v = exo_images(sim, int(seed))
        depth.append(d)
        valid.append(v)
    return start, np.stack(depth), np.stack(valid)


EXO_PARTIAL = ("exo_depth.partial", "exo_valid.partial")


def add_exo(data: str | Path, workers: int | None = None, block: int = 16, progress: bool = True) -> list[Path]:
    """Render the four-D435 images for every row of an existing dataset (``datagen --add-exo``).

    Ego training never waits for the exocentric rendering (about 4x the ToF's cost per sample):
    the ToF dataset is made first, this pass adds ``exo_depth``/``exo_valid`` afterwards. Rows of
    one seed share their observation (the start pose), so each image is the one ``--exo`` would
    have stored inline (:func:`exo_images`). Resumable: the images grow under ``*.partial`` names
    with an ``exo_written`` attribute and take their final names when a shard is done; an
    interrupted pass continues where it stopped."""
    import h5py
    from tqdm import tqdm

    from .dataset import SHARD_RE

    root = Path(data)
    shards = sorted(root.glob("shard-*-of-*.h5")) if root.is_dir() else [root]
    shards = [p for p in shards if SHARD_RE.match(p.name)]
    if not shards:
        raise InputError(f"{root}: no dataset shards (shard-IIIII-of-NNNNN.h5) here")
    own = _main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    previous = signal.signal(signal.SIGTERM, _terminate) if own else None
    pool = None
    try:
        for path in shards:
            try:
                f = h5py.File(path, "r+")
            except (OSError, BlockingIOError) as e:
                raise InputError(f"{path}: cannot open for writing ({e})") from None
            with f:
                if "exo_depth" in f:
                    continue  # rendered already
                if not f.attrs.get("complete", False):
                    raise InputError(f"{path}: the shard is not complete; finish its datagen run first")
                n = int(f.attrs["written"])
                config = DatagenConfig.from_json(f.attrs["config"])
                if pool is None:
                    pool = _exo_pool(config, workers)
                w, h = POLICY_SIZE
                if EXO_PARTIAL[0] not in f:
                    for name, dtype in zip(EXO_PARTIAL, ("f4", "bool")):
                        f.create_dataset(name, shape=(n, 4, h, w), dtype=dtype, chunks=(min(64, max(1, n)), 4, h, w),
                                         compression="gzip", compression_opts=4, shuffle=True, track_times=False)
                    f.attrs["exo_written"] = 0
                done = int(f.attrs["exo_written"])
                qpos, seeds, scenes = f["qpos"][done:], f["seed"][done:], f["scene"][done:]
                jobs = [(done + k, qpos[k:k + block], seeds[k:k + block],
                         [s.decode() if isinstance(s, bytes) else s for s in scenes[k:k + block]])
                        for k in range(0, n - done, block)]
                bar = tqdm(total=n, initial=done, unit="row", disable=None if progress else True,
                           desc=f"add-exo {path.name}", smoothing=0.05)
                with bar:
                    for start, depth, valid in pool(jobs):
                        f[EXO_PARTIAL[0]][start:start + len(depth)] = depth
                        f[EXO_PARTIAL[1]][start:start + len(depth)] = valid
                        f.attrs["exo_written"] = start + len(depth)
                        f.flush()
                        bar.update(len(depth))
                f.move(EXO_PARTIAL[0], "exo_depth")
                f.move(EXO_PARTIAL[1], "exo_valid")
                f.attrs["exo_size"] = [w, h]
                del f.attrs["exo_written"]
    finally:
        if pool is not None:
            pool.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return shards


class _exo_pool:
    """Renders blocks in order: in this process (one worker) or a process pool (datagen's set-up)."""

    def __init__(self, config: DatagenConfig, workers: int | None):
        from dataclasses import replace

        cfg = replace(config, exo=True, amass_share=0.0, amass=()).to_json()
        self.workers = max(1, workers or os.cpu_count() or 1)
        self._pool = None
        if self.workers == 1:
            _init_worker(cfg)
        else:
            ctx = mp.get_context("spawn" if os.name == "nt" else "forkserver")
            self._pool = _start_pool(ctx, self.workers, (cfg, True, os.getpid()))

    def __call__(self, jobs):
        return map(_exo_block, jobs) if self._pool is None else self._pool.imap(_exo_block, jobs)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()


def _start_pool(ctx, workers: int, initargs: tuple):
    """A worker pool whose workers never see Ctrl-C, not even while they start, and a Ctrl-C during
    its start that is not lost.

    A worker interrupted while importing numpy printed a fork-server traceback, so the workers must
    start deaf to SIGINT (the parent stops the pool itself). A thread's signal mask survives ``fork``
    and ``exec``: the fork server is started while this thread blocks SIGINT, so it, and each worker
    it forks, starts with SIGINT blocked (``_init_worker`` then ignores it). The resource tracker is
    started first, because its own start unblocks SIGINT in the calling thread. The parent never
    ignores SIGINT: while the pool comes up (the workers' start, seconds on a busy machine) it only
    notes a Ctrl-C, not interrupting its hand-shake with the fork server, then stops the new pool
    and raises it. Ignoring SIGINT then, as before, dropped such a Ctrl-C, and the run went on to
    its end. Under ``spawn`` (Windows), where each worker is its own ``exec`` and there are no
    signal masks, the parent ignores SIGINT for the whole start."""
    if not _main_thread():
        return ctx.Pool(workers, initializer=_init_worker, initargs=initargs)
    if ctx.get_start_method() == "spawn" or not hasattr(signal, "pthread_sigmask"):
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            return ctx.Pool(workers, initializer=_init_worker, initargs=initargs)
        finally:
            signal.signal(signal.SIGINT, old)
    held: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        if ctx.get_start_method() == "forkserver":
            from multiprocessing import forkserver, resource_tracker

            resource_tracker.ensure_running()
            mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                forkserver.ensure_running()  # forked from this thread: it and its forks start with SIGINT blocked
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a Ctrl-C held back meanwhile is noted now
        pool = ctx.Pool(workers, initializer=_init_worker, initargs=initargs)
    finally:
        signal.signal(signal.SIGINT, old)
    if held:  # the user's Ctrl-C, held back while the pool started
        pool.terminate()
        pool.join()
        raise KeyboardInterrupt
    return pool


def _terminate(signum, frame):
    """SIGTERM (a scheduler's stop, ``kill``) ends a run like Ctrl-C: the shard is closed, exit 143
    (``Terminated`` is a ``KeyboardInterrupt``; the CLI tells the two apart only by exit code)."""
    raise Terminated


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
