"""Perception dependence and latent diversity of a policy, measured the same way in training
(per validation pass, ``log.csv``) and by ``armor-train measure`` (model cards).

- **Blind ablation** (does the policy read its sensors?): the same observations once as seen
  and once with every depth image invalid, both with z = 0 (the runtime's first candidate).
  ``l1`` / ``l1_blind`` are the normalised L1 errors against the expert chunk;
  ``blind_gap = (l1_blind - l1) / l1`` (0: the images do not matter); ``blind_shift_cm`` is the
  median distance between the final hand positions planned seeing and blind (the worse hand).
  ``l1_straight`` is the straight joint-space line's L1 on the same observations, the baseline that
  reads the gap: a gap whose seeing L1 is above it comes from a policy that is worse blinded, not
  from one that imitates better by looking. ``points_cm``, ``points_cm_blind`` and
  ``points_cm_straight`` are the same three in task space (the mean distance between the runtime
  sphere model's moving sphere centres and the expert's, :func:`.collision.point_distance_cm`), and
  ``blind_gap_points`` their gap: joint L1 counts a wrist roll that no scene reveals like a
  shoulder swing, so the task-space gap shows looking that the joint gap dilutes.
- **Candidate diversity** (does z carry alternatives?): N candidates per observation with the
  runtime's latents (``armor_runtime.planning.sampler.Planner``: z = 0 first, then N(0, scale^2)),
  ``diversity_cm`` is the median over observations of the spread of the candidates' final
  hand positions: the RMS distance from their mean, of the hand that spreads more.
  ``best_of_n_l1`` is the mean of the best candidate's L1 (what ranking can at most recover).
  ``diversity_multimodal_cm``: the same on the rows whose scene has several expert paths
  (generator v4's ``n_modes > 1``; NaN without such rows), where z must carry the choice.

Hands are the runtime's ``RobotModel.hand_positions`` (numpy FK of ``*_end_effector_link``).
"""

from __future__ import annotations

import numpy as np
import torch

from armor_runtime.core.contract import OBSERVATION_NAMES
from armor_runtime.robot.model import RobotModel
from armor_runtime.service.config import PlannerConfig

from .collision import SphereModel, point_distance_cm
from .kinematics import straight_line
from .modeling_act import ACTPolicy

#: The latent scale the runtime samples with by default (armor_runtime.service.config.PlannerConfig).
RUNTIME_LATENT_SCALE = PlannerConfig().latent_scale
RUNTIME_CANDIDATES = PlannerConfig().candidates


def _hands(robot: RobotModel, q: torch.Tensor) -> np.ndarray:
    return robot.hand_positions(q.detach().double().cpu().numpy())


def _device(policy: ACTPolicy) -> torch.device:
    return next(policy.parameters()).device


@torch.no_grad()
def blind_ablation(policy: ACTPolicy, batch: dict, robot: RobotModel, chunk_obs: int = 256) -> dict[str, float]:
    """``batch``: dict of tensors (qpos, goal, depth, valid, actions) of B observations."""
    was = policy.training
    policy.eval()
    total = batch["qpos"].shape[0]
    err, err_blind, err_line, shift = 0.0, 0.0, 0.0, []
    spheres = SphereModel(robot).to(_device(policy))
    cm = np.zeros(3)  # seeing, blind, straight
    for s in range(0, total, chunk_obs):
        dev = _device(policy)
        q, g, d, v, a = (batch[k][s:s + chunk_obs].to(dev) for k in (*OBSERVATION_NAMES, "actions"))
        z = torch.zeros(q.shape[0], policy.cfg.latent_dim, device=dev)
        target = policy.normalise_actions(a, q)
        seen = policy.predict_normalised(q, g, d, v, z)
        blind = policy.predict_normalised(q, g, torch.zeros_like(d), torch.zeros_like(v), z)
        err += float((seen - target).abs().mean(dim=(1, 2)).sum())
        err_blind += float((blind - target).abs().mean(dim=(1, 2)).sum())
        straight = straight_line(q, g, a.shape[1])
        line = policy.normalise_actions(straight, q)
        err_line += float((line - target).abs().mean(dim=(1, 2)).sum())
        seen_q, blind_q = policy.denormalise_actions(seen, q), policy.denormalise_actions(blind, q)
        shift.append(np.linalg.norm(_hands(robot, seen_q[:, -1]) - _hands(robot, blind_q[:, -1]), axis=-1).max(axis=-1))
        expert = spheres(a.float())
        for i, chunk in enumerate((seen_q, blind_q, straight)):
            cm[i] += float(point_distance_cm(spheres, chunk.float(), expert)) * q.shape[0]
    policy.train(was)
    l1, l1_blind = err / total, err_blind / total
    pts, pts_blind, pts_line = cm / total
    return {"l1": l1, "l1_blind": l1_blind, "blind_gap": (l1_blind - l1) / max(l1, 1e-9),
            "l1_straight": err_line / total, "blind_shift_cm": float(np.median(np.concatenate(shift)) * 100),
            "points_cm": pts, "points_cm_blind": pts_blind, "points_cm_straight": pts_line,
            "blind_gap_points": (pts_blind - pts) / max(pts, 1e-9)}


def runtime_latents(n: int, zdim: int, scale: float, rng: np.random.Generator) -> torch.Tensor:
    """The planner's latents: row 0 zeros, the rest N(0, scale^2 I)."""
    z = np.zeros((n, zdim), np.float32)
    z[1:] = rng.standard_normal((n - 1, zdim)) * scale
    return torch.from_numpy(z)


