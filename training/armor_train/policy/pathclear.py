"""Where the straight line to the goal runs into what the sensors see: a per-step input for the decoder.

Measured on generator-v5 data (docs/policy.md, gate A): the ``small`` policy, given the zone points
in the base frame, hardly reads its images (blinded, it imitates about as well), so no loss on its
output could make it go round what it sees. What it would have to learn first is the robot's own
geometry: which of the 2 560 points lie near the arm along the way, and which joints move the arm
away from them. That is fixed geometry, not something to learn from 5 000 rows, so the network
computes it (buffers, no parameters; exported with the graph, the ONNX contract unchanged):

- the zone points, each **2 x 2 block of zones as one point** at its nearest depth (2 560 points
  would make the feature cost more than the rest of the network);
- a **body cover**: each link's collision spheres (``RobotModel.spheres``) grouped into a few
  bounding spheres (:func:`sphere_cover`), so the count is fixed by the config, not by the robot;
- **self filter**: zone points within ``self_margin`` of the body at ``qpos`` are the robot's own
  arm or torso in front of a sensor (the runtime's perception removes them the same way) and drop out;
- along the **straight joint-space line** from ``qpos`` to the goal (the chunk the gates compare
  with), at ``steps`` poses: each moving sphere's push away from the points within ``range_m``
  (``sum_p relu(range - d)^2`` unit vectors) mapped to the joints through the sphere's Jacobian
  (each joint's axis and origin from the same unrolled forward kinematics), ``g_t (J,)``; and the smallest
  distance from the arm to a point, ``d_t``.

The decoder's query for step ``i`` gets ``[g_t / |g_t|, log(1 + |g_t| / 1e-3), d_t / range]`` of the
first of those poses at or after its own time, through a learned projection. Blinded (every zone
invalid) the feature says "nothing in the way", so what the network makes of it shows in the blind
gap. A local push, not a plan: which side to pass on is still the network's to learn.

With ``bend_steps`` (``path_bend_steps``) the line is first **bent**: that many fixed steps of
``bend_rad`` along each pose's own unit push, the goal pose held, an unrolled descent on the push's
potential. A single push is a linearisation at the straight line; measured on gate A's validation
rows it stops helping at about half of them colliding whatever its gain, while eight steps of 0.1 rad
leave 23 % (docs/policy.md). The feature is then read at the bent path and also gets the bent path's
displacement, and the push head (``path_push_head``) scales that displacement instead of the unit
push. The bent line alone is a planner with no learned weights: the gates report it beside the policy
(``bent_1``), so what the network adds to it shows.
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch
from torch import nn

from armor_runtime.robot.model import RobotModel

from .kinematics import MAX_CHAIN, chain_poses, link_chains, straight_line

#: Scale of the push magnitude in the feature (its log is taken).
_PUSH_SCALE = 1e-3
#: A push smaller than this is none (nothing seen within range). The unit push divides by the push
#: clamped to it, not by ``push + 1e-9``: ONNX export dropped that sum's tiny constant, and the
#: exported model returned NaN (0 / 0) for every view with nothing within range.
_NO_PUSH = 1e-6
#: Distance (m) that stands for none: invalid zones, masked spheres and points.
_FAR = 1e3
#: Rows a training memo holds before it starts again (about 3 kB each with the bent path).
MEMO_ROWS = 200_000


def sphere_cover(robot: RobotModel, n: int, moving: bool) -> list[tuple[str, np.ndarray, float]]:
    """At most ``n`` bounding spheres ``(link, centre in the link frame, radius)`` that contain every
    collision sphere of the robot's links (``moving``: only the links an arm joint moves; else all).

    Each link starts with one bounding sphere; the spare ones go, one at a time, to the link whose
    largest bounding sphere is the fattest. A link's spheres are split around farthest-point seeds,
    and each group's bounding sphere (about its seed) contains its members."""
    sp = robot.spheres
    keep = robot.moving_links()[sp.link] if moving else np.ones(len(sp.radius), bool)
    links = sorted({int(x) for x in sp.link[keep]})
    if n < len(links):
        raise ValueError(f"sphere cover: {n} spheres for {len(links)} links")
    groups = [_split(sp.center[sp.link == li], sp.radius[sp.link == li], 1) for li in links]
    for _ in range(n - len(links)):
        worst = max(range(len(groups)), key=lambda g: (len(groups[g][0]) < groups[g][2], max(groups[g][1])))
        c, r = sp.center[sp.link == links[worst]], sp.radius[sp.link == links[worst]]
        if len(groups[worst][0]) >= len(c):
            break  # every sphere of every link is its own bounding sphere already
        groups[worst] = _split(c, r, len(groups[worst][0]) + 1)
    return [(robot.link_names[li], centre, rad)
            for li, (cs, rs, _) in zip(links, groups) for centre, rad in zip(cs, rs)]


