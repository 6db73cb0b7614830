"""The displacement oracle and the linear probe: how much the path clearance's geometry, and the
joints, say about where the expert went.

A policy with path clearance (policy/pathclear.py) moves the straight line along a displacement that
is a fixed function of what it sees: the unit push, or the bent path's displacement. Blinded, the
displacement is 0. :func:`displacement_oracle` scales that displacement as well as the expert
allows (knowing the expert, which no policy does), with the gains that minimise the L1 exactly
(weighted medians, any sign): one gain per observation (``row``), one per chunk step (``step``, the
push head's default) or one per joint (``joint``, ``path_push_joints`` with the same gain at every
step). ``gap_*`` is the blind gap such a policy would show if its blinded self were the straight
line. It is not a bound on a learned policy: the push head may set a gain per step *and* joint,
and a residual decoder adds what it likes. It measures how much the geometry's own direction
carries, against its control, ``bump_joint``: the joint family on a displacement that sees nothing,
the same bump ``sin(pi t / k)`` on every joint. Where the control comes as close, the gains (chosen
knowing the expert) did the work, not the geometry. ``cosine_median`` is the median cosine between
the expert's deviation from the line and the displacement, over the observations where the
displacement is not 0: near 0, the geometry takes the line off the obstacles in a direction the
expert did not take.

:func:`linear_probe` asks the same of a linear map: ridge regression from the joints (qpos, goal),
and from the joints plus the path clearance's per-step features and displacement, to the expert's
deviation from the straight line, fitted on training rows and scored on held-out rows. If the best
linear map does no better there than the straight line, what it reads carries nothing linear
about the expert's path at that data size.

Why they exist (issue #28, docs/policy.md "Gate A"): the bent line clears most of gate A's rows
with no learned weights, yet every learned variant's blind gap stayed near 0.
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

#: The oracle's families: which axes of the (B, k, J) chunk one gain spans.
FAMILIES = {"row": (1, 2), "step": (2,), "joint": (1,)}


def weighted_median(x: torch.Tensor, w: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    """The ``w``-weighted median of ``x`` over ``dims`` (kept as size 1): the ``g`` minimising
    ``sum w |g - x|``; 0 where every weight is 0."""
    keep = [d for d in range(x.dim()) if d not in dims]
    perm = keep + list(dims)
    xs, ws = x.permute(perm).flatten(len(keep)), w.permute(perm).flatten(len(keep))
    order = xs.argsort(dim=-1)
    xs, ws = xs.gather(-1, order), ws.gather(-1, order)
    cum = ws.cumsum(-1)
    idx = (cum < 0.5 * cum[..., -1:]).sum(-1, keepdim=True).clamp_max(xs.shape[-1] - 1)
    g = torch.where(cum[..., -1:] > 0, xs.gather(-1, idx), torch.zeros_like(idx, dtype=xs.dtype))
    shape = [x.shape[d] if d not in dims else 1 for d in range(x.dim())]
    return g.reshape([shape[d] for d in keep] + [1] * len(dims)).permute(np.argsort(perm).tolist())


def best_gains(deviation: torch.Tensor, disp: torch.Tensor, scale: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    """Gains over ``dims`` minimising ``sum |(g * disp - deviation) / scale|`` (a weighted median of
    the ratios, weights ``|disp| / scale``): ``(B, k, J)`` arrays in, gains broadcastable to them out."""
    w = disp.abs() / scale
    moves = disp != 0
    ratio = torch.where(moves, deviation / torch.where(moves, disp, torch.ones_like(disp)), torch.zeros_like(disp))
    return weighted_median(ratio, w, dims)


@torch.no_grad()
def displacement_oracle(policy: ACTPolicy, batch: dict, robot: RobotModel, chunk_obs: int = 64) -> dict:
    """``batch``: dict of tensors (qpos, goal, depth, valid, actions); the policy must have path clearance."""
    if policy.path is None:
        raise ValueError("the displacement oracle needs a policy with path clearance")
    spheres = SphereModel(robot)
    names = ("straight", "geometry", *FAMILIES, "bump_joint")
    l1 = {n: [] for n in names}
    cm = {n: [] for n in names}
    cos = []
    for s in range(0, batch["qpos"].shape[0], chunk_obs):
        q, g, d, v, a = (batch[k][s:s + chunk_obs] for k in (*OBSERVATION_NAMES, "actions"))
        disp = push_directions(policy, q, g, d, v).double()
        line = straight_line(q, g, a.shape[1]).double()
        dev = a.double() - line
        chunks = {"straight": line, "geometry": line + disp}
        std = policy.action_std.double()
        for n, dims in FAMILIES.items():
            chunks[n] = line + best_gains(dev, disp, std, dims) * disp
        # the control: the joint family on a bump that sees nothing (sin(pi t), 0 at qpos and at the goal)
        k = a.shape[1]
        bump = torch.sin(torch.pi * torch.arange(1, k + 1, dtype=torch.float64) / k)[None, :, None].expand_as(dev)
        chunks["bump_joint"] = line + best_gains(dev, bump, std, FAMILIES["joint"]) * bump
        expert, target = spheres(a.float()), policy.normalise_actions(a, q)
        for n, x in chunks.items():
            l1[n].append((policy.normalise_actions(x.float(), q) - target).abs().mean(dim=(1, 2)))
            cm[n].append(point_distance_cm(spheres, x.float(), expert, per_row=True))
        moving = disp.flatten(1).norm(dim=1) > 1e-9
        fd, fu = dev.flatten(1)[moving], disp.flatten(1)[moving]
        cos.append((fd * fu).sum(1) / (fd.norm(dim=1) * fu.norm(dim=1)).clamp_min(1e-12))
    err = {n: torch.cat(x).mean().item() for n, x in l1.items()}
    pts = {n: torch.cat(x).mean().item() for n, x in cm.items()}
    cosines = torch.cat(cos)
    return {"observations": int(batch["qpos"].shape[0]), "moving_observations": int(cosines.numel()),
            **{f"l1_{n}": err[n] for n in names}, **{f"points_cm_{n}": pts[n] for n in names},
            **{f"gap_{n}": (err["straight"] - err[n]) / max(err[n], 1e-9) for n in (*FAMILIES, "bump_joint")},
            "cosine_median": float(np.median(cosines.numpy())) if cosines.numel() else float("nan")}


#: The probe's ridge weight per fitted row, on standardised features (a fixed share of the rows, so
#: the shrinkage means the same at any data size; on gate A's 3 343 avoidance rows alone the held-out
#: error was flat from 0.3 to 3 per row and rose below 0.03: more features than the rows support).
PROBE_RIDGE = 0.25


@torch.no_grad()
def _probe_inputs(policy: ACTPolicy, batch: dict, chunk_obs: int = 64) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Per row: the joints ``[qpos, goal, goal - qpos]`` and (with path clearance) the geometry."""
    q, g = batch["qpos"].double(), batch["goal"].double()
    joints = torch.cat([q, g, g - q], 1)
    if policy.path is None:
        return joints, None
    geo = []
    for s in range(0, q.shape[0], chunk_obs):
        feat, push = policy.path_geometry(*(batch[k][s:s + chunk_obs] for k in OBSERVATION_NAMES))
        geo.append(torch.cat([feat.flatten(1), push.flatten(1)], 1).double())
    return joints, torch.cat([joints, torch.cat(geo)], 1)


def _ridge(x: torch.Tensor, y: torch.Tensor, ridge: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    mu, sd = x.mean(0), x.std(0, correction=0) + 1e-6
    xs = torch.cat([(x - mu) / sd, torch.ones(len(x), 1, dtype=x.dtype)], 1)
    penalty = torch.eye(xs.shape[1], dtype=x.dtype) * ridge * len(x)
    penalty[-1, -1] = 0.0  # the intercept (the mean deviation) is not shrunk
    w = torch.linalg.solve(xs.T @ xs + penalty, xs.T @ y)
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
