"""The robot model: joint order, frames, limits, collision spheres and batched forward kinematics.

The robot's names (joint groups, base and hand links, its files) are data: its
``robots/<name>/robot.toml`` (:mod:`armor_runtime.robot.spec`); this module turns a URDF named
by one into batched kinematics. The module-level names below are the shipped robot's.

Conventions, written once here and imported everywhere else:

- **Base frame** is the robot file's ``base_link``, ``torso_link`` of the Fourier GR1T2
  (x forward, y to the robot's left, z up). The waist and legs are held fixed, so the pelvis
  and thigh housings are rigid bodies in this frame. Everything ARMOR outputs (point clouds,
  sphere centres, sensor poses, hand positions) is in this frame.
- **Joint order** is :data:`ARM_JOINTS` (``model.joint_names``): the arms in the robot file's
  order, each base to hand; for the GR1T2 the left arm then the right arm, each shoulder to
  wrist (shoulder pitch, roll, yaw, elbow pitch, wrist yaw, roll, pitch), 14 joints. Every
  array of joint values in the project, on the wire, in datasets and in ONNX models, uses it. The
  robot's own software orders joints differently (legs, waist and head first), so joint
  states are always mapped by name (:meth:`RobotModel.index_of`).
- **Units**: metres, radians, seconds.
- **Poses** are ``(R, t)`` with ``p_base = R @ p_link + t`` (see ``core/geometry.py``).
- **Sensor frames** (constellation) use the camera convention: z along the optical axis,
  x to the right and y down in the image.

The sphere model (``robots/<name>/*_spheres.toml``) is generated from the URDF's collision
primitives by ``armor robot fit-spheres``; the loader refuses a sphere file that was fitted to other
primitives than the URDF now holds.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from armor_runtime.core.errors import ContractError, InputError
from armor_runtime.core.geometry import rpy_to_matrix, skew
from armor_runtime.core.tomlio import load_toml
from armor_runtime.robot.spec import ROBOT_FILE, RobotSpec, load_robot_spec
from armor_runtime.robot.urdf import Urdf, load_urdf

ROBOTS_DIR = Path(str(resources.files("armor_runtime") / "robots"))
#: The shipped robot (Fourier GR1T2, upper body), read from its description file.
SHIPPED_ROBOT: RobotSpec = load_robot_spec(ROBOTS_DIR / "gr1t2" / ROBOT_FILE)

# The shipped robot's names, for callers that have no model at hand. All of them are read from
# ``robots/gr1t2/robot.toml``; a model loaded from another robot file has its own
# (``model.joint_names``, ``model.hand_links``, ``model.base_link``, ``model.n_joints``).
ARM_SIDES: tuple[str, ...] = SHIPPED_ROBOT.sides
#: The arm joints in ARMOR's one joint order (left arm first, shoulder to wrist).
ARM_JOINTS: tuple[str, ...] = SHIPPED_ROBOT.arm_joints
#: The arm-joint count: the length of every joint vector (``len(ARM_JOINTS)``).
N_ARM_JOINTS: int = SHIPPED_ROBOT.n_joints
HEAD_JOINTS: tuple[str, ...] = SHIPPED_ROBOT.head_joints
BASE_LINK: str = SHIPPED_ROBOT.base_link
#: The hand point used for goals and success (the hand flange, ``*_end_effector_link``).
HAND_LINKS: tuple[str, ...] = SHIPPED_ROBOT.hand_links

DATA_DIR = SHIPPED_ROBOT.folder
DEFAULT_URDF = SHIPPED_ROBOT.urdf
DEFAULT_SPHERES = SHIPPED_ROBOT.spheres


@dataclass(frozen=True)
class SphereSet:
    """Spheres attached to links. ``link: (S,) int``, ``center: (S, 3)`` in the link frame, ``radius: (S,)``."""

    link: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    source: tuple[str, ...]  # "link/primitive-index" each sphere was fitted to


def collision_digest(urdf: Urdf) -> str:
    """Hash of the URDF's collision primitives: what a sphere fit must have been made from."""
    prims = [
        [name, p.kind, list(p.xyz), list(p.rpy), list(p.dims)]
        for name, link in sorted(urdf.links.items())
        for p in link.collisions
    ]
    return hashlib.sha256(json.dumps(prims, sort_keys=True).encode()).hexdigest()[:16]


