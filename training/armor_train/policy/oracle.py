"""The displacement oracle: the most a policy that only scales the path clearance's geometry could imitate.

A policy with path clearance (policy/pathclear.py) moves the straight line along a displacement that
is a fixed function of what it sees: the unit push, or the bent path's displacement. Blinded, the
displacement is 0 and the policy is the straight line again. Choosing, for every observation, the
gain along that displacement that lands closest to the expert (knowing the expert, which no policy
does) gives the lowest L1, and task-space distance, that any such policy can reach; with the
straight line as its blinded self, ``blind_gap_bound = (l1_straight - l1_oracle) / l1_oracle`` is
the largest blind gap it can show. ``cosine_median`` is the median cosine between the expert's
deviation from the line and the displacement: near 0, the geometry bends the line off the obstacles
in a direction the expert did not take.

:func:`linear_probe` asks the same of a linear map instead of one gain: ridge regression from the
joints (qpos, goal), and from the joints plus the path clearance's per-pose features and
displacement, to the expert's deviation from the straight line, fitted on training rows and scored
on held-out rows in the policy's normalised L1. If the best linear map does no better there than
the straight line, what it reads does not carry the expert's path at that data size.

Why they exist (issue #28, docs/policy.md "Gate A"): the bent line clears most of gate A's rows
with no learned weights, yet every learned variant's blind gap stayed near 0. They say whether a
better head could have found one, or whether the bound itself is small.
"""

from __future__ import annotations

import numpy as np
import torch

from armor_runtime.core.contract import OBSERVATION_NAMES
from armor_runtime.robot.model import RobotModel

from .collision import SphereModel, point_distance_cm
from .gates import push_directions
from .kinematics import straight_line
from .modeling_act import ACTPolicy

#: Gains tried along a bent path's displacement (1: the bent line) and along the unit push (rad).
BEND_GRID = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0)
PUSH_GRID = (0.0, 0.03, 0.1, 0.2, 0.3, 0.5, 0.75)


def oracle_gains(policy: ACTPolicy) -> tuple[float, ...]:
    return BEND_GRID if policy.path.bend_steps > 0 else PUSH_GRID


@torch.no_grad()
def displacement_oracle(policy: ACTPolicy, batch: dict, robot: RobotModel, chunk_obs: int = 64) -> dict:
    """``batch``: dict of tensors (qpos, goal, depth, valid, actions); the policy must have path clearance."""
    if getattr(policy, "path", None) is None:
        raise ValueError("the displacement oracle needs a policy with path clearance")
    gains = oracle_gains(policy)
    spheres = SphereModel(robot)
    l1, cm, cos = [], [], []
    for s in range(0, batch["qpos"].shape[0], chunk_obs):
        q, g, d, v, a = (batch[k][s:s + chunk_obs] for k in (*OBSERVATION_NAMES, "actions"))
        disp = push_directions(policy, q, g, d, v)
        line = straight_line(q, g, a.shape[1])
        target, expert = policy.normalise_actions(a, q), spheres(a.float())
        moved = [line + k * disp for k in gains]
        l1.append(torch.stack([(policy.normalise_actions(x, q) - target).abs().mean(dim=(1, 2)) for x in moved], 1))
        cm.append(torch.stack([point_distance_cm(spheres, x.float(), expert, per_row=True) for x in moved], 1))
        dev, dd = (a - line).flatten(1), disp.flatten(1)
        cos.append((dev * dd).sum(1) / (dev.norm(dim=1) * dd.norm(dim=1)).clamp_min(1e-9))
    err, pts = torch.cat(l1), torch.cat(cm)
    best, best_cm = err.min(1).values.mean().item(), pts.min(1).values.mean().item()
    return {"gains": list(gains), "observations": int(err.shape[0]),
            "l1_by_gain": err.mean(0).tolist(), "points_cm_by_gain": pts.mean(0).tolist(),
            "l1_straight": err[:, 0].mean().item(), "l1_oracle": best,
            "points_cm_straight": pts[:, 0].mean().item(), "points_cm_oracle": best_cm,
            "blind_gap_bound": (err[:, 0].mean().item() - best) / max(best, 1e-9),
            "cosine_median": float(np.median(torch.cat(cos).numpy()))}