@torch.no_grad()
def candidate_diversity(policy: ACTPolicy, batch: dict, robot: RobotModel, n: int = RUNTIME_CANDIDATES,
                        scale: float = RUNTIME_LATENT_SCALE, seed: int = 0, chunk_obs: int = 16) -> dict[str, float]:
    was = policy.training
    policy.eval()
    rng = np.random.default_rng(seed)
    zdim = policy.cfg.latent_dim
    spreads, best = [], []
    total = batch["qpos"].shape[0]
    for s in range(0, total, chunk_obs):
        idx = slice(s, min(s + chunk_obs, total))
        dev = _device(policy)
        q, g, d, v, a = (batch[k][idx].to(dev) for k in (*OBSERVATION_NAMES, "actions"))
        m = q.shape[0]
        z = torch.cat([runtime_latents(n, zdim, scale, rng) for _ in range(m)]).to(dev)
        # the observation is encoded once and its context repeated per candidate (as the graph does)
        out = policy.decode(policy.encode_observation(q, g, d, v).repeat_interleave(n, dim=0), z)
        rep = {"qpos": q.repeat_interleave(n, dim=0)}
        target = policy.normalise_actions(a, q)
        err = (out.reshape(m, n, *out.shape[1:]) - target[:, None]).abs().mean(dim=(2, 3))
        best.append(err.min(dim=1).values.cpu().numpy())
        final = policy.denormalise_actions(out, rep["qpos"])[:, -1]
        h = _hands(robot, final).reshape(m, n, 2, 3)
        rms = np.sqrt(((h - h.mean(axis=1, keepdims=True)) ** 2).sum(-1).mean(axis=1))  # (m, 2)
        spreads.append(rms.max(axis=-1))
    policy.train(was)
    return {"diversity_cm": float(np.median(np.concatenate(spreads)) * 100),
            "best_of_n_l1": float(np.concatenate(best).mean()), "candidates": n, "latent_scale": scale}


def measure(policy: ACTPolicy, batch: dict, robot: RobotModel, diversity_obs: int | None = None,
            n: int = RUNTIME_CANDIDATES, scale: float = RUNTIME_LATENT_SCALE, seed: int = 0) -> dict[str, float]:
    """Blind ablation on the whole batch, diversity on its first ``diversity_obs`` observations."""
    out = blind_ablation(policy, batch, robot)
    k = batch["qpos"].shape[0] if diversity_obs is None else min(diversity_obs, batch["qpos"].shape[0])
    sub = {key: val[:k] for key, val in batch.items()}
    out.update(candidate_diversity(policy, sub, robot, n=n, scale=scale, seed=seed))
    # generator v4: the scenes with several expert paths, where z must carry the choice
    multi = (batch["n_modes"] > 1).nonzero().flatten() if "n_modes" in batch else torch.zeros(0, dtype=torch.long)
    out["diversity_multimodal_cm"] = float("nan")
    out["multimodal_observations"] = int(min(len(multi), k))
    if len(multi):
        msub = {key: val[multi[:k]] for key, val in batch.items()}
        out["diversity_multimodal_cm"] = candidate_diversity(policy, msub, robot, n=n, scale=scale,
                                                             seed=seed)["diversity_cm"]
    out["observations"] = batch["qpos"].shape[0]
    return out


@torch.no_grad()
def obstacle_clearance(policy: ACTPolicy, ds, positions, substeps: int = 4) -> dict[str, float]:
    """Do the planned chunks go round the obstacles? For the samples at ``positions`` (with
    their stored scenes), the z = 0 chunk seeing and blind and the expert's chunk are each
    followed from qpos (``substeps`` poses per step, as the evaluation scores sequences) in
    MuJoCo, and the smallest robot-obstacle distance along each is taken.

    Returns the share of chunks that collide (distance < 0) and the median smallest distance
    (cm) for ``seen``, ``blind`` and ``expert``, and ``samples``."""
    from armor_runtime.robot.clearance import driven

    from ..sim.scene import Scene
    from ..sim.simulator import Simulator

    was = policy.training
    policy.eval()
    pos = list(positions)
    b = ds[torch.as_tensor(pos)]
    z = torch.zeros(len(pos), policy.cfg.latent_dim)
    seen = policy(b["qpos"], b["goal"], b["depth"], b["valid"], z).double().numpy()
    blind = policy(b["qpos"], b["goal"], torch.zeros_like(b["depth"]), torch.zeros_like(b["valid"]), z)
    blind = blind.double().numpy()
    expert = b["actions"].double().numpy()
    sim = Simulator(exo=False)
    mins = {"seen": [], "blind": [], "expert": []}
    for i, text in enumerate(ds.scenes(pos)):
        sim.set_scene(Scene.from_json(text))
        q0 = b["qpos"][i].double().numpy()
        for name, chunk in (("seen", seen[i]), ("blind", blind[i]), ("expert", expert[i])):
            d = sim.obstacle_distances(driven(q0, chunk, substeps))
            mins[name].append(float(d.min()) if d.size else np.inf)
    policy.train(was)
    out: dict[str, float] = {"samples": len(pos)}
    for name, v in mins.items():
        a = np.asarray(v)
        out[f"{name}_collide"] = float((a < 0).mean())
        out[f"{name}_min_cm"] = float(np.median(a) * 100)
    return out
