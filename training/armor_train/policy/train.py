"""Training loop: L1 + beta * KL with AdamW, periodic validation with the perception and
latent measurements, best/last checkpoints, resume, clean stops.

One code path for a 2-core CPU, one GPU (bfloat16 autocast) and several GPUs under
``torchrun`` (DistributedDataParallel; rank 0 validates, logs and saves). The dataset is held
in memory and batched by indexing (no DataLoader: collating dicts of small tensors costs more
than the small model's step on a CPU). Each epoch's order is a permutation drawn from
``(seed, epoch)``, so a run resumed from ``last.pt`` mid-epoch continues with exactly the
batches it had not seen.

Checkpoints hold everything export needs (config, weights with the normalisation and
kinematics buffers, statistics, data summary, hash) and the optimiser and RNG state for
resume. They are written atomically (temporary file + rename; the temporary file is removed
if the write is interrupted). SIGTERM stops at the next step with ``last.pt`` saved
(:class:`Stopped`); Ctrl-C does the same and then raises KeyboardInterrupt (exit 130).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import random
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from armor_runtime.core.errors import InputError
from armor_runtime.robot.model import DEFAULT_SPHERES, DEFAULT_URDF, RobotModel
from armor_runtime.sensors.constellation import DEFAULT_CONSTELLATION, EXO_CONSTELLATION, load_constellation
from armor_runtime.sensors.fingerprint import content_hash

from .. import __version__
from ..dataset import complete_shards
from .configuration_act import ACTConfig, exo_variant, preset
from .data import PolicyDataset, compute_stats, data_summary
from .measure import RUNTIME_LATENT_SCALE, measure
from .modeling_act import ACTObjective, ACTPolicy, count_parameters, kl_weight_at, load_pretrained_backbone

CHECKPOINT_FORMAT = "armor-policy-checkpoint/2"
#: Formats export and measure still read (weights and config are the same; /1 cannot resume).
READABLE_FORMATS = ("armor-policy-checkpoint/1", CHECKPOINT_FORMAT)
LOG_FIELDS = ("epoch", "step", "seconds", "samples_per_s", "lr", "kl_beta", "train_loss", "train_l1", "train_kl",
              "train_l1_zero", "train_collision", "train_points", "val_loss", "val_l1", "val_kl", "val_l1_prior",
              "val_l1_blind", "blind_gap", "blind_shift_cm", "diversity_cm", "diversity_multimodal_cm", "best_of_n_l1",
              "val_collide", "val_admitted", "val_progress", "val_admitted_progressing", "straight_collide",
              "straight_admitted", "blind_admitted", "val_points_cm", "blind_gap_points", "val_clear_progressing",
              "blind_clear_progressing", "looking_gap")
TERMS = ("loss", "l1", "kl", "l1_zero", "collision", "points")  # the objective's terms averaged per logging window


class Stopped(Exception):
    """Training stopped by SIGTERM; ``last.pt`` holds the state to resume from."""


@dataclass(frozen=True)
class TrainOptions:
    """One training run. ``max_minutes`` / ``max_steps`` stop early (checkpoint and log kept).
    ``val_every`` validates every that many steps (and at the end) instead of at each epoch's
    end; ``val_samples`` caps the validation rows (the first of the split; None: all) and
    ``measure_obs`` the observations the diversity measure uses."""

    data: str
    out: str
    config: str = "small"
    overrides: dict = field(default_factory=dict)
    sensor: str = "tof"
    epochs: int = 20
    max_steps: int | None = None
    max_minutes: float | None = None
    val_every: int | None = None
    measure_obs: int = 32
    train_samples: int | None = None
    val_samples: int | None = 512
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    resume: bool = False
    #: warm start: the weights and normalisation of this training checkpoint (a shipped one, or
    #: another run's), trained on on this run's data; its history continues in the new checkpoints
    init: str | None = None
    #: validation avoidance rows the v2 gate figures use (0: none)
    gate_rows: int = 128
    #: ``data`` is being written by a datagen: train on its finished shards and take up each new
    #: one as it completes, at epoch ends (dataset.complete_shards); validation, the normalisation
    #: and the train split's first shards stay those of the start
    follow: bool = False
    pretrained_backbone: str | None = None
    constellation: str | None = None
    progress: bool = True


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"--device {name}: no CUDA device is available")
    return torch.device(name)


def _to(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def save_checkpoint(path: Path, **state) -> None:
    """Write atomically: a crash or Ctrl-C mid-write leaves the old file and no temporary."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        torch.save({"format": CHECKPOINT_FORMAT, **state}, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