#: The probe's ridge weight per fitted row, on standardised features (a fixed share of the rows, so
#: the shrinkage means the same at any data size; on gate A's 3 343 avoidance rows the held-out error
#: was flat from 1e3 to 1e4 in all and rose below 1e2: more features than the rows support).
PROBE_RIDGE = 0.25


@torch.no_grad()
def _probe_inputs(policy: ACTPolicy, batch: dict, chunk_obs: int = 64) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Per row: the joints ``[qpos, goal, goal - qpos]`` and (with path clearance) the geometry."""
    q, g = batch["qpos"].double(), batch["goal"].double()
    joints = torch.cat([q, g, g - q], 1)
    if getattr(policy, "path", None) is None:
        return joints, None
    geo = []
    for s in range(0, q.shape[0], chunk_obs):
        qq, gg, d, v = (batch[k][s:s + chunk_obs] for k in OBSERVATION_NAMES)
        points, ok = policy.path.points(d, v, *policy.kinematics(qq), policy.kinematics.rays)
        feat, push = policy.path(qq, gg, points, ok)
        geo.append(torch.cat([feat.flatten(1), push.flatten(1)], 1).double())
    return joints, torch.cat([joints, torch.cat(geo)], 1)


def _ridge(x: torch.Tensor, y: torch.Tensor, ridge: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    mu, sd = x.mean(0), x.std(0, correction=0) + 1e-6
    xs = torch.cat([(x - mu) / sd, torch.ones(len(x), 1, dtype=x.dtype)], 1)
    w = torch.linalg.solve(xs.T @ xs + ridge * len(x) * torch.eye(xs.shape[1], dtype=x.dtype), xs.T @ y)
    return mu, sd, w


def _apply(x: torch.Tensor, fit: tuple[torch.Tensor, torch.Tensor, torch.Tensor]) -> torch.Tensor:
    mu, sd, w = fit
    return torch.cat([(x - mu) / sd, torch.ones(len(x), 1, dtype=x.dtype)], 1) @ w


@torch.no_grad()
def linear_probe(policy: ACTPolicy, train: dict, held_out: dict, ridge: float = PROBE_RIDGE) -> dict:
    """Ridge maps (weight ``ridge`` per fitted row) to the expert's deviation from the straight line,
    fitted on ``train`` and scored on ``held_out`` (dicts of tensors: qpos, goal, depth, valid,
    actions): ``l1_straight`` (the line), ``l1_joints`` (from the joints) and, for a policy with path
    clearance, ``l1_geometry`` (joints and geometry), each also ``train_*`` on the rows fitted (what
    over-fitting looks like), and each also as ``mse_*``: least squares minimises the squared error, so
    the held-out MSE says whether the map predicts anything; the L1 is what the gates count."""
    splits = {"train_": train, "": held_out}
    line = {n: straight_line(b["qpos"].double(), b["goal"].double(), b["actions"].shape[1]) for n, b in splits.items()}
    inputs = {n: _probe_inputs(policy, b) for n, b in splits.items()}
    dev = (train["actions"].double() - line["train_"]).flatten(1)

    def score(n: str, name: str, chunk: torch.Tensor) -> dict[str, float]:
        q, a = splits[n]["qpos"], splits[n]["actions"]
        err = policy.normalise_actions(chunk.float(), q) - policy.normalise_actions(a, q)
        return {f"{n}l1_{name}": float(err.abs().mean()), f"{n}mse_{name}": float((err ** 2).mean())}

    out = {"ridge": ridge, "train_rows": int(len(dev)), "rows": int(held_out["qpos"].shape[0])}
    for n in splits:
        out.update(score(n, "straight", line[n]))
    for i, name in enumerate(("joints", "geometry")):
        if inputs[""][i] is None:
            continue
        fit = _ridge(inputs["train_"][i], dev, ridge)
        for n in splits:
            out.update(score(n, name, line[n] + _apply(inputs[n][i], fit).reshape(line[n].shape)))
    return out
