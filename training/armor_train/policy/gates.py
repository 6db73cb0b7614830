"""The v2 policy's gates (issue #28): does the chunk the runtime sends first go round what it sees?

Measured on validation avoidance rows (held-out seeds), for the policy's z = 0 chunk, the policy
blinded, and the straight joint-space line (the baseline that exposes a policy which is the line
plus noise):

- ``collide``: the chunk, followed from the start pose (4 poses per step, as the evaluation scores
  sequences), touches an obstacle in MuJoCo (the URDF geometry: ground truth);
- ``admitted``: the runtime's own perception and ranker, on the row's stored images, would execute
  it (``armor_train.admission``: the clearance rule with the runtime's 2 cm margin);
- ``progress``: how much of the way to the goal the chunk goes, ``1 - |q_k - goal| / |q_0 - goal|``
  (joint space; an avoidance expert ends at the goal, so its progress is 1);
- ``admitted_progressing``: admitted and progress >= :data:`PROGRESS_OK`, the criterion
  ``best.pt`` is chosen by when the v2 objective is on (L1 alone picked early steps that ignore
  obstacles);
- ``clear_progressing``: clear in MuJoCo and progress >= :data:`PROGRESS_OK`, a collision-free
  success of the chunk.

The gates' blind gap is :func:`looking_gap`: the share of the policy's collision-free successes
that it loses when blinded, the measure issue #28 sets for the shipped models' evaluation
("blinded ACT-Depth loses >= 30 % of them"). The imitation gap (how much worse the policy's L1 to
the expert gets blinded, ``measure.blind_ablation``) is reported beside it but does not gate: on
generator-v5 data no choice among the clear paths made without knowing the expert comes nearer it
than the straight line, seen or on the true obstacles (``armor-train stats --ambiguity-rows``,
docs/policy.md), so an L1 gap asks the network to guess the generator's random pick.
"""

from __future__ import annotations

import numpy as np
import torch

from armor_runtime.robot.model import RobotModel

from ..strategies import AVOIDANCE
from .data import PolicyDataset
from .modeling_act import ACTPolicy

PROGRESS_OK = 0.8  # gate A's median progress, per row here

#: Gate A (<= 5 000 rows, <= 30 CPU-minutes) and gate B (the shipped models), issue #28.
GATES = {
    "A": {"collide_max": 0.30, "admitted_min": 0.50, "progress_min": 0.80, "blind_gap_min": 0.25},
    "B": {"collide_max": 0.15, "admitted_min": 0.70, "progress_min": 0.80, "blind_gap_min": 0.30},
}


def avoidance_positions(ds: PolicyDataset, limit: int) -> np.ndarray:
    """The first ``limit`` avoidance rows of ``ds`` (positions in the split)."""
    return np.flatnonzero(ds.strategy.numpy() == AVOIDANCE)[:limit]


def straight(qpos: np.ndarray, goal: np.ndarray, k: int) -> np.ndarray:
    s = (np.arange(1, k + 1) / k)[None, :, None]
    return qpos[:, None] + s * (goal - qpos)[:, None]


def progress(qpos: np.ndarray, goal: np.ndarray, chunks: np.ndarray) -> np.ndarray:
    """``1 - |q_k - goal| / |q_0 - goal|`` per row (1 for a row already at its goal)."""
    start = np.linalg.norm(goal - qpos, axis=-1)
    end = np.linalg.norm(goal - chunks[:, -1], axis=-1)
    return np.where(start > 1e-6, 1.0 - end / np.maximum(start, 1e-6), 1.0)


def _collide(sim, scene_json: list[str], qpos: np.ndarray, chunks: np.ndarray) -> np.ndarray:
    from armor_runtime.robot.clearance import driven

    from ..sim.scene import Scene

    out = np.zeros(len(qpos), bool)
    for i, text in enumerate(scene_json):
        sim.set_scene(Scene.from_json(text))
        d = sim.obstacle_distances(driven(qpos[i], chunks[i], 4), 0.05)
        out[i] = d.size > 0 and d.min() < 0
    return out


#: Fixed gains (rad) of the pushed-line baseline for a policy with path clearance ...
PUSH_GAINS = (0.03, 0.1, 0.3, 0.5)
#: ... and along a bent path's displacement (1: the bent line itself, the unrolled descent alone).
BEND_GAINS = (0.5, 1.0)


def _path(policy):
    """The policy's path clearance module, or None (also for stand-ins without one, such as the tests'
    expert policy)."""
    return getattr(policy, "path", None)


def _bent(policy) -> bool:
    return _path(policy) is not None and _path(policy).bend_steps > 0


def baseline_gains(policy: ACTPolicy) -> tuple[float, ...]:
    """The gains ``measure --gates`` reports the pushed (or bent) line at: none without path clearance."""
    if _path(policy) is None:
        return ()
    return BEND_GAINS if _bent(policy) else PUSH_GAINS


