"""The paper's three expert strategies: collision avoidance, emergency stop and free motion.

Each sample starts at a pose ``q0`` of a human motion; its goal is the motion's pose one
second (``chunk`` control steps) ahead, and the expert action chunk is ``(chunk, 14)``
absolute joint targets at the control rate.

Generator v5 measures every clearance with the kit's one rule (``armor_runtime.robot.clearance``):
the runtime's sphere model at every pose the arm passes through (the control steps densified,
from the start pose) against the obstacles' exact signed distance. An expert is accepted only if
it is clear by ``clearance_min`` = the runtime's margin (2 cm) plus the sensor-noise allowance
(:data:`NOISE_ALLOWANCE_M`, ``docs/simulation.md``), so the runtime, which checks the same rule
against the perceived cloud, admits what the data teach. MuJoCo is used for self-collision
and the sensors, not for these distances (v4 certified clearance on MuJoCo's URDF geometry,
which the spheres over-cover by up to 2 cm: the runtime admitted 31 % of v4's avoidance experts).

- **Collision avoidance** (``AVOIDANCE``): the expert is the motion itself or a planned
  detour. Obstacles are placed tightly around the volume the robot sweeps during that second:
  each obstacle is pushed along a random direction until its distance to the swept sphere
  model is a target clearance drawn from ``[clearance_min, clearance_max]`` (4-7 cm by
  default: clear by the margin and allowance, and within 3 cm beyond that). The sample is
  kept only if every obstacle ends within that band.
- **Emergency stop** (``ESTOP``): an obstacle contains the goal pose's hand point (the hand
  that moves farther); the current pose is at least ``estop_margin + 2 cm`` away from it.
  The expert follows the motion toward the goal, brakes with a constant deceleration
  (``brake_steps``, 0.2 s) and comes to rest at the last pose of the motion whose distance
  to the obstacle is still at least ``estop_margin`` (``clearance_min``), then holds it; the
  executed stop must keep that margin. Both arms stop:
  it is an emergency stop of the robot, not of one hand.
- **Free motion** (``FREE``): no obstacles; the expert interpolates linearly in joint space
  from ``q0`` to the goal over the chunk.

Everything random comes from the generator passed in, so a sample is rebuilt from its
seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armor_runtime.robot import clearance as rule

from ..motions import CONTROL_RATE_HZ
from ..strategies import AVOIDANCE, ESTOP, FREE
from .scene import Obstacle, Scene
from .simulator import Simulator

#: How far a perceived point may lie from the true surface (m): the p95 of ``|SDF|`` of the runtime's
#: perceived ToF points within 0.2 m of the robot to the scenes' true primitives, 1.6 cm over
#: generator scenes (``armor-train stats``, "perceived points off the surface"), rounded up to 5 mm
#: (docs/simulation.md, "Generator v5"). The D435 rig's is 0.3 cm: the ToF rig decides.
NOISE_ALLOWANCE_M = 0.02
#: Experts keep the runtime's margin plus the allowance from every obstacle ...
CLEARANCE_MIN_M = rule.MARGIN_M + NOISE_ALLOWANCE_M
#: ... and the scene stays tight: every obstacle within this much more.
TIGHT_M = 0.03


def detour_profile(chunk: int) -> np.ndarray:
    """``16 s^2 (1 - s)^2`` at the chunk's ``chunk + 1`` poses ``(chunk + 1, 1)``: a planned detour's shape,
    1 at mid-chunk, with zero offset and speed at both ends (the start pose and the goal stay put)."""
    s = np.linspace(0.0, 1.0, chunk + 1)[:, None]
    return 16 * s**2 * (1 - s) ** 2


def detour_library(n: int, size: tuple[float, float], seed: int = 0, n_joints: int = 14) -> np.ndarray:
    """``(n, n_joints)`` fixed mid-chunk offsets of :func:`detour_offset` (a third on the left arm, a third
    on the right, a third on both), the same for every scene: the set ``avoidance_choice="least"``
    picks from and ``armor-train stats --ambiguity-rows`` checks."""
    rng = np.random.default_rng(seed)
    choices = ([0], [1], [0, 1])
    return np.stack([detour_offset(choices[i % 3], size, rng, n_joints) for i in range(n)])


def detour_offset(arms, size: tuple[float, float], rng, n_joints: int = 14) -> np.ndarray:
    """A detour's mid-chunk offset ``(n_joints,)`` rad: for each arm in ``arms`` (0 left, 1 right), a random
    direction over its first four joints (shoulder and elbow: the ones that move the arm's bulk) with a
    size drawn from ``size``."""
    delta = np.zeros(n_joints)
    for arm in arms:
        u = rng.standard_normal(4)
        delta[7 * arm: 7 * arm + 4] = u / np.linalg.norm(u) * rng.uniform(*size)
    return delta


@dataclass(frozen=True)
class ExpertConfig:
    chunk: int = 15
    substeps: int = rule.SUBSTEPS  # poses checked per control step along the expert path (the clearance rule's)
    clearance_min: float = CLEARANCE_MIN_M  # sphere-model clearance every expert keeps from every obstacle
    clearance_max: float = CLEARANCE_MIN_M + TIGHT_M  # and every obstacle comes at least this close
    min_obstacles: int = 2  # around the path (clutter and context), besides any blocker
    max_obstacles: int = 8  # in all, blocker included
    estop_margin: float = CLEARANCE_MIN_M
    brake_steps: float = 3.0  # e-stop deceleration from the motion's pace to rest, in control steps (0.2 s)
    min_hand_travel: float = 0.08  # e-stop windows need the hand to move toward the obstacle
    box_edge: tuple[float, float] = (0.05, 0.40)
    sphere_radius: tuple[float, float] = (0.03, 0.15)
    rod_radius: tuple[float, float] = (0.02, 0.10)
    rod_length: tuple[float, float] = (0.10, 0.60)
    blocked_share: float = 0.95  # avoidance scenes with an obstacle across the straight joint-space line
    multimodal_share: float = 0.6  # blocked scenes that look for several expert paths
    max_modes: int = 3
    detour: tuple[float, float] = (0.3, 0.8)  # rad, size of a planned detour's mid-chunk offset
    detour_candidates: int = 2  # random detour directions, each tried both ways
    blocker_radius: tuple[float, float] = (0.02, 0.12)
    context_share: float = 0.5  # scenes with a table top, shelf, cabinet wall or post
    speed_limit: float = 1.0  # expert chunks stay within this fraction of the URDF velocity limits
    #: What an avoidance expert bends: "motion", the human motion's own window (the paper's experts, whose
    #: path between start and goal no observation carries), or "line", the straight joint-space line
    #: between the window's ends (the free-motion expert's path), so that only the scene, through the
    #: detour that clears its blocker, sets how the expert leaves the line.
    avoidance_path: str = "motion"
    #: Which clear path an avoidance expert takes: "random", whichever of the random candidates the
    #: blocker was placed to let through (the default), or "least", once the scene is built, the clear
    #: and feasible detour of :func:`detour_library` (``least_library`` of them) that moves least, the
    #: path itself first: an expert that is a function of the start, the goal and the scene.
    avoidance_choice: str = "random"
    least_library: int = 96

    #: Fields added after generator v5 that a run's stored config holds only when they differ from their
    #: default: a default run's file stays byte-identical to v5's, and older shards still resume.
    LATER_FIELDS = ("avoidance_path", "avoidance_choice", "least_library")

    def __post_init__(self):
        if self.avoidance_path not in ("motion", "line"):
            raise ValueError(f"avoidance_path must be 'motion' or 'line', got {self.avoidance_path!r}")
        if self.avoidance_choice not in ("random", "least"):
            raise ValueError(f"avoidance_choice must be 'random' or 'least', got {self.avoidance_choice!r}")
        if not isinstance(self.least_library, int) or self.least_library < 1:
            raise ValueError(f"least_library must be a positive integer, got {self.least_library!r}")
        if not 0 < self.clearance_min < self.clearance_max:
            raise ValueError("need 0 < clearance_min < clearance_max")
        if self.chunk < 1 or self.substeps < 1 or self.max_obstacles < 1:
            raise ValueError("chunk, substeps and max_obstacles must be positive")


@dataclass(frozen=True)
class ExpertSample:
    strategy: int
    qpos: np.ndarray  # (14,)
    goal: np.ndarray  # (14,)
    actions: np.ndarray  # (chunk, 14)
    scene: Scene
    clearance: float  # min robot-obstacle distance along the expert path (inf without obstacles)
    alternatives: tuple = ()  # further clear expert chunks ``(chunk, 14)`` for the same scene (multimodal)
    alt_clearance: tuple = ()  # their clearances
    straight_clearance: float = float("inf")  # min distance along the straight joint-space line (< 0: collides)
    blocker: int = -1  # index in the scene of the obstacle placed across the straight line, -1 none


densify = rule.densify  # the clearance rule's interpolation between control poses (datagen, evaluation)


def swept_gaps(robot, obstacles, q_path: np.ndarray, substeps: int) -> np.ndarray:
    """The clearance rule's distance of each obstacle to the sphere model swept along ``q_path (T, 14)``
    (start pose first, densified): ``(T', O)`` per densified pose and obstacle, metres. A batch of paths
    ``(L, T, 14)`` gives ``(L, T', O)`` in one forward-kinematics pass."""
    q_path = np.asarray(q_path, float)
    if q_path.ndim == 3:
        poses = np.stack([densify(p, substeps) for p in q_path])
        gaps = rule.sphere_gaps(robot, poses.reshape(-1, poses.shape[-1]), [o.signed_distance for o in obstacles])
        return gaps.reshape(len(q_path), poses.shape[1], -1)
    return rule.sphere_gaps(robot, densify(q_path, substeps), [o.signed_distance for o in obstacles])


_ESTOP_TOLERANCE_M = 0.005  # how far an executed e-stop may fall short of estop_margin (between samples)


def brake_profile(n: int, substeps: int, u_stop: float, brake_steps: float) -> np.ndarray:
    """Path parameter (in dense-pose units) at control steps ``1..n`` for an emergency stop.

    The expert keeps the motion's pace (``substeps`` dense poses per step) and then brakes
    with a constant deceleration over ``brake_steps`` steps so that it comes to rest exactly
    at ``u_stop`` (sooner and harder if ``u_stop`` is too close for that). Never exceeds
    ``u_stop``. ``-> (n,)``.
    """
    v0 = float(substeps)
    dur = min(brake_steps, 2.0 * u_stop / v0)  # braking from v0 to 0 in dur steps covers v0 * dur / 2
    t_brake = (u_stop - v0 * dur / 2) / v0
    t = np.arange(1, n + 1, dtype=float)
    tau = np.clip(t - t_brake, 0.0, dur)
    u = np.where(t <= t_brake, v0 * t, v0 * t_brake + v0 * tau - (v0 / max(dur, 1e-9)) * tau**2 / 2)
    return np.minimum(u, u_stop)


def along(dense: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Poses at fractional indices ``u: (n,)`` of a dense path ``(T, 14)`` (linear between poses)."""
    i = np.clip(np.floor(u).astype(int), 0, len(dense) - 1)
    j = np.minimum(i + 1, len(dense) - 1)
    f = (u - i)[:, None]
    return dense[i] + f * (dense[j] - dense[i])


def random_quat(rng: np.random.Generator) -> tuple[float, float, float, float]:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return tuple(float(v) for v in (q if q[0] >= 0 else -q))


def random_shape(rng: np.random.Generator, cfg: ExpertConfig) -> tuple[str, tuple[float, ...]]:
    kind = ("box", "sphere", "cylinder", "capsule")[rng.integers(4)]
    if kind == "box":
        return kind, tuple(float(v) for v in rng.uniform(*cfg.box_edge, 3))
    if kind == "sphere":
        return kind, (float(rng.uniform(*cfg.sphere_radius)),)
    return kind, (float(rng.uniform(*cfg.rod_radius)), float(rng.uniform(*cfg.rod_length)))


def _extent(kind: str, size) -> float:
    """Radius of the shape's bounding sphere."""
    if kind == "box":
        return float(np.linalg.norm(size) / 2)
    if kind == "sphere":
        return float(size[0])
    return float(np.hypot(size[0], size[1] / 2) + (size[0] if kind == "capsule" else 0))


class Expert:
    """Builds expert samples in one :class:`Simulator` (its scene is replaced per sample)."""

    def __init__(self, sim: Simulator, cfg: ExpertConfig | None = None):
        self.sim = sim
        self.cfg = cfg or ExpertConfig()
        r = sim.robot
        arm = np.array(["arm" in r.link_names[k] or "hand" in r.link_names[k] or "end_effector" in r.link_names[k]
                        for k in r.spheres.link])
        self._arm_spheres = np.flatnonzero(arm)
        self.rate = CONTROL_RATE_HZ

    # -- strategies ----------------------------------------------------------------------
    def free(self, window: np.ndarray) -> ExpertSample:
        q0, goal = window[0], window[self.cfg.chunk]
        s = np.arange(1, self.cfg.chunk + 1)[:, None] / self.cfg.chunk
        return ExpertSample(FREE, q0, goal, q0 + s * (goal - q0), Scene(), float("inf"))

    def avoidance(self, window: np.ndarray, rng: np.random.Generator) -> ExpertSample | None:
        """``window: (chunk+1, 14)`` the motion from now to one second ahead. None if the scene does not fit.

        Steps: (1) candidate expert paths: the motion itself and planned detours (the motion
        plus a smooth mid-chunk joint offset, both signs of random directions), each within
        the joint and velocity limits and free of self-collision; (2) in ``blocked_share`` of
        scenes, a blocker (sphere or capsule) centred on the robot along the straight
        joint-space line from start to goal and sized by its exact distance to the swept sphere
        model so that the chosen expert paths clear it by a target clearance; in ``multimodal_share`` of them
        the blocker is put where two or more candidates clear it (e.g. round either side),
        each kept as an expert; (3) clutter and scene context pushed to 1-4 cm of the union
        of the experts' swept volumes; (4) a final check of every expert by the clearance rule
        (every sphere, torso and legs included, at ``substeps`` poses per control step).
        """
        cfg = self.cfg
        path = window[: cfg.chunk + 1]
        q0, goal = path[0], path[-1]
        s = np.linspace(0.0, 1.0, cfg.chunk + 1)[:, None]
        straight = q0 + s * (goal - q0)
        if cfg.avoidance_path == "line":
            if not self._feasible(straight):
                return None
            path = straight
        blocker, modes = None, [path]
        if rng.random() < cfg.blocked_share:
            multi = rng.random() < cfg.multimodal_share
            modes, blocker = self._place_blocker(path, straight, multi, rng)
            if blocker is None:
                return None
        union = np.concatenate([densify(m, 2) for m in modes])
        n_clutter = int(rng.integers(cfg.min_obstacles, cfg.max_obstacles - (blocker is not None) + 1))
        clutter = self._place_clutter(union, n_clutter, rng)
        obstacles = Scene(tuple(([blocker] if blocker is not None else []) + clutter)).canonical().obstacles
        robot = self.sim.robot
        d = np.stack([swept_gaps(robot, obstacles, m, cfg.substeps).min(0) for m in modes])  # (M, O)
        worst = d.min(0)
        keep = rule.is_clear(worst, cfg.clearance_min)  # the experts are clear by margin + allowance
        keep[len(obstacles) - len(clutter):] &= worst[len(obstacles) - len(clutter):] <= cfg.clearance_max + 0.003
        if blocker is not None and not keep[0]:
            return None
        if not keep.any():
            return None
        scene = Scene(tuple(o for o, k in zip(obstacles, keep) if k))
        clear = d[:, keep].min(1)
        if cfg.avoidance_choice == "least":  # the least detour that clears the finished scene, one mode
            least = self._least_detour(path, scene)
            if least is None:
                return None
            modes, clear = [least], np.array([float(swept_gaps(robot, scene.obstacles, least, cfg.substeps).min())])
        straight_cl = float(swept_gaps(robot, scene.obstacles, straight, cfg.substeps).min())
        if blocker is not None and straight_cl >= 0:  # the blocker must still block the straight line
            return None
        return ExpertSample(AVOIDANCE, q0, goal, modes[0][1:], scene, float(clear[0]),
                            tuple(m[1:] for m in modes[1:]), tuple(float(c) for c in clear[1:]),
                            straight_cl, 0 if blocker is not None else -1)

    # -- avoidance helpers -----------------------------------------------------------------
    def _feasible(self, path: np.ndarray) -> bool:
        """Within the joint limits and ``speed_limit`` x the velocity limits, and free of self-collision."""
        r = self.sim.robot
        if np.any(path < r.lower - 1e-9) or np.any(path > r.upper + 1e-9):
            return False
        v = np.abs(np.diff(path, axis=0)) * self.rate
        if np.any(v > self.cfg.speed_limit * r.velocity_limit):
            return False
        return not self.sim.self_collisions(densify(path, 2)).any()

    def _detours(self, path: np.ndarray, rng) -> list[np.ndarray]:
        """Planned detours: the motion plus ``16 s^2 (1 - s)^2 * delta`` (zero offset and speed at both ends)."""
        cfg = self.cfg
        bump = detour_profile(cfg.chunk)
        hands = self.sim.robot.hand_positions(path[[0, -1]])
        travel = np.linalg.norm(hands[1] - hands[0], axis=-1)
        out = []
        for _ in range(cfg.detour_candidates):
            arms = [int(np.argmax(travel))] if rng.random() < 0.7 else [0, 1]
            delta = detour_offset(arms, cfg.detour, rng, path.shape[-1])
            for sign in (1.0, -1.0):
                cand = path + sign * bump * delta
                if self._feasible(cand):
                    out.append(cand)
        return out

    def _least_detour(self, path: np.ndarray, scene: Scene) -> np.ndarray | None:
        """The path itself or, in order of size (summed offset), the first detour of the fixed library
        that the rule passes on ``scene`` and that is feasible; None if none is."""
        cfg = self.cfg
        lib = detour_library(cfg.least_library, cfg.detour, n_joints=path.shape[-1])
        bump = detour_profile(cfg.chunk)
        for delta in [np.zeros(path.shape[-1]), *lib[np.argsort(np.abs(lib).sum(1), kind="stable")]]:
            cand = path + bump * delta
            gap = swept_gaps(self.sim.robot, scene.obstacles, cand, cfg.substeps).min() if scene.obstacles else np.inf
            if rule.is_clear(gap, cfg.clearance_min) and self._feasible(cand):
                return cand
        return None

    def _gaps(self, points: np.ndarray, path: np.ndarray) -> np.ndarray:
        """Sphere-model gap from each point ``(P, 3)`` to the robot swept along ``path``: ``(P,)`` metres."""
        from scipy.spatial import cKDTree

        r = self.sim.robot
        c = r.sphere_centers(path).reshape(-1, 3)
        rad = np.tile(r.spheres.radius, len(c) // len(r.spheres.radius))
        d, i = cKDTree(c).query(points, k=8)  # the nearest centres; a heuristic, MuJoCo decides later
        return (d - rad[i]).min(1)

    def _place_blocker(self, path, straight, multi: bool, rng):
        """Candidate experts that clear an obstacle placed across the straight line, and that obstacle."""
        cfg = self.cfg
        r = self.sim.robot
        cands = [path] + self._detours(path, rng)
        pts = r.sphere_centers(straight[3:-3:2])[:, self._arm_spheres].reshape(-1, 3)  # on the straight line
        gaps = np.stack([self._gaps(pts, c) for c in cands])  # (C, P)
        target = rng.uniform(cfg.clearance_min + 0.003, cfg.clearance_max - 0.003)
        need = target + cfg.blocker_radius[0] + 0.005
        if multi and len(cands) > 1:
            second = np.sort(gaps, axis=0)[-2]  # the second-best candidate's gap at each point
            order = np.argsort(-second)
            if second[order[0]] < need:
                order = np.argsort(-gaps.max(0))
        else:
            prefer = gaps[0] if gaps[0].max() >= need else gaps.max(0)  # the human motion itself first
            order = np.argsort(-prefer)
        kind = "sphere" if rng.random() < 0.6 else "capsule"
        quat = random_quat(rng)
        length = float(rng.uniform(0.05, 0.3))
        for p in order[:3]:
            ok = np.flatnonzero(gaps[:, p] >= need)
            if ok.size == 0:
                return [path], None
            if not multi:
                ok = ok[:1] if 0 in ok else ok[np.argsort(-gaps[ok, p])][:1]
            chosen = [cands[k] for k in ok[np.argsort(-gaps[ok, p])]][: cfg.max_modes]
            pos = tuple(float(v) for v in pts[p])
            thin = Obstacle(kind, pos, quat, (1e-3,) if kind == "sphere" else (1e-3, length))
            # a sphere's or capsule's distance shrinks exactly with its radius
            dist = min(float(swept_gaps(r, [thin], m, cfg.substeps).min()) for m in chosen) + 1e-3
            radius = min(dist - target, cfg.blocker_radius[1])
            if radius < cfg.blocker_radius[0]:
                continue
            blocker = Obstacle(kind, pos, quat, (radius,) if kind == "sphere" else (radius, length))
            if swept_gaps(r, [blocker], straight, 2).min() < 0:
                return chosen, blocker
        return [path], None

    def _context(self, union_pts: np.ndarray, rng):
        """A piece of furniture: ``(kind, size, quat, anchor, direction)`` (table, shelf, wall or post)."""
        what = ("table", "shelf", "wall", "post")[rng.integers(4)]
        yaw = rng.uniform(-0.3, 0.3)
        quat = (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))
        if what in ("table", "shelf"):
            size = (float(rng.uniform(0.4, 0.8)), float(rng.uniform(0.6, 1.2)), float(rng.uniform(0.02, 0.04)))
            k = np.argmin(union_pts[:, 2]) if what == "table" else np.argmax(union_pts[:, 2])
            a = union_pts[k].copy()
            a[0] = max(a[0], 0.16 + size[0] / 2 - 0.1)
            return "box", size, quat, a, np.array([0.0, 0.0, -1.0 if what == "table" else 1.0])
        if what == "wall":
            axis = rng.integers(3)  # front panel, left or right cabinet side
            n = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])[axis]
            thick, w, h = float(rng.uniform(0.02, 0.04)), float(rng.uniform(0.5, 1.0)), float(rng.uniform(0.5, 1.0))
            size = (thick, w, h) if axis == 0 else (w, thick, h)
            return "box", size, quat, union_pts[np.argmax(union_pts @ n)], n
        ang = rng.uniform(0, 2 * np.pi)
        return ("cylinder", (float(rng.uniform(0.02, 0.05)), float(rng.uniform(0.8, 1.4))), (1.0, 0.0, 0.0, 0.0),
                union_pts[rng.integers(len(union_pts))], np.array([np.cos(ang), np.sin(ang), 0.0]))

    def _place_clutter(self, union: np.ndarray, n: int, rng) -> list[Obstacle]:
        """``n`` obstacles, each pushed along its own direction to a target clearance from ``union``."""
        cfg = self.cfg
        centres = self.sim.robot.sphere_centers(union)[:, self._arm_spheres]  # (T, S, 3)
        radii = self.sim.robot.spheres.radius[self._arm_spheres]
        travel = np.linalg.norm(centres[-1] - centres[0], axis=-1)
        pick_p = (travel + 0.02) / (travel + 0.02).sum()  # favour the parts that move
        flat = centres.reshape(-1, 3)
        shapes, anchors, dirs, targets, s0 = [], [], [], [], []
        for i in range(n):
            target = rng.uniform(cfg.clearance_min + 0.002, cfg.clearance_max - 0.002)
            if i == 0 and rng.random() < cfg.context_share:
                kind, size, quat, anchor, d = self._context(flat, rng)
                start = 0.08 + target + (size[2] / 2 if kind == "box" and d[2] != 0 else 0.02)
            else:
                kind, size = random_shape(rng, cfg)
                quat = random_quat(rng)
                k = rng.choice(len(radii), p=pick_p)
                anchor = centres[rng.integers(len(centres)), k]
                d = rng.standard_normal(3)
                d /= np.linalg.norm(d)
                start = radii[k] + _extent(kind, size) + target
            shapes.append((kind, size, quat))
            anchors.append(anchor)
            dirs.append(d)
            targets.append(target)
            s0.append(start)
        anchors, dirs, targets, s = np.array(anchors), np.array(dirs), np.array(targets), np.array(s0)

        def placed():
            return [Obstacle(kd, tuple(float(v) for v in a + d * si), q, sz)
                    for (kd, sz, q), a, d, si in zip(shapes, anchors, dirs, s)]

        centres = self.sim.robot.sphere_centers(union).reshape(-1, 3)  # every sphere, torso included
        radius = np.tile(self.sim.robot.spheres.radius, len(union))
        for _ in range(8):  # fixed-point steps along each direction (the clearance rule's distance)
            f = np.minimum([(o.signed_distance(centres) - radius).min() for o in placed()], 0.5)
            if np.all(np.abs(f - targets) < 0.003):
                break
            s = s + np.clip(targets - f, -0.3, 0.3)
        return [o for o, si in zip(placed(), s) if si > 0]

    def estop(self, window: np.ndarray, rng: np.random.Generator) -> ExpertSample | None:
        cfg = self.cfg
        path = window[: cfg.chunk + 1]
        q0, goal = path[0], path[-1]
        hands = self.sim.robot.hand_positions(np.stack([q0, goal]))  # (2, 2, 3)
        travel = np.linalg.norm(hands[1] - hands[0], axis=-1)
        side = int(np.argmax(travel))
        if travel[side] < cfg.min_hand_travel:
            return None
        g = hands[1, side]
        kind, size = random_shape(rng, cfg)
        quat = random_quat(rng)
        robot = self.sim.robot
        for _ in range(10):
            inner = self._inner_offset(kind, size, rng)
            rot = Obstacle(kind, (0, 0, 0), quat, size).rotation()
            obs = Scene((Obstacle(kind, tuple(g - rot @ inner), quat, size),)).canonical().obstacles[0]
            inside = obs.signed_distance(g) < -0.005
            if inside and rule.is_clear(swept_gaps(robot, [obs], q0[None], 1).min(), cfg.estop_margin + 0.02):
                break
            size = tuple(v * 0.75 for v in size)
        else:
            return None
        dense = densify(path, cfg.substeps)
        dist = swept_gaps(robot, [obs], dense, 1)[:, 0]
        bad = np.flatnonzero(~rule.is_clear(dist, cfg.estop_margin))
        stop = max(int(bad[0]) - 1, 0) if bad.size else len(dense) - 1
        actions = along(dense, brake_profile(cfg.chunk, cfg.substeps, stop, cfg.brake_steps))
        clearance = float(swept_gaps(robot, [obs], np.concatenate([q0[None], actions]), cfg.substeps).min())
        if not rule.is_clear(clearance, cfg.estop_margin - _ESTOP_TOLERANCE_M):
            # the executed stop must keep the margin it promises; at scale 2 rows in 11 987 did not
            # (one 4.7 mm inside its obstacle, docs/simulation.md): such a scene is not an example
            return None
        return ExpertSample(ESTOP, q0, goal, actions, Scene((obs,)), clearance)

    @staticmethod
    def _inner_offset(kind, size, rng) -> np.ndarray:
        """A random point inside the shape, at least 1 cm from its surface, in its frame."""
        u = rng.uniform(-1, 1, 3) * 0.8
        if kind == "box":
            return u * np.maximum(np.asarray(size) / 2 - 0.01, 0)
        if kind == "sphere":
            return u / max(1.0, np.linalg.norm(u)) * max(size[0] - 0.01, 0)
        r, half = size
        return np.array([u[0] * (r - 0.01) / 1.5, u[1] * (r - 0.01) / 1.5, u[2] * max(half / 2 - 0.01, 0)])

    def make(self, strategy: int, window: np.ndarray, rng: np.random.Generator) -> ExpertSample | None:
        if strategy == AVOIDANCE:
            return self.avoidance(window, rng)
        if strategy == ESTOP:
            return self.estop(window, rng)
        self.sim.set_scene(Scene())
        return self.free(window)


__all__ = ["Expert", "ExpertConfig", "ExpertSample", "along", "brake_profile", "densify", "swept_gaps"]