SHIPPED_KEYS = ("config", "stats", "data", "hash", "rate_hz", "joint_names", "sensor", "version", "parameters",
                "seed", "options", "step", "seconds", "history", "last")


def ship_checkpoint(path: str | Path, out: str | Path) -> int:
    """The checkpoint a model ships with (issue #28): the learned weights in fp16, the normalisation and
    kinematics buffers as they are (a warm start loads them over the robot's own, so fp16 would round
    the forward kinematics the path clearance bends by), config, statistics, data summary and history;
    no optimiser or RNG state, so it is a few MB. ``--init`` warm-starts from it on any machine.
    Returns its size in bytes."""
    policy, ck = load_checkpoint(path)
    learned = {name for name, _ in policy.named_parameters()}
    slim = {k: ck[k] for k in SHIPPED_KEYS if k in ck}
    slim["model"] = {k: (v.half() if k in learned and v.is_floating_point() else v) for k, v in ck["model"].items()}
    slim["weights"] = "fp16"
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(out, **slim)
    except OSError as e:
        raise InputError(f"{out}: cannot write ({e.strerror})") from None
    return out.stat().st_size


def load_checkpoint(path: str | Path) -> tuple[ACTPolicy, dict]:
    """The policy (eval mode, statistics loaded) and the raw checkpoint dict."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such checkpoint")
    try:
        ck = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many types for a corrupt file
        raise InputError(f"{p}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ck, dict) or ck.get("format") not in READABLE_FORMATS:
        fmt = ck.get("format") if isinstance(ck, dict) else None
        raise InputError(f"{p}: not an ARMOR policy checkpoint (format {fmt!r}, expected {CHECKPOINT_FORMAT!r})")
    policy = ACTPolicy(ACTConfig.from_dict(ck["config"], where=str(p)))
    policy.load_state_dict(ck["model"])
    return policy.eval(), ck


def batches(ds: PolicyDataset, indices: torch.Tensor, size: int):
    """Batches of ``ds`` by index (each a dict of stacked tensors)."""
    for s in range(0, len(indices), size):
        yield ds[indices[s:s + size]]


@torch.no_grad()
def evaluate(policy: ACTPolicy, ds: PolicyDataset, device: torch.device, beta: float,
             batch_size: int = 128, robot=None) -> dict[str, float]:
    """Validation: loss (at weight ``beta``) with the posterior z (the imitation and KL terms training
    minimises; with ``robot``, point matching's too; the clearance term needs the rows' obstacles and
    is left out) and L1 with z = 0 (what the deployed policy does for N = 1)."""
    was_training = policy.training
    policy.eval()
    objective = ACTObjective(policy, robot).to(device)
    sums = {"loss": 0.0, "l1": 0.0, "kl": 0.0, "l1_prior": 0.0}
    n = 0
    for batch in batches(ds, torch.arange(len(ds)), batch_size):
        b = _to(batch, device)
        out = objective(b["qpos"], b["goal"], b["depth"], b["valid"], b["actions"], beta=beta)
        z = torch.zeros(b["qpos"].shape[0], policy.cfg.latent_dim, device=device)
        pred = policy.predict_normalised(b["qpos"], b["goal"], b["depth"], b["valid"], z)
        prior = (pred - policy.normalise_actions(b["actions"], b["qpos"])).abs().mean()
        m = b["qpos"].shape[0]
        for k in ("loss", "l1", "kl"):
            sums[k] += float(out[k]) * m
        sums["l1_prior"] += float(prior) * m
        n += m
    policy.train(was_training)
    return {k: v / max(n, 1) for k, v in sums.items()}


def build_config(opts: TrainOptions, image_shape: tuple[int, int, int], chunk: int) -> ACTConfig:
    cfg = preset(opts.config, **opts.overrides)
    m, h, w = image_shape
    if (m, h, w) != (cfg.n_sensors, *cfg.image_hw):
        cfg = exo_variant(cfg, m, (h, w)) if opts.sensor == "exo" else cfg.replace(n_sensors=m, image_hw=(h, w))
    if chunk != cfg.chunk:
        cfg = cfg.replace(chunk=chunk)
    return cfg


def robot_and_constellation(opts: TrainOptions, data_hash: str):
    """The robot and constellation the data were made for (their hash must match the data's):
    the network's forward kinematics and the measurements use them."""
    robot = RobotModel.load(DEFAULT_URDF, DEFAULT_SPHERES)
    path = opts.constellation or (EXO_CONSTELLATION if opts.sensor == "exo" else DEFAULT_CONSTELLATION)
    constellation = load_constellation(path, robot)
    return robot, constellation, content_hash(robot, constellation) == data_hash


class _StopFlag:
    """SIGTERM -> stop at the next step (installed only in the main thread)."""

    def __init__(self):
        self.set = False
        self._old = None

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGTERM, self._handle)
        return self

    def _handle(self, signum, frame):
        self.set = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)
        return False