def _split(c: np.ndarray, r: np.ndarray, m: int) -> tuple[list[np.ndarray], list[float], int]:
    """``m`` bounding spheres about farthest-point seeds of the spheres ``c, r``: centres, radii, and
    how many spheres there are to split."""
    seeds = [int(np.argmax(r))]
    for _ in range(m - 1):
        seeds.append(int(np.argmax(np.min(np.linalg.norm(c[:, None] - c[seeds][None], axis=-1), axis=1))))
    owner = np.argmin(np.linalg.norm(c[:, None] - c[seeds][None], axis=-1), axis=1)
    rad = [float(np.max(np.linalg.norm(c[owner == g] - c[s], axis=-1) + r[owner == g])) for g, s in enumerate(seeds)]
    return [c[s].astype(float) for s in seeds], rad, len(c)


class _Cover(nn.Module):
    """A fixed number of spheres on the robot's links: ``centres(q (N, J)) -> (N, S, 3)``. Padding
    slots have radius -1 and ``live`` 0."""

    def __init__(self, n: int):
        super().__init__()
        eye = torch.eye(4)
        self.register_buffer("a", eye.repeat(n, MAX_CHAIN, 1, 1))
        self.register_buffer("b", torch.zeros(n, MAX_CHAIN, 4, 4))
        self.register_buffer("c", torch.zeros(n, MAX_CHAIN, 4, 4))
        self.register_buffer("qidx", torch.zeros(n, MAX_CHAIN, dtype=torch.long))
        self.register_buffer("mount", eye.repeat(n, 1, 1))
        self.register_buffer("radius", -torch.ones(n))
        self.register_buffer("live", torch.zeros(n))

    def set_from(self, robot: RobotModel, spheres: list[tuple[str, np.ndarray, float]]) -> None:
        k = link_chains(robot, [(link, np.eye(3), centre, f"sphere on {link}") for link, centre, _ in spheres])
        s = len(spheres)
        with torch.no_grad():
            for name in ("a", "b", "c", "mount"):
                getattr(self, name)[:s] = torch.as_tensor(k[name], dtype=torch.float32)
            self.qidx[:s] = torch.as_tensor(k["qidx"])
            self.qidx[s:] = robot.n_joints  # padding reads the constant-zero joint
            self.radius[:s] = torch.as_tensor([r for _, _, r in spheres], dtype=torch.float32)
            self.live[:s] = 1.0

    def centres(self, q: torch.Tensor) -> torch.Tensor:
        return chain_poses(q, self.a, self.b, self.c, self.qidx, self.mount)[..., :3, 3]


