"""The clearance rule in torch, for the training loss: the robot's sphere model against a row's true obstacles.

ARMOR-Policy v2 (issue #28) is trained to keep the kit's one clearance rule
(``armor_runtime.robot.clearance``; docs/simulation.md, "Generator v5"): every moving sphere of
the runtime's sphere model keeps ``margin`` from every obstacle at every pose of the chunk. The
data's experts keep the margin plus the sensor-noise allowance from the scene's true primitives
(``experts.CLEARANCE_MIN_M``), so the same hinge, at the same margin, never fights the expert.

- :class:`SphereModel`: forward kinematics of every link that carries a moving collision sphere
  (the unrolled chains of ``kinematics.link_chains``, the runtime's Rodrigues form) and the
  sphere centres ``(B, T, S, 3)``; the fixed bodies' spheres are left out (no action moves them);
- :func:`obstacle_tensors` / :func:`primitive_sdf`: a row's scene JSON as padded tensors and the
  exact signed distance of points to them (box, sphere, cylinder, capsule; the formulas of
  ``armor_train.sim.scene.Obstacle.signed_distance``, which a test holds these to);
- :func:`point_distance_cm`: task-space point matching, the imitation term in the sphere centres'
  metres (Motion Policy Networks, Fishman et al. 2022, match points on the robot the same way);
- :func:`clearance_hinge`: per pose, how far the deepest sphere is inside the margin (cm), 0 when
  clear: ``relu(margin - min_s sdf) / 1 cm``, averaged over poses. One value per pose, not a sum
  over 226 spheres, so the term keeps the scale of the imitation term (a sum swamped it, #28).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from armor_runtime.robot.model import RobotModel

from .kinematics import chain_poses, link_chains

#: Obstacles per row the tensors hold (generator v5 places at most 8).
MAX_OBSTACLES = 8
KIND_CODE = {"box": 0, "sphere": 1, "cylinder": 2, "capsule": 3}
_FAR = 10.0  # m: the SDF of a padding slot


class SphereModel(nn.Module):
    """``q (B, T, J) -> centres (B, T, S, 3)`` of the moving collision spheres; ``radius (S,)``."""

    def __init__(self, robot: RobotModel):
        super().__init__()
        sp = robot.spheres
        moving = robot.moving_links()[sp.link]
        links = sorted({int(x) for x in sp.link[moving]})
        k = link_chains(robot, [(robot.link_names[li], np.eye(3), np.zeros(3), robot.link_names[li]) for li in links])
        for name in ("a", "b", "c", "mount"):
            self.register_buffer(name, torch.as_tensor(k[name], dtype=torch.float32))
        self.register_buffer("qidx", torch.as_tensor(k["qidx"]))
        idx = np.flatnonzero(moving)
        slot = {li: i for i, li in enumerate(links)}
        self.register_buffer("sphere_link", torch.as_tensor([slot[int(sp.link[s])] for s in idx]))
        self.register_buffer("local", torch.as_tensor(sp.center[idx], dtype=torch.float32))
        self.register_buffer("radius", torch.as_tensor(sp.radius[idx], dtype=torch.float32))

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """In float32 even under autocast: ten chained bf16 matmuls put the centres mm to cm off, more
        than the clearance margin's resolution and the point term's 1 mm smoothing."""
        with torch.autocast(q.device.type, enabled=False):
            return self._centres(q.float())

    def _centres(self, q: torch.Tensor) -> torch.Tensor:
        lead = q.shape[:-1]
        pose = chain_poses(q.reshape(-1, q.shape[-1]), self.a, self.b, self.c, self.qidx, self.mount)  # (N, L, 4, 4)
        pose = pose[:, self.sphere_link]  # (N, S, 4, 4)
        centres = (pose[..., :3, :3] @ self.local[..., None])[..., 0] + pose[..., :3, 3]
        return centres.reshape(*lead, -1, 3)


def obstacle_tensors(scenes: list[str], max_obstacles: int = MAX_OBSTACLES) -> dict[str, torch.Tensor]:
    """Scene JSON strings (one per row) -> padded tensors: ``kind (R, O)`` (-1 padding), ``pos (R, O, 3)``,
    ``rot (R, O, 3, 3)`` (obstacle to base frame), ``size (R, O, 3)`` (box edges; radius, length, 0)."""
    from ..sim.scene import Scene

    r = len(scenes)
    kind = torch.full((r, max_obstacles), -1, dtype=torch.long)
    pos = torch.zeros(r, max_obstacles, 3)
    rot = torch.eye(3).repeat(r, max_obstacles, 1, 1)
    size = torch.zeros(r, max_obstacles, 3)
    for i, text in enumerate(scenes):
        obs = Scene.from_json(text if isinstance(text, str) else text.decode(), f"row {i} scene").obstacles
        if len(obs) > max_obstacles:
            raise ValueError(f"row {i}: {len(obs)} obstacles, the collision term holds {max_obstacles}")
        for o, ob in enumerate(obs):
            kind[i, o] = KIND_CODE[ob.kind]
            pos[i, o] = torch.as_tensor(ob.pos)
            rot[i, o] = torch.as_tensor(ob.rotation(), dtype=torch.float32)
            size[i, o, : len(ob.size)] = torch.as_tensor(ob.size)
    return {"kind": kind, "pos": pos, "rot": rot, "size": size}



def primitive_sdf(points: torch.Tensor, obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Exact signed distance of ``points (B, P, 3)`` to each obstacle of their row: ``(B, P, O)``
    (``obs`` tensors ``(B, O, ...)``; padding slots read far away)."""
    local = torch.einsum("bpoj,bojk->bpok", points[:, :, None, :] - obs["pos"][:, None], obs["rot"])  # R^T (p - t)
    size = obs["size"][:, None]  # (B, 1, O, 3)
    r, half = size[..., 0], size[..., 1] / 2
    sphere = local.norm(dim=-1) - r
    qb = local.abs() - size / 2
    box = qb.clamp_min(0).norm(dim=-1) + qb.amax(-1).clamp_max(0)
    zc = local[..., 2].clamp(-half, half)
    capsule = torch.stack([local[..., 0], local[..., 1], local[..., 2] - zc], -1).norm(dim=-1) - r
    dc = torch.stack([local[..., :2].norm(dim=-1) - r, local[..., 2].abs() - half], -1)
    cylinder = dc.clamp_min(0).norm(dim=-1) + dc.amax(-1).clamp_max(0)
    kind = obs["kind"][:, None].expand_as(sphere)
    out = torch.where(kind == 0, box, torch.where(kind == 1, sphere, torch.where(kind == 2, cylinder, capsule)))
    return torch.where(kind < 0, torch.full_like(out, _FAR), out)