def plot_log(log_path: Path, png: Path) -> None:
    """Learning curves from ``log.csv``: losses, KL, blind gap and diversity over steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(log_path.open()))
    if not rows:
        return

    def col(k):
        return np.array([float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows])

    step = col("step")
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    for k, lab in (("train_l1", "train L1"), ("val_l1", "val L1 (posterior z)"), ("val_l1_prior", "val L1 (z = 0)"),
                   ("val_l1_blind", "val L1 (z = 0, blind)")):
        ax[0, 0].plot(step, col(k), marker=".", label=lab)
    ax[0, 0].set_ylabel("L1 (normalised)")
    ax[0, 0].legend()
    ax[0, 1].plot(step, col("train_kl"), marker=".", label="train KL")
    ax[0, 1].plot(step, col("val_kl"), marker=".", label="val KL")
    ax[0, 1].set_ylabel("KL (nats)")
    ax[0, 1].set_yscale("symlog", linthresh=1e-2)
    ax[0, 1].legend()
    ax[1, 0].plot(step, 100 * col("blind_gap"), marker=".")
    ax[1, 0].set_ylabel("blind gap (% more L1 when blind)")
    ax[1, 1].plot(step, col("diversity_cm"), marker=".", label="candidate spread")
    ax[1, 1].plot(step, col("diversity_multimodal_cm"), marker=".", label="spread, multimodal scenes")
    ax[1, 1].plot(step, col("blind_shift_cm"), marker=".", label="blind shift")
    ax[1, 1].set_ylabel("final hand position (cm, median)")
    ax[1, 1].legend()
    for a in ax.flat:
        a.set_xlabel("step")
        a.grid(alpha=0.3)
    fig.tight_layout()
    tmp = png.with_name(png.name + ".tmp.png")
    try:
        fig.savefig(tmp, dpi=90)
        os.replace(tmp, png)
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)


def _write_row(log_path: Path, row: dict) -> None:
    """Append ``row``; a log begun by an older version keeps its own columns (a resumed run must not
    shift them), so a field it lacks is left out of it."""
    fields = LOG_FIELDS
    if log_path.exists():
        with log_path.open(newline="") as f:
            fields = tuple(next(csv.reader(f), ())) or LOG_FIELDS
    new_file = not log_path.exists() or log_path.stat().st_size == 0
    with log_path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new_file:
            w.writeheader()
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items() if k in fields})


def run_record(opts: TrainOptions, steps: int, rows_seen: int, seconds: float, data: dict, last: dict) -> dict:
    """One run of a model's training history (the model card accumulates them): what it saw and cost."""
    import platform

    threads = torch.get_num_threads()
    return {"data": opts.data, "rows": data.get("samples", {}), "generator_version": data.get("generator_version"),
            "init": opts.init, "resumed": opts.resume, "steps": int(steps), "rows_seen": int(rows_seen),
            "seconds": round(float(seconds), 1), "threads": threads,
            "cpu_minutes": round(float(seconds) * threads / 60, 1),
            "machine": platform.processor() or platform.machine(), "last": last}