def _distances(centres: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """``|c - p|`` for ``centres (B, S, 3)`` and ``points (B, P, 3)``: ``(B, S, P)`` (one matrix
    product, not a ``(B, S, P, 3)`` difference)."""
    sq = ((centres * centres).sum(-1)[..., None] + (points * points).sum(-1)[:, None]
          - 2 * centres @ points.transpose(1, 2))
    return sq.clamp_min(1e-10).sqrt()


class PathClearance(nn.Module):
    """``qpos, goal (B, J)``, ``points (B, P, 3)`` m, ``ok (B, P)`` -> per chunk step the feature
    ``(B, chunk, features)`` and what the push head moves along ``(B, chunk, J)`` (see top)."""

    def __init__(self, n_joints: int, chunk: int, steps: int, n_path: int, n_body: int, range_m: float,
                 self_margin_m: float, bend_steps: int = 0, bend_rad: float = 0.1):
        super().__init__()
        self.n_joints, self.chunk, self.steps = n_joints, chunk, steps
        self.bend_steps, self.bend_rad = int(bend_steps), float(bend_rad)
        self.memo: dict | None = None
        self.range, self.self_margin = float(range_m), float(self_margin_m)
        self.path = _Cover(n_path)
        self.body = _Cover(n_body)
        # each arm joint's child link (its axis and origin in the base frame give the spheres' Jacobians)
        self.joints = _Cover(n_joints)
        self.register_buffer("axis", torch.zeros(n_joints, 3))
        self.register_buffer("moves", torch.zeros(n_path, n_joints))  # which joints move which sphere
        # query i reads the nearest pose of the line at or after its own time
        self.register_buffer("query_step", torch.as_tensor(
            np.minimum(steps - 1, np.ceil((np.arange(chunk) + 1) * steps / chunk).astype(int) - 1)), persistent=False)
        # the bent path's displacement at chunk step i: linear between the poses around its time (0 at qpos)
        t_chunk, t_pose = (np.arange(chunk) + 1) / chunk, np.arange(steps + 1) / steps
        hi = np.clip(np.searchsorted(t_pose, t_chunk), 1, steps)
        frac = (t_chunk - t_pose[hi - 1]) / (t_pose[hi] - t_pose[hi - 1])
        interp = np.zeros((chunk, steps + 1))
        interp[np.arange(chunk), hi - 1], interp[np.arange(chunk), hi] = 1 - frac, frac
        self.register_buffer("interp", torch.as_tensor(interp[:, 1:], dtype=torch.float32), persistent=False)

    @property
    def features(self) -> int:
        return self.n_joints + 2 + (self.n_joints if self.bend_steps else 0)

    def set_from(self, robot: RobotModel) -> None:
        self.path.set_from(robot, sphere_cover(robot, self.path.radius.numel(), moving=True))
        self.body.set_from(robot, sphere_cover(robot, self.body.radius.numel(), moving=False))
        joints = [robot.urdf.joints[name] for name in robot.joint_names]
        self.joints.set_from(robot, [(jt.child, np.zeros(3), 0.0) for jt in joints])
        with torch.no_grad():
            self.axis.copy_(torch.as_tensor(np.array([jt.axis for jt in joints]), dtype=torch.float32))
            chain = torch.where(self.path.b.abs().sum((-1, -2)) > 0, self.path.qidx, robot.n_joints)
            self.moves.copy_(nn.functional.one_hot(chain, robot.n_joints + 1).amax(1)[:, :-1].float()
                             * self.path.live[:, None])

    def points(self, depth: torch.Tensor, valid: torch.Tensor, rot: torch.Tensor, trans: torch.Tensor,
               rays: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each 2 x 2 block of zones as one point at its nearest valid depth along the block's mean ray
        (a quarter of the points, each on the near side of what its zones saw): ``(B, P, 3)`` in the base
        frame and ``ok (B, P)``. ``rays (H*W, 3)`` at z = 1 (``SensorKinematics.rays``)."""
        b, m, h, w = depth.shape
        hp, wp = h // 2, w // 2
        far = torch.where(valid > 0.5, depth, _FAR)[:, :, :2 * hp, :2 * wp]
        near = far.reshape(b, m, hp, 2, wp, 2).amin((3, 5))  # (B, M, hp, wp)
        ray = rays.reshape(h, w, 3)[:2 * hp, :2 * wp].reshape(hp, 2, wp, 2, 3).mean((1, 3))
        ray = (ray / ray[..., 2:]).reshape(-1, 3)  # z = 1 again
        ok = near < 1e2
        local = torch.where(ok, near, torch.zeros_like(near)).reshape(b, m, -1, 1) * ray  # (B, M, Z', 3)
        world = local @ rot.transpose(-1, -2) + trans[:, :, None, :]
        return world.reshape(b, -1, 3), ok.reshape(b, -1)

    def visible(self, qpos: torch.Tensor, points: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
        """``ok`` less the points on the robot's own body at ``qpos`` (not obstacles)."""
        body = _distances(self.body.centres(qpos), points) - self.body.radius[:, None]  # (B, Sb, P)
        body = torch.where(self.body.live[:, None] > 0, body, _FAR)
        return ok & (body.amin(1) > self.self_margin)

    def push(self, poses: torch.Tensor, points: torch.Tensor, ok: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """At each of ``poses (B, T, J)``: the joints' push ``g (B, T, J)`` off the visible points and the
        smallest gap from the arm to one ``(B, T)`` m (``1e3`` where no point is near)."""
        b, t, j = poses.shape
        line = poses.reshape(-1, j)
        base = self.path.centres(line).reshape(b, -1, 3)  # (B, T*S, 3)
        dist = _distances(base, points)  # (B, T*S, P)
        gap = dist - self.path.radius.repeat(t)[:, None]
        live = (self.path.live.repeat(t)[:, None] > 0) & ok[:, None]
        gap = torch.where(live, gap, _FAR)  # a scalar: full_like was folded into a 0.8 MB constant per step
        w = torch.relu(self.range - gap) ** 2 / dist  # (B, T*S, P): weight of each point's unit vector
        force = (base * w.sum(-1, keepdim=True) - w @ points).reshape(b * t, -1, 3)  # sum_p w (c - p)
        # to the joints: d c / d q_j = axis_j x (c - origin_j) for the joints that move the sphere, so
        # g_j = axis_j . (sum_s c_s x F_s - origin_j x sum_s F_s) over those spheres
        frames = chain_poses(line, self.joints.a, self.joints.b, self.joints.c, self.joints.qidx, self.joints.mount)
        axis = (frames[..., :3, :3] @ self.axis[..., None])[..., 0]  # (B*T, J, 3)
        origin = frames[..., :3, 3]
        moment = self.moves.t() @ torch.linalg.cross(base.reshape(b * t, -1, 3), force)  # (B*T, J, 3)
        total = self.moves.t() @ force
        g = (axis * (moment - torch.linalg.cross(origin, total))).sum(-1).reshape(b, t, j)
        return g, gap.reshape(b, t, -1).amin(-1)

    def line(self, qpos: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The straight line's ``steps`` poses after ``qpos`` ``(B, T, J)``, the last at the goal."""
        return straight_line(qpos, goal, self.steps)

    def bend(self, qpos: torch.Tensor, goal: torch.Tensor, points: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
        """The straight line's poses after ``bend_steps`` fixed steps of ``bend_rad`` along their own push,
        the goal pose held: ``(B, T, J)``."""
        return self._bend(self.line(qpos, goal), points, ok)

    def _bend(self, line: torch.Tensor, points: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
        hold = torch.ones(self.steps, 1, dtype=line.dtype, device=line.device)
        hold[-1] = 0.0  # the goal is where the expert ends: bending it away only costs progress
        for _ in range(self.bend_steps):
            g, _ = self.push(line, points, ok)
            size = g.norm(dim=-1, keepdim=True)
            line = line + self.bend_rad * hold * torch.where(size > _NO_PUSH, g / size.clamp_min(_NO_PUSH), 0.0)
        return line

    def forward(self, qpos: torch.Tensor, goal: torch.Tensor, points: torch.Tensor,
                ok: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(feature (B, chunk, features), push (B, chunk, J))``: the push the head moves along, the unit
        push at each query's pose, or with ``bend_steps`` the bent path's displacement (rad).

        With :attr:`memo` a dict (training sets one: the rows come round every epoch) each row's result
        is kept under a digest of its inputs and computed once; never while exporting."""
        if self.memo is None or torch.jit.is_tracing() or torch.onnx.is_in_onnx_export():
            return self._compute(qpos, goal, points, ok)
        raw = np.concatenate([t.detach().cpu().numpy().reshape(t.shape[0], -1).view(np.uint8)
                              for t in (qpos, goal, points, ok)], axis=1)  # (B, bytes): each row's inputs
        keys = [hashlib.blake2b(r.tobytes(), digest_size=16).digest() for r in raw]
        missing = sorted({i for i, k in enumerate(keys) if k not in self.memo})
        if missing:
            if len(self.memo) + len(missing) > MEMO_ROWS:
                self.memo.clear()
            idx = torch.as_tensor(missing, device=qpos.device)
            feat, push = self._compute(qpos[idx], goal[idx], points[idx], ok[idx])
            for j, i in enumerate(missing):
                self.memo[keys[i]] = (feat[j], push[j])
        return (torch.stack([self.memo[k][0] for k in keys]), torch.stack([self.memo[k][1] for k in keys]))

    def _compute(self, qpos: torch.Tensor, goal: torch.Tensor, points: torch.Tensor,
                 ok: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        ok = self.visible(qpos, points, ok)
        straight = self.line(qpos, goal)
        line = self._bend(straight, points, ok)
        g, gap = self.push(line, points, ok)
        size = g.norm(dim=-1, keepdim=True)
        near = gap[..., None].clamp(-0.5 * self.range, self.range) / self.range
        unit = g / size.clamp_min(_NO_PUSH)
        feat = torch.cat([unit, torch.log1p(size / _PUSH_SCALE), near], dim=-1)[:, self.query_step]
        if not self.bend_steps:
            return feat, feat[..., :self.n_joints]
        bent = self.interp @ (line - straight)  # (B, chunk, J)
        return torch.cat([feat, bent / (self.bend_rad * self.bend_steps)], dim=-1), bent