def push_directions(policy: ACTPolicy, qpos, goal, depth, valid) -> torch.Tensor:
    """What the path clearance's push head moves along at every step ``(B, k, J)`` (policy/pathclear.py:
    the policy's fixed geometry, none of its learned weights): the unit push, or with ``path_bend_steps``
    the bent path's displacement (rad). The straight line moved by a fixed gain along it is the
    baseline that exposes a push head which learned nothing beyond a constant gain; for a bent path,
    gain 1 is the bent line itself."""
    return policy.path_geometry(qpos, goal, depth, valid)[1]


def _other_rows(n: int) -> torch.Tensor:
    """Row i takes row ``(i + n // 2) % n``'s images: another scene, as far down the split as can be
    (adjacent rows are often one observation's several experts)."""
    return (torch.arange(n) + n // 2) % n


@torch.no_grad()
def gate_measures(policy: ACTPolicy, ds: PolicyDataset, robot: RobotModel, rig: str = "tof", limit: int = 128,
                  sim=None, admitter=None, push_gains: tuple[float, ...] = ()) -> dict:
    """The gate figures on up to ``limit`` avoidance rows of ``ds`` for the policy (z = 0), the policy
    blinded, the policy given another row's images (``shuffled``: the control that tells looking at
    this scene from reacting to any points) and the straight line; with ``push_gains`` (a policy with
    path clearance) also the line pushed by each fixed gain along :func:`push_directions` (as
    ``push_<gain>``, or ``bent_<gain>`` with ``path_bend_steps``). ``sim``, ``admitter``: reuse across
    calls (built once if None)."""
    from ..admission import Admitter, rig_constellation
    from ..sim.simulator import Simulator

    pos = avoidance_positions(ds, limit)
    if not len(pos):
        return {"rows": 0}
    was = policy.training
    policy.eval()
    b = ds[torch.as_tensor(pos)]
    dev = next(policy.parameters()).device
    z = torch.zeros(len(pos), policy.cfg.latent_dim, device=dev)
    args = [b[k].to(dev) for k in ("qpos", "goal", "depth", "valid")]
    seen = policy(*args, z).double().cpu().numpy()
    blind = policy(args[0], args[1], torch.zeros_like(args[2]), torch.zeros_like(args[3]), z).double().cpu().numpy()
    other = _other_rows(len(pos))
    shuffled = policy(args[0], args[1], args[2][other], args[3][other], z).double().cpu().numpy()
    push = None
    if push_gains and _path(policy) is not None:
        push = push_directions(policy, *args).double().cpu().numpy()
    policy.train(was)
    qpos, goal = b["qpos"].double().numpy(), b["goal"].double().numpy()
    line = straight(qpos, goal, seen.shape[1])
    kind = "bent" if _bent(policy) else "push"
    pushed = {} if push is None else {f"{kind}_{g:g}": line + g * push for g in push_gains}
    sim = sim or Simulator(exo=False)
    if admitter is None:
        admitter = Admitter(robot, rig_constellation(robot, rig, tuple(ds.depth.shape[-2:])))
    scenes = ds.scenes(pos)
    depth, valid = b["depth"].numpy(), b["valid"].numpy() > 0.5
    out = {"rows": int(len(pos))}
    for name, chunks in (("policy", seen), ("blind", blind), ("shuffled", shuffled), ("straight", line),
                         *pushed.items()):
        adm = admitter.rows(qpos, goal, chunks, depth, valid, scenes)
        prog = progress(qpos, goal, chunks)
        collided = _collide(sim, scenes, qpos, chunks)
        out[name] = {"collide": float(collided.mean()),
                     "admitted": float(adm.expert.mean()), "progress": float(np.median(prog)),
                     "admitted_progressing": float((adm.expert & (prog >= PROGRESS_OK)).mean()),
                     "clear_progressing": float((~collided & (prog >= PROGRESS_OK)).mean())}
    out["looking_gap"] = looking_gap(out)
    return out


def looking_gap(figures: dict) -> float:
    """``1 - blind / seeing`` collision-free successes (``clear_progressing``): what blinding costs
    the policy of the chunks that clear and reach; 0 where seeing has none (nothing to lose)."""
    seeing, blind = figures["policy"]["clear_progressing"], figures["blind"]["clear_progressing"]
    return 0.0 if seeing <= 0 else 1.0 - blind / seeing


def gate_verdict(figures: dict, gate: str) -> dict:
    """Each criterion of ``gate`` met or not, with the measured value: ``{name: (value, target, ok)}``.
    ``blind_gap`` is :func:`looking_gap`."""
    g, p = GATES[gate], figures["policy"]
    gap = looking_gap(figures)
    return {"collide": (p["collide"], g["collide_max"], p["collide"] <= g["collide_max"]),
            "admitted": (p["admitted"], g["admitted_min"], p["admitted"] >= g["admitted_min"]),
            "progress": (p["progress"], g["progress_min"], p["progress"] >= g["progress_min"]),
            "blind_gap": (gap, g["blind_gap_min"], gap >= g["blind_gap_min"])}