def gate_figures(policy: ACTPolicy, val_ds: PolicyDataset, robot, opts: TrainOptions, ctx: dict) -> dict:
    """The v2 gate figures (policy/gates.py) as log columns; ``ctx`` keeps the simulator and admitter."""
    from .gates import gate_measures

    if "sim" not in ctx:
        from ..admission import Admitter, rig_constellation
        from ..sim.simulator import Simulator

        ctx["sim"] = Simulator(exo=False)
        ctx["admitter"] = Admitter(robot, rig_constellation(robot, opts.sensor, tuple(val_ds.depth.shape[-2:])))
    g = gate_measures(policy, val_ds, robot, opts.sensor, opts.gate_rows, ctx["sim"], ctx["admitter"])
    if not g.get("rows"):
        return {}
    p, s, bl = g["policy"], g["straight"], g["blind"]
    return {"val_collide": p["collide"], "val_admitted": p["admitted"], "val_progress": p["progress"],
            "val_admitted_progressing": p["admitted_progressing"], "straight_collide": s["collide"],
            "straight_admitted": s["admitted"], "blind_admitted": bl["admitted"],
            "val_clear_progressing": p["clear_progressing"], "blind_clear_progressing": bl["clear_progressing"],
            "looking_gap": g["looking_gap"]}


