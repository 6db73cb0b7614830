"""Sensor poses from the joints, inside the network: torch forward kinematics of each sensor's link.

The ToF sensors ride on the arms, so an 8x8 depth image means little without where the sensor
is. The pose is exact and free at run time (forward kinematics of the current joints), so the
policy computes it itself from ``qpos`` and the ONNX contract (``qpos, goal, depth, valid, z ->
actions``) does not change.

Each sensor's chain from the base (``torso_link``) to its link is unrolled into
:data:`MAX_CHAIN` steps of the same Rodrigues form the runtime uses
(``armor_runtime.robot.model.RobotModel._fk_link_major``)::

    local_k(q) = A_k + sin(q_k) B_k + (1 - cos(q_k)) C_k        (4 x 4)
    T_sensor   = local_1 ... local_K  @  mount

with ``A`` the joint's fixed transform, ``B = [R0 K | 0]`` and ``C = [R0 K^2 | 0]`` for its axis
``K`` (zero for fixed joints), and padding steps equal to the identity. Joints that are not arm
joints (the head, for a camera on the head) read as 0, as the runtime's FK does without a head
state. The constants are buffers (saved in the checkpoint, exported as initialisers), shaped
only by the number of sensors, so a model is rebuilt from its config alone.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from armor_runtime.core.errors import InputError
from armor_runtime.core.geometry import rpy_to_matrix, skew
from armor_runtime.robot.model import ARM_JOINTS, RobotModel
from armor_runtime.sensors.constellation import Constellation
from armor_runtime.sensors.optics import pinhole_rays, tof_zone_rays

#: Longest base-to-sensor chain the buffers hold (the GR1T2's arm chains are at most 8 joints).
MAX_CHAIN = 10
#: Scale of sensor positions fed to the network (the arms reach about half a metre).
POSITION_SCALE_M = 0.5


def chain_constants(robot: RobotModel, constellation: Constellation) -> dict[str, np.ndarray]:
    """The unrolled chains: ``a, b, c (M, MAX_CHAIN, 4, 4)``, ``qidx (M, MAX_CHAIN)`` (14 = a
    constant zero), ``mount (M, 4, 4)``."""
    return link_chains(robot, [(s.link, s.rotation, s.position, f"sensor {s.id}") for s in constellation.sensors])


def link_chains(robot: RobotModel, frames) -> dict[str, np.ndarray]:
    """:func:`chain_constants` for any frames ``[(link, R (3, 3), t (3,), name), ...]`` fixed to links
    (a sensor's mount, a link's own frame for its collision spheres)."""
    urdf = robot.urdf
    by_child = {j.child: j for j in urdf.joints.values()}
    m = len(frames)
    a = np.tile(np.eye(4), (m, MAX_CHAIN, 1, 1))
    b = np.zeros((m, MAX_CHAIN, 4, 4))
    c = np.zeros((m, MAX_CHAIN, 4, 4))
    qidx = np.full((m, MAX_CHAIN), robot.n_joints, dtype=np.int64)
    mount = np.tile(np.eye(4), (m, 1, 1))
    arm = {name: k for k, name in enumerate(robot.joint_names)}
    for i, (link0, rot, pos, name) in enumerate(frames):
        chain, link = [], link0
        while link != urdf.root:
            j = by_child[link]
            chain.append(j)
            link = j.parent
        chain.reverse()
        if len(chain) > MAX_CHAIN:
            raise InputError(f"{name} on {link0}: chain of {len(chain)} joints exceeds {MAX_CHAIN}")
        for k, j in enumerate(chain):
            r0 = rpy_to_matrix(j.rpy)
            a[i, k, :3, :3], a[i, k, :3, 3] = r0, j.xyz
            if j.type in ("revolute", "continuous") and j.name in arm:
                kk = skew(j.axis)
                b[i, k, :3, :3] = r0 @ kk
                c[i, k, :3, :3] = r0 @ kk @ kk
                qidx[i, k] = arm[j.name]
            elif j.type == "prismatic":
                raise InputError(f"{name}: prismatic joint {j.name!r} in its chain is not supported")
        mount[i, :3, :3], mount[i, :3, 3] = rot, pos
    return {"a": a, "b": b, "c": c, "qidx": qidx, "mount": mount}


def straight_line(qpos: torch.Tensor, goal: torch.Tensor, k: int) -> torch.Tensor:
    """The ``k`` poses after ``qpos (B, J)`` on the straight joint-space line to ``goal``, the last at
    the goal: ``(B, k, J)`` (the torch twin of ``gates.straight``, for graphs and batches of tensors)."""
    s = torch.arange(1, k + 1, dtype=qpos.dtype, device=qpos.device)[None, :, None] / k
    return qpos[:, None] + s * (goal - qpos)[:, None]


def chain_poses(qpos: torch.Tensor, a, b, c, qidx, mount) -> torch.Tensor:
    """Frames of :func:`link_chains` at ``qpos (B, J)``: ``(B, M, 4, 4)`` in the base frame."""
    q = torch.cat([qpos, torch.zeros_like(qpos[:, :1])], dim=1)  # (B, J + 1): the last slot is 0
    ang = q[:, qidx]  # (B, M, K)
    s, c1 = torch.sin(ang)[..., None, None], (1.0 - torch.cos(ang))[..., None, None]
    local = a + s * b + c1 * c  # (B, M, K, 4, 4)
    pose = local[:, :, 0]
    for k in range(1, local.shape[2]):
        pose = pose @ local[:, :, k]
    return pose @ mount


def zone_rays(constellation: Constellation, image_hw: tuple[int, int]) -> np.ndarray:
    """Rays (z = 1) of the policy's image pixels ``(H*W, 3)``: the ToF zone order, or a pinhole
    at the policy's (downsampled) image size with the camera's field of view."""
    o = constellation.uniform_optics
    h, w = image_hw
    if o.kind == "tof":
        if (o.height, o.width) != (h, w):
            raise InputError(f"{constellation.path}: {o.width}x{o.height} zones, but the policy images are {w}x{h}")
        return tof_zone_rays(o.width, o.fov_deg[0])
    return pinhole_rays(w, h, *o.fov_deg)


class SensorKinematics(nn.Module):
    """``qpos (B, 14) -> R (B, M, 3, 3), t (B, M, 3)``: sensor frames in the base frame."""

    def __init__(self, n_sensors: int, image_hw: tuple[int, int]):
        super().__init__()
        m = n_sensors
        eye = torch.eye(4)
        self.register_buffer("a", eye.repeat(m, MAX_CHAIN, 1, 1))
        self.register_buffer("b", torch.zeros(m, MAX_CHAIN, 4, 4))
        self.register_buffer("c", torch.zeros(m, MAX_CHAIN, 4, 4))
        self.register_buffer("qidx", torch.full((m, MAX_CHAIN), len(ARM_JOINTS), dtype=torch.long))
        self.register_buffer("mount", eye.repeat(m, 1, 1))
        self.register_buffer("rays", torch.zeros(image_hw[0] * image_hw[1], 3))
        #: 1 once set_from() has filled the buffers; a model exported without them is refused.
        self.register_buffer("ready", torch.zeros(()))

    def set_from(self, robot: RobotModel, constellation: Constellation, image_hw: tuple[int, int]) -> None:
        if len(constellation) != self.a.shape[0]:
            raise InputError(f"{constellation.path}: {len(constellation)} sensors, the policy has {self.a.shape[0]}")
        k = chain_constants(robot, constellation)
        with torch.no_grad():
            for name in ("a", "b", "c", "mount"):
                getattr(self, name).copy_(torch.as_tensor(k[name], dtype=torch.float32))
            self.qidx.copy_(torch.as_tensor(k["qidx"]))
            self.rays.copy_(torch.as_tensor(zone_rays(constellation, image_hw), dtype=torch.float32))
            self.ready.fill_(1.0)

    def forward(self, qpos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        pose = chain_poses(qpos, self.a, self.b, self.c, self.qidx, self.mount)
        return pose[..., :3, :3], pose[..., :3, 3]

    def pose_features(self, rot: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
        """``(B, M, 9)``: position / 0.5 m, the optical axis and the image x axis in the base frame."""
        return torch.cat([trans / POSITION_SCALE_M, rot[..., :, 2], rot[..., :, 0]], dim=-1)

    def points(self, depth: torch.Tensor, rot: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
        """Pixels to base-frame points: ``depth (B, M, H, W)`` m -> ``(B, M, 3, H, W)`` m."""
        b, m, h, w = depth.shape
        p = depth.reshape(b, m, h * w, 1) * self.rays  # (B, M, Z, 3), sensor frame
        world = p @ rot.transpose(-1, -2) + trans[:, :, None, :]
        return world.transpose(-1, -2).reshape(b, m, 3, h, w)