class RobotModel:
    """Kinematic tree of the arms with joint limits and the sphere collision model.

    Build with :meth:`load`. FK is batched over any leading shape and vectorised over links
    level by level in the tree, so ``forward_kinematics(q: (N, T, 14))`` costs a few numpy
    calls per tree level rather than a Python loop over samples.
    """

    def __init__(self, urdf: Urdf, spheres: SphereSet | None, urdf_path: Path, spheres_path: Path | None,
                 spec: RobotSpec = SHIPPED_ROBOT):
        self.urdf = urdf
        self.urdf_path = urdf_path
        self.spheres_path = spheres_path
        self.spec = spec
        self.base_link = urdf.root
        if urdf.root != spec.base_link:
            raise InputError(f"{urdf_path}: root link is {urdf.root!r}; the base frame in {spec.path.name} "
                             f"(robot.base_link) is {spec.base_link!r}")
        for j in spec.arm_joints:
            if j not in urdf.joints or urdf.joints[j].type not in ("revolute", "continuous"):
                raise InputError(f"{urdf_path}: arm joint {j!r} is missing or not revolute (arms of {spec.path})")
        #: The arm joints in this robot's joint order; every joint vector has ``n_joints`` values.
        self.joint_names: tuple[str, ...] = spec.arm_joints
        self.n_joints: int = spec.n_joints
        self.sides: tuple[str, ...] = spec.sides
        self.head_joint_names = tuple(j for j in spec.head_joints if j in urdf.joints)
        actuated = self.joint_names + self.head_joint_names
        self._build_tree(actuated)
        for h in spec.hand_links:
            if h not in self._link_index:
                raise InputError(f"{urdf_path}: hand link {h!r} is not a link of the URDF (arms of {spec.path})")
        #: The hand points (one link per arm, in arm order) goals and success are measured at.
        self.hand_links: tuple[str, ...] = spec.hand_links
        js = [urdf.joints[j] for j in self.joint_names]
        self.lower = np.array([j.lower for j in js])
        self.upper = np.array([j.upper for j in js])
        self.velocity_limit = np.array([j.velocity for j in js])
        self.spheres = spheres

    # -- construction -----------------------------------------------------------------
    @classmethod
    def load(cls, urdf_path: str | Path = DEFAULT_URDF, spheres_path: str | Path | None = DEFAULT_SPHERES,
             spec: RobotSpec = SHIPPED_ROBOT):
        """A model from a URDF and a sphere file, named by ``spec`` (the shipped robot by default)."""
        urdf_path = Path(urdf_path)
        urdf = load_urdf(urdf_path)
        model = cls(urdf, None, urdf_path, None, spec)
        if spheres_path is not None:
            model.spheres = model._load_spheres(Path(spheres_path))
            model.spheres_path = Path(spheres_path)
        return model

    @classmethod
    def from_config(cls, table) -> RobotModel:
        """The model ``[robot]`` names: its ``folder`` (a robot folder or its ``robot.toml``; empty:
        the shipped GR1T2), with ``urdf`` and ``spheres`` replacing that folder's files when set."""
        spec = load_robot_spec(table.folder) if table.folder else SHIPPED_ROBOT
        return cls.load(table.urdf or spec.urdf, table.spheres or spec.spheres, spec)

    @classmethod
    def from_robot(cls, robot: str | Path | RobotSpec, spheres: bool = True) -> RobotModel:
        """The model a robot folder (or its ``robot.toml``) describes: its URDF, spheres and names."""
        spec = robot if isinstance(robot, RobotSpec) else load_robot_spec(robot)
        return cls.load(spec.urdf, spec.spheres if spheres else None, spec)

    def _build_tree(self, actuated):
        urdf = self.urdf
        by_child = {j.child: j for j in urdf.joints.values()}
        order = [urdf.root]
        kids: dict[str, list[str]] = {}
        for j in urdf.joints.values():
            kids.setdefault(j.parent, []).append(j.child)
        i = 0
        while i < len(order):  # breadth-first: parents always precede children
            order.extend(sorted(kids.get(order[i], [])))
            i += 1
        self.link_names = tuple(order)
        self._link_index = {n: k for k, n in enumerate(order)}
        n = len(order)
        self.parent = np.full(n, -1)
        self.depth = np.zeros(n, dtype=int)
        self._qidx = np.full(n, len(actuated))  # index into [q, 0]; the extra slot is a constant 0
        self._a = np.tile(np.eye(3), (n, 1, 1))
        self._b = np.zeros((n, 3, 3))
        self._c = np.zeros((n, 3, 3))
        self._t = np.zeros((n, 3))
        self._prismatic_axis = np.zeros((n, 3))
        act = {name: k for k, name in enumerate(actuated)}
        for k, name in enumerate(order[1:], start=1):
            j = by_child[name]
            self.parent[k] = self._link_index[j.parent]
            self.depth[k] = self.depth[self.parent[k]] + 1
            r0 = rpy_to_matrix(j.rpy)
            self._t[k] = j.xyz
            self._a[k] = r0
            if j.type in ("revolute", "continuous"):
                kk = skew(j.axis)
                self._b[k] = r0 @ kk
                self._c[k] = r0 @ kk @ kk
            elif j.type == "prismatic":
                self._prismatic_axis[k] = r0 @ np.asarray(j.axis)
            if j.type != "fixed":
                if j.name not in act:
                    raise InputError(f"{self.urdf_path}: joint {j.name!r} is movable but not an arm or head "
                                     f"joint of {self.spec.path}")
                self._qidx[k] = act[j.name]
        self._levels = [np.flatnonzero(self.depth == d) for d in range(1, self.depth.max() + 1)]
        self._n_actuated = len(actuated)
        self._prepare_fast_paths()

    def _load_spheres(self, path: Path) -> SphereSet:
        doc = load_toml(path)
        meta = doc.get("meta", {})
        digest = collision_digest(self.urdf)
        if meta.get("collision_digest") != digest:
            raise InputError(
                f"{path}: sphere fit was made for collision primitives {meta.get('collision_digest')!r} but "
                f"{self.urdf_path.name} now has {digest!r}; run 'armor robot fit-spheres'"
            )
        rows = doc.get("sphere", [])
        if not rows:
            raise InputError(f"{path}: no [[sphere]] entries")
        link, center, radius, source = [], [], [], []
        for i, s in enumerate(rows):
            where = f"{path}: sphere {i}"
            if s.get("link") not in self._link_index:
                raise InputError(f"{where}: unknown link {s.get('link')!r}")
            c = s.get("center")
            r = s.get("radius")
            if not (isinstance(c, list) and len(c) == 3) or not isinstance(r, (int, float)) or r <= 0:
                raise InputError(f"{where}: needs center = [x, y, z] and radius > 0")
            link.append(self._link_index[s["link"]])
            center.append(c)
            radius.append(float(r))
            source.append(str(s.get("source", "")))
        return SphereSet(np.array(link), np.array(center, float), np.array(radius), tuple(source))

    # -- lookups ------------------------------------------------------------------------
    def link_index(self, name: str) -> int:
        try:
            return self._link_index[name]
        except KeyError:
            raise InputError(f"unknown link {name!r} (the robot has {', '.join(self.link_names)})") from None

    def index_of(self, joint_names) -> np.ndarray:
        """Map an external joint-name list to ARMOR indices: ``q_armor = q_ext[model.index_of(names)]``."""
        names = list(joint_names)
        missing = [j for j in self.joint_names if j not in names]
        if missing:
            raise InputError(f"joint list lacks {', '.join(missing)}")
        return np.array([names.index(j) for j in self.joint_names])

    def moving_links(self, head: bool = False) -> np.ndarray:
        """``(L,) bool``: the links whose pose the arm joints (with ``head``, the head joints too)
        can change; the others are rigid in the base frame (torso, pelvis, thighs)."""
        return (self._moving_head if head else self._moving_arms)["mask"].copy()

    def joint_of_link(self, link: str | int) -> str | None:
        """The movable joint between a link and its parent (None for a fixed joint or the root)."""
        k = link if isinstance(link, (int, np.integer)) else self.link_index(link)
        slot = int(self._qidx[k])
        names = self.joint_names + self.head_joint_names
        return names[slot] if slot < len(names) else None

    # -- kinematics ---------------------------------------------------------------------
    def forward_kinematics(self, q, head=None):
        """Poses of every link in the base frame.

        ``q: (..., n_joints)`` arm joints in :attr:`joint_names` order (``(..., 14)`` for the
        GR1T2); ``head: (..., 3)`` or None (zero).
        Returns ``R: (..., L, 3, 3)`` and ``t: (..., L, 3)`` with L = ``len(link_names)`` (views
        of link-major arrays: index them, do not assume contiguity).
        """
        q = np.asarray(q, dtype=float)
        n = self.n_joints
        if q.shape[-1:] != (n,):
            raise ValueError(f"q must have shape (..., {n}), got {q.shape}")
        lead = q.shape[:-1]
        flat_head = None if head is None else np.reshape(head, (-1, len(self.head_joint_names)))
        pose = self._fk_link_major(q.reshape(-1, n), flat_head)
        pose = np.moveaxis(pose, 0, 1).reshape(lead + (len(self.link_names), 3, 4))
        return pose[..., :3], pose[..., 3]

    def fk_tables(self):
        """The arm FK as flat arrays, for a compiled FK (planning/costkernel.py) to compute what
        :meth:`forward_kinematics` does (head at zero): per link its parent, its joint's slot in
        ``q`` (``n_joints`` or more: none, angle 0), its local-transform basis ``(L, 4, 16)``
        (``A + sin(q) B + (1 - cos(q)) C + q P``), its zero-pose ``[R | t] (L, 3, 4)``, and the
        links the arm joints move, parents first."""
        return {"parent": self.parent.astype(np.int64), "slot": self._qidx.astype(np.int64),
                "basis": np.ascontiguousarray(self._local_basis, np.float64),
                "zero": np.ascontiguousarray(self._zero_pose, np.float64),
                "order": self._moving_arms["links"].astype(np.int64)}

    def _fk_link_major(self, q, head):
        """FK on a flat batch, link axis first: ``q (B, 14) -> [R | t] (L, B, 3, 4)``.

        Links whose pose no given joint can change (torso, pelvis, thighs; the head when
        ``head`` is None) are copied from a cached zero-pose solution; the others are
        computed one tree level at a time, all links of a level in one 3x4 @ 4x4 matmul
        (rotation and translation together).
        """
        b = len(q)
        moving = self._moving_head if head is not None else self._moving_arms
        full = np.zeros((b, self._n_actuated + 1))
        n = self.n_joints
        full[:, :n] = q
        if head is not None:
            full[:, n : n + len(self.head_joint_names)] = head
        pose = np.empty((len(self.link_names), b, 3, 4))
        const = ~moving["mask"]
        pose[const] = self._zero_pose[const][:, None]
        idx = moving["links"]
        ang = full[:, self._qidx[idx]].T  # (Lm, B)
        # local transform = A + sin(q) B + (1 - cos(q)) C + q P (Rodrigues, prismatic), as one
        # batched matmul of the coefficients against the stacked constant matrices
        coef = np.stack([np.ones_like(ang), np.sin(ang), 1.0 - np.cos(ang), ang], axis=-1)
        local = (coef @ self._local_basis[idx]).reshape(len(idx), b, 4, 4)
        for lvl, pos in moving["levels"]:
            pose[lvl] = pose[self.parent[lvl]] @ local[pos]
        return pose

    def _prepare_fast_paths(self) -> None:
        n = len(self.link_names)
        basis = np.zeros((n, 4, 4, 4))  # (link, coefficient, 4, 4)
        basis[:, 0, :3, :3] = self._a
        basis[:, 0, :3, 3] = self._t
        basis[:, 0, 3, 3] = 1.0
        basis[:, 1, :3, :3] = self._b
        basis[:, 2, :3, :3] = self._c
        basis[:, 3, :3, 3] = self._prismatic_axis
        self._local_basis = basis.reshape(n, 4, 16)
        self._zero_rot = np.tile(np.eye(3), (n, 1, 1))
        self._zero_trans = np.zeros((n, 3))
        for lvl in self._levels:  # zero-pose solution, used for links no joint moves
            par = self.parent[lvl]
            self._zero_rot[lvl] = self._zero_rot[par] @ self._a[lvl]
            self._zero_trans[lvl] = self._zero_trans[par] + np.einsum("lij,lj->li", self._zero_rot[par], self._t[lvl])

        def plan(joint_slots):
            mask = np.zeros(n, dtype=bool)
            for k in range(1, n):
                mask[k] = mask[self.parent[k]] or self._qidx[k] in joint_slots
            links = np.flatnonzero(mask)
            pos_of = {link: i for i, link in enumerate(links)}
            levels = []
            for lvl in self._levels:
                lv = lvl[mask[lvl]]
                if len(lv):
                    levels.append((lv, np.array([pos_of[k] for k in lv])))
            return {"mask": mask, "links": links, "levels": levels}

        self._zero_pose = np.concatenate([self._zero_rot, self._zero_trans[..., None]], axis=-1)
        self._moving_arms = plan(set(range(self.n_joints)))
        self._moving_head = plan(set(range(self._n_actuated)))

    def link_poses(self, q, head=None) -> np.ndarray:
        """``(..., 14) -> (..., L, 4, 4)`` homogeneous link poses (for printing and cross-checks)."""
        from armor_runtime.core.geometry import homogeneous

        return homogeneous(*self.forward_kinematics(q, head))

    def frames(self, q, link_idx, r_mount, t_mount, head=None, fk=None):
        """Poses of frames fixed on links (sensor mounts, hand points).

        ``link_idx: (M,)``, ``r_mount: (M, 3, 3)``, ``t_mount: (M, 3)`` in the link frame.
        Returns ``R: (..., M, 3, 3)``, ``t: (..., M, 3)`` in the base frame. Pass ``fk`` to
        reuse a forward-kinematics result.
        """
        rot, trans = fk if fk is not None else self.forward_kinematics(q, head)
        rl = rot[..., link_idx, :, :]
        return rl @ r_mount, trans[..., link_idx, :] + np.einsum("...mij,mj->...mi", rl, t_mount)

    def sphere_centers(self, q, head=None, fk=None) -> np.ndarray:
        """Centres of every collision sphere in the base frame: ``(..., 14) -> (..., S, 3)``."""
        if self.spheres is None:
            raise ContractError("this robot model was loaded without a sphere file")
        sp = self.spheres
        if fk is not None:
            rot, trans = fk
            return trans[..., sp.link, :] + np.einsum("...sij,sj->...si", rot[..., sp.link, :, :], sp.center)
        q = np.asarray(q, dtype=float)
        flat_head = None if head is None else np.reshape(head, (-1, len(self.head_joint_names)))
        pose = self._fk_link_major(q.reshape(-1, self.n_joints), flat_head)
        plan = self._sphere_plan(flat_head is not None)
        b = pose.shape[1]
        out = np.empty((b, len(sp.radius), 3))
        out[:, plan["const_idx"]] = plan["const_world"]
        # per moving link: [R | t] (B*3, 4) @ homogeneous centres (4, k), all links in one batched GEMM
        u = len(plan["links"])
        world = (pose[plan["links"]].reshape(u, b * 3, 4) @ plan["homog"]).reshape(u, b, 3, -1)
        out[:, plan["out_idx"]] = world.transpose(1, 0, 3, 2)[:, plan["sel_u"], plan["sel_k"]]
        return out.reshape(q.shape[:-1] + (len(sp.radius), 3))

    def _sphere_plan(self, with_head: bool) -> dict:
        key = "head" if with_head else "arms"
        cache = self.__dict__.setdefault("_sphere_plans", {})
        if key in cache:
            return cache[key]
        sp = self.spheres
        mask = (self._moving_head if with_head else self._moving_arms)["mask"]
        moving = mask[sp.link]
        const_idx = np.flatnonzero(~moving)
        zr, zt = self._zero_rot[sp.link[const_idx]], self._zero_trans[sp.link[const_idx]]
        const_world = np.einsum("sij,sj->si", zr, sp.center[const_idx]) + zt
        links = np.unique(sp.link[moving])
        members = [np.flatnonzero((sp.link == link) & moving) for link in links]
        kmax = max(len(m) for m in members)
        homog = np.zeros((len(links), 4, kmax))
        sel_u, sel_k, out_idx = [], [], []
        for u, m in enumerate(members):
            homog[u, :3, : len(m)] = sp.center[m].T
            homog[u, 3, : len(m)] = 1.0
            sel_u += [u] * len(m)
            sel_k += list(range(len(m)))
            out_idx += list(m)
        cache[key] = {"const_idx": const_idx, "const_world": const_world, "links": links, "homog": homog,
                      "sel_u": np.array(sel_u), "sel_k": np.array(sel_k), "out_idx": np.array(out_idx)}
        return cache[key]

    def hand_positions(self, q, fk=None) -> np.ndarray:
        """Left and right hand points (``*_end_effector_link`` origins): ``(..., 14) -> (..., 2, 3)``."""
        _, trans = fk if fk is not None else self.forward_kinematics(q)
        return trans[..., [self.link_index(h) for h in self.hand_links], :]

    def clip(self, q) -> np.ndarray:
        """Clamp joint vectors to the URDF position limits."""
        return np.clip(q, self.lower, self.upper)

    # -- identity -----------------------------------------------------------------------
    def canonical(self) -> dict:
        """Everything that defines the model's behaviour, in a stable JSON-able form (for hashing)."""
        joints = {
            n: [j.type, j.parent, j.child, list(j.xyz), list(j.rpy), list(j.axis), j.lower, j.upper, j.velocity]
            for n, j in sorted(self.urdf.joints.items())
        }
        sp = self.spheres
        spheres = []
        if sp is not None:
            spheres = [[self.link_names[li], c.tolist(), float(r)] for li, c, r in zip(sp.link, sp.center, sp.radius)]
        return {"joints": joints, "collision": collision_digest(self.urdf), "spheres": spheres}