def train(opts: TrainOptions) -> dict:
    """Run (or resume) one training; returns the final log row plus paths."""
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    rank, world = 0, 1
    device = _device(opts.device)
    if distributed:
        backend = "nccl" if device.type == "cuda" else "gloo"
        torch.distributed.init_process_group(backend)
        rank, world = torch.distributed.get_rank(), torch.distributed.get_world_size()
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
            torch.cuda.set_device(device)
    _seed_all(opts.seed + rank)
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    last_path, best_path, log_path = out / "last.pt", out / "best.pt", out / "log.csv"

    if opts.train_samples is not None and opts.train_samples < 1:
        raise InputError(f"--train-samples {opts.train_samples}: must be at least 1")
    source = opts.data
    if opts.follow:
        if distributed:
            raise InputError("--follow trains on one process: every rank would take up shards at its own time")
        source = complete_shards(opts.data)
        if not source:
            raise InputError(f"{opts.data}: no finished shard yet (--follow starts on finished ones); wait for "
                             "the datagen's first shard")
    taken = set(map(str, source)) if opts.follow else set()
    train_ds = PolicyDataset(source, "train", opts.sensor, limit=opts.train_samples)
    if opts.val_samples is not None and opts.val_samples < 1:
        raise InputError(f"--val-samples {opts.val_samples}: must be at least 1")
    val_ds = PolicyDataset(source, "val", opts.sensor, limit=opts.val_samples)
    cfg = build_config(opts, train_ds.image_shape, train_ds.attrs["chunk"])
    if opts.val_every is not None and opts.val_every < 1:
        raise InputError(f"--val-every {opts.val_every}: must be at least 1")
    robot, constellation, matches = robot_and_constellation(opts, train_ds.attrs["hash"])
    policy = ACTPolicy(cfg)
    if cfg.needs_kinematics:
        if not matches:
            raise InputError(f"{opts.data}: data made for robot+constellation {train_ds.attrs['hash']}, but "
                             f"{constellation.path.name} hashes differently; the sensor-pose model needs the "
                             "constellation the data were generated with (--constellation)")
        policy.set_kinematics(robot, constellation)
    if policy.path is not None:  # a fixed function of each row's inputs: computed once per row, not per epoch
        policy.path.memo = {}
    history: list = []
    if opts.init:
        if opts.resume:
            raise InputError("--init and --resume: choose one (resume continues OUT/last.pt, init starts from another)")
        init_policy, init_ck = load_checkpoint(opts.init)
        if init_ck["config"] != cfg.to_dict():
            raise InputError(f"{opts.init}: its policy config differs from this run's (--config/--set); a warm "
                             "start needs the same network")
        if init_ck.get("hash") != train_ds.attrs["hash"]:
            raise InputError(f"{opts.init}: trained for robot+sensors {init_ck.get('hash')}, the data are for "
                             f"{train_ds.attrs['hash']}")
        stats = init_ck["stats"]  # the network's inputs and outputs keep the scale it learned
        history = list(init_ck.get("history", []))
    else:
        stats = compute_stats(train_ds, cfg.predict_delta)
    policy.set_stats(stats)
    if opts.init:
        policy.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in init_ck["model"].items()})
    if opts.pretrained_backbone:
        load_pretrained_backbone(policy.backbone, torch.load(opts.pretrained_backbone, map_location="cpu"))
    policy.to(device)
    optimiser = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start_epoch, start_batch, step, best_val, elapsed0 = 0, 0, 0, float("inf"), 0.0
    if opts.resume and last_path.is_file():
        _, ck = load_checkpoint(last_path)
        if ck["format"] != CHECKPOINT_FORMAT:
            raise InputError(f"{last_path}: written by an older trainer ({ck['format']}); it can be exported "
                             "but not resumed")
        if ck["config"] != cfg.to_dict():
            raise InputError(f"{last_path}: resume with a different config (delete it or use another --out)")
        policy.load_state_dict(ck["model"])
        optimiser.load_state_dict(ck["optimizer"])
        start_epoch, start_batch = ck["epoch"], ck.get("batch", 0)
        step, best_val, elapsed0 = ck["step"], ck["best_val"], ck["seconds"]
        torch.set_rng_state(ck["rng"])
        history = list(ck.get("history", []))[:-1]  # the resumed run's own record is rewritten as it goes
    elif not opts.resume and rank == 0:
        for stale in (log_path, out / "curves.png"):
            stale.unlink(missing_ok=True)

    collision = cfg.collision_weight > 0
    if collision:
        train_ds.load_obstacles()
    # .to: the sphere model's buffers are built here, after the policy moved (on CUDA they were left behind)
    objective = ACTObjective(policy, robot if collision or cfg.point_weight > 0 else None).to(device)
    if distributed:
        objective = torch.nn.parallel.DistributedDataParallel(
            objective, device_ids=[device.index] if device.type == "cuda" else None)
    use_amp = opts.amp and device.type == "cuda"
    summary = data_summary(train_ds, val_ds)
    base = {"config": cfg.to_dict(), "stats": stats, "data": summary, "hash": train_ds.attrs["hash"],
            "rate_hz": train_ds.attrs["rate_hz"], "joint_names": train_ds.attrs["joint_names"],
            "sensor": opts.sensor, "version": __version__, "parameters": count_parameters(policy),
            "seed": opts.seed, "options": {**dataclasses.asdict(opts), "overrides": dict(opts.overrides)}}
    if rank == 0:
        (out / "config.json").write_text(json.dumps({"config": cfg.to_dict(), "options": dataclasses.asdict(opts),
                                                     "data": summary}, indent=2, default=str))
    measure_batch = val_ds[torch.arange(len(val_ds))]
    gate_ctx: dict = {}
    t0 = time.perf_counter()
    deadline = None if opts.max_minutes is None else t0 + 60 * opts.max_minutes - elapsed0
    row: dict = {}
    window = {"seen": 0, "t": time.perf_counter()}  # and each term the objective returned (others stay blank)

    def checkpoint(epoch: int, batch_pos: int, n_batches: int, validate: bool) -> None:
        """Validate (optional), log, plot and save last.pt (and best.pt on a better z = 0 L1).
        ``epoch, batch_pos``: where a resumed run continues."""
        nonlocal row, best_val
        if rank != 0:
            return
        done = round(epoch + batch_pos / max(n_batches, 1), 3)
        state = {**base, "model": policy.state_dict(), "optimizer": optimiser.state_dict(), "epoch": epoch,
                 "batch": batch_pos, "epochs_done": done, "step": step,
                 "seconds": round(elapsed0 + time.perf_counter() - t0, 1), "rng": torch.get_rng_state(),
                 "best_val": best_val,
                 "history": history}
        # this run's record (its step counter starts at 0, a warm start included): the model card's history
        state["history"] = history + [run_record(opts, step, step * cfg.batch_size * world, state["seconds"],
                                                 summary, row)]
        if validate:
            beta = kl_weight_at(cfg, step)
            # validation draws its own random numbers: training continues exactly as without it
            with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
                val = evaluate(policy, val_ds, device, beta, robot=robot if cfg.point_weight > 0 else None)
                m = measure(policy, measure_batch, robot, diversity_obs=opts.measure_obs,
                            scale=RUNTIME_LATENT_SCALE, seed=opts.seed)
                gates = gate_figures(policy, val_ds, robot, opts, gate_ctx) if opts.gate_rows else {}
            seen = max(window["seen"], 1)
            row = {"epoch": done, "step": step, "seconds": state["seconds"],
                   "samples_per_s": round(window["seen"] / max(time.perf_counter() - window["t"], 1e-9), 1),
                   "lr": cfg.lr, "kl_beta": beta,
                   **{f"train_{k}": float(window[k]) / seen for k in TERMS if k in window},
                   **gates,
                   **{f"val_{k}": v for k, v in val.items()}, "val_l1_blind": m["l1_blind"],
                   "blind_gap": m["blind_gap"], "blind_shift_cm": m["blind_shift_cm"],
                   "diversity_cm": m["diversity_cm"], "diversity_multimodal_cm": m["diversity_multimodal_cm"],
                   "best_of_n_l1": m["best_of_n_l1"], "val_points_cm": m["points_cm"],
                   "blind_gap_points": m["blind_gap_points"]}
            _write_row(log_path, row)
            with contextlib.suppress(ImportError):  # matplotlib is in the train extra; the CSV is the record
                plot_log(log_path, out / "curves.png")
            # v2: best.pt by the share of validation chunks the runtime admits and that progress
            # (lower is better, as for L1); v1 keeps the z = 0 L1
            score = -gates["val_admitted_progressing"] if collision and gates else val["l1_prior"]
            improved = score < best_val
            best_val = min(best_val, score)
            state.update(best_val=best_val, last=row)
            state["history"][-1]["last"] = row
            save_checkpoint(last_path, **state)
            if improved:
                save_checkpoint(best_path, **state)
            if opts.progress:
                print(f"step {step} (epoch {row['epoch']}): train L1 {row['train_l1']:.4f} KL {row['train_kl']:.3f} | "
                      f"val L1 z=0 {val['l1_prior']:.4f}, blind {m['l1_blind']:.4f} (gap {100 * m['blind_gap']:.0f} %, "
                      f"shift {m['blind_shift_cm']:.1f} cm), KL {val['kl']:.3f}, spread {m['diversity_cm']:.2f} cm | "
                      f"{row['samples_per_s']:.0f} samples/s", flush=True)
            window.clear()
            window.update(seen=0, t=time.perf_counter())
        else:
            state["last"] = row
            save_checkpoint(last_path, **state)

    def take_up() -> None:
        """--follow: the shards finished since the last look join the train split (epoch ends only,
        so an epoch's permutation covers the rows it started with)."""
        nonlocal summary
        new = [p for p in complete_shards(opts.data) if str(p) not in taken]
        if not new:
            return
        taken.update(map(str, new))
        try:
            more = PolicyDataset(new, "train", opts.sensor)
        except InputError as e:
            if "no samples in split" not in str(e):
                raise
            return  # a shard without train rows (a tiny one): nothing to add
        train_ds.extend(more)
        summary = data_summary(train_ds, val_ds)
        base["data"] = summary
        if opts.progress and rank == 0:
            print(f"took up {len(new)} shard(s) (+{len(more)} train rows, {len(train_ds)} in all)", flush=True)

    policy.train()
    stop_reason = None
    per_rank = cfg.batch_size
    with _StopFlag() as term:
        epoch, pos, n_batches = start_epoch, start_batch, 1
        try:
            while epoch < opts.epochs and stop_reason is None:
                order = torch.Generator().manual_seed(opts.seed * 100003 + epoch)
                perm = torch.randperm(len(train_ds), generator=order)
                n_batches = len(perm) // (per_rank * world) if len(perm) > per_rank * world else 1
                while pos < n_batches:
                    idx = perm[pos * per_rank * world:(pos + 1) * per_rank * world][rank::world]
                    b = _to(train_ds[idx], device)
                    beta = kl_weight_at(cfg, step)
                    obstacles = {k[4:]: v for k, v in b.items() if k.startswith("obs_")} if collision else None
                    ramp = min(1.0, (step + 1) / cfg.collision_warmup_steps) if cfg.collision_warmup_steps else 1.0
                    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_amp):
                        terms = objective(b["qpos"], b["goal"], b["depth"], b["valid"], b["actions"], beta=beta,
                                          obstacles=obstacles, collision_scale=ramp)
                    optimiser.zero_grad(set_to_none=True)
                    terms["loss"].backward()
                    if cfg.grad_clip > 0:
                        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
                    optimiser.step()
                    step += 1
                    pos += 1
                    m = b["qpos"].shape[0]
                    window["seen"] += m
                    for k in TERMS:
                        if k in terms:
                            window[k] = window.get(k, 0.0) + float(terms[k].detach()) * m
                    if opts.max_steps is not None and step >= opts.max_steps:
                        stop_reason = "max_steps"
                    elif deadline and time.perf_counter() > deadline:
                        stop_reason = "max_minutes"
                    elif term.set:
                        stop_reason = "sigterm"
                    if distributed:  # every rank must stop at the same step, or DDP deadlocks
                        flag = torch.tensor([float(stop_reason is not None)], device=device)
                        torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
                        if flag.item() and stop_reason is None:
                            stop_reason = "peer"
                    if stop_reason is not None:
                        break
                    if opts.val_every and step % opts.val_every == 0 and pos < n_batches:  # mid-epoch
                        checkpoint(epoch, pos, n_batches, validate=True)
                if pos >= n_batches:
                    epoch, pos = epoch + 1, 0
                    if opts.follow and stop_reason is None:
                        take_up()
                if stop_reason == "sigterm":
                    checkpoint(epoch, pos, n_batches, validate=False)
                    raise Stopped(f"stopped by SIGTERM at step {step}; resume with --resume ({last_path})")
                # with --val-every, validation follows the step count only (small epochs would
                # otherwise spend their time validating); the last one always validates
                final = stop_reason is not None or epoch >= opts.epochs
                checkpoint(epoch, pos, n_batches, validate=not opts.val_every or final or step % opts.val_every == 0)
        except KeyboardInterrupt:
            checkpoint(epoch, pos, n_batches, validate=False)
            raise
        finally:
            if distributed:
                torch.distributed.destroy_process_group()
    return {**row, "stop": stop_reason or "epochs", "last": str(last_path), "best": str(best_path),
            "log": str(log_path)}