def sphere_sdf(model: SphereModel, q: torch.Tensor, obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Per pose, the sphere model's smallest SDF to the row's obstacles: ``q (B, T, J) -> (B, T)``."""
    b, t = q.shape[:2]
    c = model(q)  # (B, T, S, 3)
    d = primitive_sdf(c.reshape(b, -1, 3), obs).amin(-1).reshape(b, t, -1) - model.radius
    return d.amin(-1)


def point_distance_cm(model: SphereModel, q: torch.Tensor, expert_centres: torch.Tensor,
                      per_row: bool = False) -> torch.Tensor:
    """Task-space point matching: the mean distance (cm) between the moving sphere centres along the
    chunk ``q (B, T, J)`` and ``expert_centres (B, T, S, 3)`` (``model`` of the expert's chunk), over
    everything or (``per_row``) per row ``(B,)``. The norm is smoothed by 1 mm so its gradient stays
    finite where the two coincide."""
    d = 100.0 * torch.sqrt(((model(q) - expert_centres) ** 2).sum(-1) + 1e-6)
    return d.mean(dim=(1, 2)) if per_row else d.mean()


def hold_endpoint(q: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
    """``q (B, k, J)`` with its offset from ``end (B, J)`` at the last step faded in linearly over the
    chunk and held out of the gradient: the path ends at ``end`` and a loss on it can bend the path,
    but gains nothing by moving the endpoint (stopping short)."""
    k = q.shape[1]
    s = torch.arange(1, k + 1, device=q.device, dtype=q.dtype)[None, :, None] / k
    return q - s * (q[:, -1:] - end[:, None]).detach()


def clearance_hinge(model: SphereModel, q: torch.Tensor, obs: dict[str, torch.Tensor], margin: float) -> torch.Tensor:
    """``relu(margin - smallest SDF)`` per pose in centimetres, averaged over the batch's poses: ``()``."""
    return (torch.relu(margin - sphere_sdf(model, q, obs)) * 100.0).mean()
