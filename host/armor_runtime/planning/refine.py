"""Refinement: a bounded-time local optimiser that bends colliding chunks round what the sensors see.

Why: the runtime can only rank the policy's chunks, so when every chunk passes through an
obstacle (the demo's two posts: issue #27) it can only hold. Learned proposals paired with
test-time optimisation against the point cloud do better (Neural MP, Dalal et al. 2024;
cuRobo's sphere-SDF trajectory optimisation, Sundaralingam et al. 2023). This stage runs on a
*dead end* (no ranked candidate is clear), before the hold and recovery, and is skipped
otherwise, so a tick with a clear winner costs nothing more and commands are unchanged.

**Seeds** (at most ``[refine] seeds``): the previous tick's refined chunk shifted to now (warm
start: a detour keeps going the way it went), while the robot holds the previous tick's
``carried`` closest unfinished seeds as they were, each still held to the end it was seeded
with and in the place of the fresh seed it continues (a loaded machine gives a tick a few
iterations; a hold's ticks then add up to one longer optimisation), the straight joint-space line to the goal (the
honest baseline: in the prototype it won every open-loop move), the best ``ranked_seeds``
policy candidates (largest smallest SDF), and the line bent to distinct *sides* of the nearest
obstacle: at the line's worst step, the sphere closest to the cloud is pushed ``side_m`` four
ways across its motion (away from its nearest point, towards it, and across both ways), each
mapped to joints by the damped pseudo-inverse of that sphere's Jacobian, faded in and out along
the chunk. A single seed falls into the local minimum of the obstacle's middle; seeds on distinct
sides do not.

**Cost** per seed ``X (k, n)`` from the fixed ``q0``: ``w_obs / 2 * sum_{t,s} max(0, m - sdf_ts)^2``
(a squared hinge on each moving sphere's SDF to its nearest perceived point at every pose ``t``
the accept test checks: the steps densified from ``q0``, ``clearance.driven``, pulled back to the
steps by ``clearance.driven_adjoint``; ``m = [ranker] clearance_m + margin_m``, the extra fading
out near the goal: :meth:`Refiner.margins`), ``1/2 * sum_t |X_t - X_{t-1}|^2`` (smoothness,
``X_0 = q0``) and ``w_end / 2 * |X_k - end|^2`` (the seed's own end, a carried seed's the end it
was first seeded with: goal progress is kept).
The sphere gradients are analytic: for a revolute joint ``j`` upstream of sphere ``s``,
``d c_s / d q_j = a_j x (c_s - o_j)`` (world axis ``a_j``, joint origin ``o_j``), so
``d cost / d q_j = a_j . ((c_s - o_j) x g_s)`` for the sphere's Cartesian gradient ``g_s``.
Steps are CHOMP's (Ratliff et al. 2009), preconditioned by the smoothness metric
``A = K^T K`` (``K`` the first difference from ``q0``, ``A^-1_ij = min(i, j)``, two cumulative
sums), so a push at one waypoint moves its neighbours with it; each step is capped at
``max_step_rad`` and projected onto the joint limits and, step by step from ``q0``, onto the
velocity limits (``safety.Safety.clamp``'s rule), so every iterate is a command the safety
stage would pass unchanged.

**Pruning**: only points within ``prune_m`` of some seed's swept links are kept (once per
tick), one per ``voxel_m`` voxel (the optimiser's view only: the accept test sees the whole
cloud); in the compiled pass each seed's link keeps the points its swept ball can reach, and
per step a link's spheres are evaluated only where its bounding ball comes within the hinge
margin of a point (an exact bound: the others have zero hinge cost).

**Acceptance** is the runtime's own: every refined chunk goes through ``Ranker.min_sdf`` and
``Ranker.is_clear`` on the exact trajectory, never a threshold of this module. Among clear
ones the stage keeps those whose final goal error is within ``[ranker] goal_slack_rad`` of the
best, prefers those that kept the whole hinge margin (a chunk left between the ranker's 2 cm
and the margin lets the self-filter hide the obstacle it passes: it touched a post in the
offline loop), then takes the *shortest* joint-space path, each chunk counted ``unseen_rad``
longer times the share of its hand positions no sensor saw empty (perception's
``seen_free``: the ego cloud shows an obstacle's near face, and a hand going where nothing
was seen meets the rest of it). Not the lowest sum of 1/SDF, which favours detours that veer
into space the sensors have not seen (the prototype's lesson (b)). When none
is clear the tick goes on exactly as without this stage (hold, then recovery).

**Time**: the loop stops after ``iterations``, or when no seed has a hinge-active pair left,
or when ``budget_ms`` less what the last accept test and choice took has passed on the clock
the tick passes in (tests give a fake one): the budget is the whole stage's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from armor_runtime.core.settings import setting
from armor_runtime.planning.costkernel import AVAILABLE, forward_kinematics, point_sdf
from armor_runtime.robot.clearance import driven, driven_adjoint

if AVAILABLE:  # optional, as for the ranker's kernel: the numpy path below is the fallback
    import numba

_CARRY_RAD = 0.02  # carried seeds go on only from (about) the pose they started at: a hold
_CARRY_TICKS = 2.5  # ... and only on the next tick (or a late one): never in another episode or a rerun of one tick


@dataclass(frozen=True)
class RefineConfig:
    """``[refine]`` of the runtime configuration (docs/runtime.md, "Refinement")."""

    enabled: bool = True
    seeds: int = setting(8, ge=1, le=32)  # seeds refined per dead-end tick (warm, line, ranked, carried, sides)
    ranked_seeds: int = setting(1, ge=0, le=32)  # of them, the policy's best candidates
    carried: int = setting(8, ge=0, le=32)  # a tick with nothing clear hands on its closest this many
    iterations: int = setting(40, ge=1, le=1000)  # at most this many steps per tick
    budget_ms: float = setting(28.0, gt=0, le=1000)  # the whole stage, seeds to choice, within this much of the tick
    margin_m: float = setting(0.03, ge=0, le=0.5)  # the hinge acts this far beyond [ranker] clearance_m
    goal_taper_rad: float = setting(0.3, ge=0, le=10)  # ... fading to 0 within this of the goal (0: never)
    side_m: float = setting(0.15, ge=0, le=1)  # side seeds push the nearest sphere this far across its way
    w_obs: float = setting(400.0, ge=0, le=1e6)  # weight of the clearance hinge
    w_end: float = setting(0.2, ge=0, le=1e6)  # weight of staying at the seed's end (goal progress)
    step: float = setting(0.5, gt=0, le=10)  # preconditioned gradient step
    max_step_rad: float = setting(0.15, gt=0, le=1)  # per iteration, per joint
    prune_m: float = setting(0.1, ge=0, le=5)  # points farther than this from every seed's spheres are dropped
    voxel_m: float = setting(0.03, ge=0, le=0.5)  # the optimiser sees one point per voxel this size (0: all)
    # choosing: a chunk whose hands pass only through space no sensor saw empty counts this much longer
    unseen_rad: float = setting(0.5, ge=0, le=100)


@dataclass
class Refined:
    """What a refinement tick produced. ``trajectory (k, n)`` is None when no refined chunk is clear."""

    trajectory: np.ndarray | None
    min_sdf: float
    seed: str  # which seed won ("line", "side1", "ranked0", "warm", ...)
    moved_rad: float  # largest joint change from the winning seed over the chunk
    iterations: int
    tried: int  # seeds refined
    clear: int  # of them clear by the ranker's test
    stopped: str  # "iterations", "converged" or "budget"
    seeds: dict = field(default_factory=dict)


class SphereJacobian:
    """The robot's moving spheres and the joints upstream of each, for analytic gradients.

    Built once per robot: per arm joint the link it moves (its child), its axis in that link's
    frame; per moving sphere ``ancestors (S, n)`` bool; per moving link a bounding ball of its
    spheres (centre in the link frame, radius including the sphere radii) for pruning."""

    def __init__(self, robot):
        sp = robot.spheres
        self.robot = robot
        n = robot.n_joints
        names = list(robot.joint_names)
        moving = robot.moving_links()
        sphere = np.flatnonzero(moving[sp.link])  # indices into the sphere set, link by link
        self.sphere = sphere[np.argsort(sp.link[sphere], kind="stable")]
        self.link = sp.link[self.sphere]
        self.local = sp.center[self.sphere]
        self.radius = sp.radius[self.sphere]
        self.joint_link = np.zeros(n, int)
        self.axis_local = np.zeros((n, 3))
        for k in range(len(robot.link_names)):
            name = robot.joint_of_link(k)
            if name in names:
                j = names.index(name)
                self.joint_link[j] = k
                self.axis_local[j] = robot.urdf.joints[name].axis
        anc_of_link = np.zeros((len(robot.link_names), n), bool)
        for k in range(len(robot.link_names)):
            a = k
            while a >= 0:
                name = robot.joint_of_link(a)
                if name in names:
                    anc_of_link[k, names.index(name)] = True
                a = int(robot.parent[a])
        self.ancestors = anc_of_link[self.link]  # (S, n)
        self.links = np.unique(self.link)  # moving links with spheres
        self.sphere_link_pos = np.searchsorted(self.links, self.link)  # (S,) index into links
        ball_c, ball_r = [], []
        for li in self.links:
            m = self.link == li
            lo, hi = (self.local[m] - self.radius[m, None]).min(0), (self.local[m] + self.radius[m, None]).max(0)
            c = 0.5 * (lo + hi)
            ball_c.append(c)
            ball_r.append((np.linalg.norm(self.local[m] - c, axis=1) + self.radius[m]).max())
        self.ball_local = np.array(ball_c)
        self.ball_radius = np.array(ball_r)
        self.link_start = np.searchsorted(self.link, np.append(self.links, np.iinfo(np.int64).max)).astype(np.int64)
        self.fk_tables = robot.fk_tables()
        self.fk_buffers: dict = {}  # the compiled FK's outputs, one per batch size (costkernel.forward_kinematics)
        self._kernel_args = tuple(np.ascontiguousarray(a) for a in (
            self.link_start, self.link.astype(np.int64), self.local.astype(np.float64), self.radius.astype(np.float64),
            self.ancestors, self.links.astype(np.int64), self.ball_local, self.ball_radius,
            self.joint_link.astype(np.int64), self.axis_local))

    def centres(self, rot, trans) -> np.ndarray:
        """Link poses ``rot (..., L, 3, 3)``, ``trans (..., L, 3)`` -> moving sphere centres ``(..., S, 3)``."""
        return trans[..., self.link, :] + np.einsum("...sij,sj->...si", rot[..., self.link, :, :], self.local)

    def balls(self, rot, trans) -> np.ndarray:
        """Centres of the moving links' bounding balls ``(..., Lm, 3)``."""
        return trans[..., self.links, :] + np.einsum("...lij,lj->...li", rot[..., self.links, :, :], self.ball_local)

    def joint_frames(self, rot, trans) -> tuple[np.ndarray, np.ndarray]:
        """World axes and origins of the arm joints ``(..., n, 3)`` each."""
        axes = np.einsum("...jab,jb->...ja", rot[..., self.joint_link, :, :], self.axis_local)
        return axes, trans[..., self.joint_link, :]

    def pullback(self, g_c: np.ndarray, c: np.ndarray, sphere: np.ndarray, axes: np.ndarray,
                 origins: np.ndarray) -> np.ndarray:
        """Cartesian gradients ``g_c (H, 3)`` at centres ``c (H, 3)`` of spheres ``sphere (H,)``, with
        their poses' joint ``axes``, ``origins (H, n, 3)`` -> joint gradients ``(H, n)``:
        ``a_j . ((c - o_j) x g)`` where joint ``j`` is upstream of the sphere, else 0."""
        r = c[:, None, :] - origins
        return (axes * np.cross(r, g_c[:, None, :])).sum(-1) * self.ancestors[sphere]

    def jacobian(self, c: np.ndarray, sphere: int, axes: np.ndarray, origins: np.ndarray) -> np.ndarray:
        """``d c / d q (3, n)`` of one sphere at centre ``c (3,)`` (joint ``axes``, ``origins (n, 3)``)."""
        return (np.cross(axes, c[None] - origins) * self.ancestors[sphere][:, None]).T


def _at(rot, trans, b, t, lk, x, y, z):
    """The point ``(x, y, z)`` of link ``lk``'s frame in the base frame, at pose ``(b, t)``."""
    r = rot[b, t, lk]
    return (trans[b, t, lk, 0] + r[0, 0] * x + r[0, 1] * y + r[0, 2] * z,
            trans[b, t, lk, 1] + r[1, 0] * x + r[1, 1] * y + r[1, 2] * z,
            trans[b, t, lk, 2] + r[2, 0] * x + r[2, 1] * y + r[2, 2] * z)


def _gather(points, idx, n, x, y, z, r2, out):
    """Of the points ``idx[:n]``, those closer than ``sqrt(r2)`` to ``(x, y, z)`` into ``out``; their count."""
    m = 0
    for q in range(n):
        p = idx[q]
        dx = points[p, 0] - x
        dy = points[p, 1] - y
        dz = points[p, 2] - z
        if dx * dx + dy * dy + dz * dz < r2:
            out[m] = p
            m += 1
    return m


def _hinge(rot, trans, points, margin, link_start, sph_link, sph_local, sph_radius, sph_anc, ball_link, ball_local,
           ball_radius, joint_link, axis_local, cost, grad, low):
    """The compiled body of :func:`clearance_cost` (same arguments as its numpy path, spheres sorted
    by link: link ``l``'s are ``link_start[l] .. link_start[l + 1] - 1``); fills ``cost (B,)``,
    ``grad (B, k, n)``, ``low (B,)``. One pass per pose: link balls against every point, then the
    near links' spheres, their nearest point and, for a hinge-active pair, the pullback through
    every upstream joint (``a_j . ((c - o_j) x g)``)."""
    nb, nk = rot.shape[0], rot.shape[1]
    npts = points.shape[0]
    nl = ball_link.shape[0]
    nj = joint_link.shape[0]
    near = np.empty(npts, np.int64)
    swept = np.empty(npts, np.int64)
    every = np.arange(npts)
    bc = np.empty((nk, 3))
    for b in range(nb):
        for li in range(nl):
            lk = ball_link[li]
            # the link's ball at every step, and one ball round all of them: the points it keeps are
            # the only ones any step of this seed's link can reach (most of the cloud is settled here)
            for t in range(nk):
                bc[t, 0], bc[t, 1], bc[t, 2] = _at(rot, trans, b, t, lk, ball_local[li, 0], ball_local[li, 1],
                                                   ball_local[li, 2])
            mx, my, mz = 0.0, 0.0, 0.0
            for t in range(nk):
                mx += bc[t, 0] / nk
                my += bc[t, 1] / nk
                mz += bc[t, 2] / nk
            spread = 0.0
            for t in range(nk):
                spread = max(spread, np.sqrt((bc[t, 0] - mx) ** 2 + (bc[t, 1] - my) ** 2 + (bc[t, 2] - mz) ** 2))
            mb = 0.0  # the widest margin of this seed's poses bounds what its link can reach
            for t in range(nk):
                mb = max(mb, margin[b, t])
            reach = mb + ball_radius[li]
            sw2 = (reach + spread) ** 2
            ns = _gather(points, every, npts, mx, my, mz, sw2, swept)
            if ns == 0:
                continue
            for t in range(nk):
                # the points within the hinge's reach of this link's ball: all its spheres can see
                reach_t = margin[b, t] + ball_radius[li]
                nn = _gather(points, swept, ns, bc[t, 0], bc[t, 1], bc[t, 2], reach_t * reach_t, near)
                if nn == 0:
                    continue
                for s in range(link_start[li], link_start[li + 1]):
                    cx, cy, cz = _at(rot, trans, b, t, lk, sph_local[s, 0], sph_local[s, 1], sph_local[s, 2])
                    best = np.inf
                    jp = 0
                    for q in range(nn):
                        p = near[q]
                        dx = cx - points[p, 0]
                        dy = cy - points[p, 1]
                        dz = cz - points[p, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < best:
                            best = d2
                            jp = p
                    dist = np.sqrt(best)
                    sdf = dist - sph_radius[s]
                    low[b] = min(low[b], sdf)
                    h = margin[b, t] - sdf
                    if h <= 0.0:
                        continue
                    cost[b] += 0.5 * h * h
                    inv = 1.0 / max(dist, 1e-9)
                    gx = -h * (cx - points[jp, 0]) * inv
                    gy = -h * (cy - points[jp, 1]) * inv
                    gz = -h * (cz - points[jp, 2]) * inv
                    for j in range(nj):
                        if not sph_anc[s, j]:
                            continue
                        jl = joint_link[j]
                        ax = rot[b, t, jl, 0, 0] * axis_local[j, 0] + rot[b, t, jl, 0, 1] * axis_local[j, 1] \
                            + rot[b, t, jl, 0, 2] * axis_local[j, 2]
                        ay = rot[b, t, jl, 1, 0] * axis_local[j, 0] + rot[b, t, jl, 1, 1] * axis_local[j, 1] \
                            + rot[b, t, jl, 1, 2] * axis_local[j, 2]
                        az = rot[b, t, jl, 2, 0] * axis_local[j, 0] + rot[b, t, jl, 2, 1] * axis_local[j, 1] \
                            + rot[b, t, jl, 2, 2] * axis_local[j, 2]
                        rx = cx - trans[b, t, jl, 0]
                        ry = cy - trans[b, t, jl, 1]
                        rz = cz - trans[b, t, jl, 2]
                        # a . (r x g)
                        grad[b, t, j] += ax * (ry * gz - rz * gy) + ay * (rz * gx - rx * gz) + az * (rx * gy - ry * gx)


if AVAILABLE:
    _at = numba.njit(inline="always", boundscheck=False)(_at)  # called by their global names: compiled first
    _gather = numba.njit(inline="always", boundscheck=False)(_gather)
    try:
        _hinge_jit = numba.njit(cache=True, nogil=True, fastmath={"nsz", "arcp", "contract", "reassoc"},
                                error_model="numpy", boundscheck=False)(_hinge)
    except RuntimeError:  # no writable cache location: compile without one
        _hinge_jit = numba.njit(cache=False, nogil=True, error_model="numpy", boundscheck=False)(_hinge)


def clearance_cost(sj: SphereJacobian, x: np.ndarray, points: np.ndarray, margin,
                   grad: bool = True, compiled: bool | None = None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The hinge term of the cost for poses ``x (B, k, n)`` against ``points (P, 3)``.

    ``margin``: one for every pose, or one per pose ``(B, k)`` (:meth:`Refiner.margins`).
    Returns ``cost (B,)`` = ``1/2 sum max(0, margin - sdf)^2`` over every step and moving
    sphere, its gradient ``(B, k, n)`` (None without ``grad``) and the smallest moving-sphere
    SDF per seed ``(B,)`` among the pairs evaluated (+inf where every link is farther than the
    margin, which is all that matters to the hinge). Links whose bounding ball is farther than
    ``margin`` from every point are skipped: exact for the hinge. ``compiled``: the numba kernel
    (default where numba is installed) or the numpy path; both give the same numbers."""
    b, k, n = x.shape
    margin = np.ascontiguousarray(np.broadcast_to(np.asarray(margin, np.float64), (b, k)))  # per pose
    cost = np.zeros(b)
    g = np.zeros((b, k, n)) if grad else None
    low = np.full(b, np.inf)
    if len(points) == 0:
        return cost, g, low
    if AVAILABLE if compiled is None else compiled:
        rot, trans = forward_kinematics(sj.robot, x, sj.fk_tables, sj.fk_buffers)
        out = np.zeros((b, k, n))
        _hinge_jit(np.asarray(rot, np.float64), np.asarray(trans, np.float64), np.ascontiguousarray(points, np.float64),
                   margin, *sj._kernel_args, cost, out, low)
        return cost, (out if grad else None), low
    rot, trans = sj.robot.forward_kinematics(x)
    balls = sj.balls(rot, trans)  # (B, k, Lm, 3)
    d_ball = _dist(balls.reshape(-1, 3), points).min(1).reshape(b, k, -1) - sj.ball_radius
    near_link = d_ball < margin[:, :, None]  # (B, k, Lm)
    bi, ti, si = np.nonzero(near_link[:, :, sj.sphere_link_pos])  # candidate (seed, step, sphere) triples
    if bi.size == 0:
        return cost, g, low
    c = sj.centres(rot, trans)[bi, ti, si]  # (H, 3)
    d = _dist(c, points)  # (H, P)
    j = d.argmin(1)
    dist = d[np.arange(bi.size), j]
    sdf = dist - sj.radius[si]
    np.minimum.at(low, bi, sdf)
    h = np.maximum(margin[bi, ti] - sdf, 0.0)
    np.add.at(cost, bi, 0.5 * h * h)
    if grad:
        act = h > 0
        if act.any():
            ba, ta, sa = bi[act], ti[act], si[act]
            away = (c[act] - points[j[act]]) / np.maximum(dist[act], 1e-9)[:, None]
            g_c = -h[act, None] * away
            axes, origins = sj.joint_frames(rot[ba, ta], trans[ba, ta])
            gq = sj.pullback(g_c, c[act], sa, axes, origins)
            np.add.at(g, (ba, ta), gq)
    return cost, g, low


def _project(x, q0, lower, upper, vstep, out):
    """The body of :func:`project`, compiled: the same clips, in the same order, per element."""
    nb, k, n = x.shape
    for b in range(nb):
        for j in range(n):
            prev = min(max(q0[j], lower[j]), upper[j])
            for t in range(k):
                v = min(max(x[b, t, j], lower[j]), upper[j])
                v = prev + min(max(v - prev, -vstep[j]), vstep[j])
                out[b, t, j] = v
                prev = v


if AVAILABLE:
    try:
        _project_jit = numba.njit(cache=True, nogil=True, boundscheck=False)(_project)
    except RuntimeError:  # no writable cache location, as for the hinge
        _project_jit = numba.njit(cache=False, nogil=True, boundscheck=False)(_project)


def project(x: np.ndarray, q0: np.ndarray, lower: np.ndarray, upper: np.ndarray, vstep: np.ndarray) -> np.ndarray:
    """``x (B, k, n)`` onto the joint limits, then step by step from ``q0`` onto ``|dq| <= vstep``
    (``safety.Safety.clamp``'s rule, so what comes out passes the safety stage unchanged).
    Compiled where numba is installed: the numpy form's per-step clips were about a sixth of an
    optimiser iteration. Both give the same numbers; other shapes than ``(B, k, n)`` and ``(n,)``
    take the numpy form."""
    n = np.shape(x)[-1]
    if AVAILABLE and np.ndim(x) == 3 and all(np.shape(a) == (n,) for a in (q0, lower, upper, vstep)):
        x = np.ascontiguousarray(x, np.float64)
        out = np.empty_like(x)
        _project_jit(x, np.ascontiguousarray(q0, np.float64), np.ascontiguousarray(lower, np.float64),
                     np.ascontiguousarray(upper, np.float64), np.ascontiguousarray(vstep, np.float64), out)
        return out
    out = np.clip(x, lower, upper)
    prev = np.broadcast_to(np.clip(q0, lower, upper), out[:, 0].shape)
    for t in range(out.shape[1]):  # sequential by nature: k steps, each vectorised over seeds and joints
        out[:, t] = prev + np.clip(out[:, t] - prev, -vstep, vstep)
        prev = out[:, t]
    return out


def precondition(g: np.ndarray) -> np.ndarray:
    """``A^-1 g`` for the smoothness metric ``A = K^T K`` of a chunk from a fixed start
    (``A^-1_ij = min(i, j)``, 1-based): a reversed and a forward cumulative sum over steps."""
    return np.cumsum(np.cumsum(g[:, ::-1], axis=1)[:, ::-1], axis=1)


class Refiner:
    """The refinement stage (module doc). ``ranker`` gives the accept test and the goal slack;
    ``lower, upper, vmax`` are the safety stage's limits; ``dt`` the command period."""

    def __init__(self, robot, ranker, lower, upper, vmax, dt: float, config: RefineConfig | None = None):
        self.cfg = config or RefineConfig()
        self.robot = robot
        self.ranker = ranker
        self.sj = SphereJacobian(robot)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.vstep = np.asarray(vmax, float) * float(dt) * (1.0 - 1e-9)
        self.dt = float(dt)
        self.enabled = self.cfg.enabled
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, goal, trajectory) of the last win
        # (t, q0, goal, (C, k, n) unfinished seeds, (C, n) the ends they are held to, their origins)
        self._carry: tuple | None = None
        self._origin: list[str] = []  # of this tick's seeds, the fresh seed each one continues
        self._active = np.zeros(0, bool)  # of the last optimised seeds, those a further step would move
        self._ends: list = []  # of this tick's seeds, the end each is held to (None: its own last pose)
        self._tail = 0.0  # s: the last accept test and choice (kept out of the next loop's budget)
        self.wins = 0
        self.tries = 0
        self.last: Refined | None = None

    @classmethod
    def from_config(cls, table: RefineConfig, robot, ranker, lower, upper, vmax, dt: float) -> Refiner:
        """The configured stage, compiled before the first tick when it is on."""
        ref = cls(robot, ranker, lower, upper, vmax, dt, table)
        if ref.enabled:
            ref.warmup()
        return ref

    def warmup(self) -> None:
        """Compile the kernel (or load its cached compilation) now: the first call takes about a
        second, which must never be a tick's."""
        x = np.zeros((1, 1, self.robot.n_joints))
        clearance_cost(self.sj, x, self.sj.centres(*self.robot.forward_kinematics(x[0, 0]))[:1], 0.05)
        project(x, x[0, 0], self.lower, self.upper, self.vstep)

    @property
    def margin(self) -> float:
        return self.ranker.clearance + self.cfg.margin_m

    def margins(self, poses: np.ndarray, goal: np.ndarray | None) -> np.ndarray:
        """The hinge margin per pose ``(..., K, n) -> (..., K)``: the ranker's clearance plus
        ``margin_m``, the extra fading out linearly within ``goal_taper_rad`` (joint-space L2) of the goal.

        Why: the extra margin keeps a detour off what the sensors see of an obstacle's near face,
        but a goal may itself lie a few centimetres from one (the demo's *reach low* is 6 cm above
        the table, *arms out* 4 cm beside the posts): with the whole margin to the end, every
        refined chunk stopped short of such a goal and the robot stood still in front of it. The
        ranker's accept test (``[ranker] clearance_m``) is untouched. The margin's own slope is
        not differentiated: each iteration takes it as fixed."""
        poses = np.asarray(poses, float)
        extra = np.full(poses.shape[:-1], self.cfg.margin_m)
        if goal is not None and self.cfg.goal_taper_rad > 0:
            extra *= np.clip(np.linalg.norm(poses - goal, axis=-1) / self.cfg.goal_taper_rad, 0.0, 1.0)
        return self.ranker.clearance + extra

    def forget(self) -> None:
        """Another stage moved the robot (or it held): the warm start no longer continues it."""
        self._prev = None

    # -- seeds -------------------------------------------------------------------------------
    def seeds(self, q0: np.ndarray, goal: np.ndarray, k: int, points: np.ndarray, t: float,
              cands: np.ndarray | None = None, min_sdf: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
        """Up to ``seeds`` starting chunks ``(M, k, n)``, projected onto the limits, and their names.

        Order (the cut to ``seeds`` drops the tail): the warm seed, the line, the ranked seeds,
        the carried seeds (closest first) and the sides. A carried seed takes the place of the
        fresh seed it continues (the line or a side: made again from the same pose they would
        start again from scratch), the policy's candidates are always fresh."""
        cfg = self.cfg
        out, names, origin, ends = [], [], [], []
        if self._prev is not None:
            tp, gp, traj = self._prev
            j = int(round((t - tp) / self.dt))
            if 0 < j < len(traj) and np.abs(gp - goal).max() < 1e-9:
                rest = traj[j:]
                out.append(np.vstack([rest, np.repeat(rest[-1:], k - len(rest), 0)]))
                names.append("warm")
                origin.append("warm")
                ends.append(None)
        carried = []
        if self._carry is not None:  # a hold since: the last tick's unfinished seeds go on from where they were
            tc, qc, gc, trajs, held, came = self._carry
            if (0 < t - tc <= _CARRY_TICKS * self.dt and np.abs(qc - q0).max() <= _CARRY_RAD
                    and np.abs(gc - goal).max() < 1e-9 and trajs.shape[1] == k):
                carried = list(zip(trajs, held, came))
        continued = {c for _, _, c in carried}
        s = (np.arange(1, k + 1) / k)[:, None]
        line = q0[None] + s * (goal - q0)[None]
        if "line" not in continued:
            out.append(line)
            names.append("line")
            origin.append("line")
            ends.append(None)
        if cands is not None and cfg.ranked_seeds > 0 and len(cands):
            order = np.argsort(-np.asarray(min_sdf)) if min_sdf is not None else np.arange(len(cands))
            for i in order[: cfg.ranked_seeds]:
                out.append(np.asarray(cands[i], float))
                names.append(f"ranked{int(i)}")
                origin.append(f"ranked{int(i)}")
                ends.append(None)
        for i, (tr, e, c) in enumerate(carried):
            out.append(tr)
            names.append(f"carried{i}")
            origin.append(c)
            ends.append(e)  # the end it started from: else each hold tick let it drift
        self._pruned = pts = self.prune(project(np.array(out), q0, self.lower, self.upper, self.vstep), points)
        room = cfg.seeds - len(out)
        if room > 0 and cfg.side_m > 0:
            for i, sd in enumerate(self._sides(q0, line, pts)):
                if room == 0:
                    break
                if f"side{i}" not in continued:
                    out.append(sd)
                    names.append(f"side{i}")
                    origin.append(f"side{i}")
                    ends.append(None)
                    room -= 1
        self._origin, self._ends = origin[: cfg.seeds], ends[: cfg.seeds]
        out = project(np.array(out[: cfg.seeds]), q0, self.lower, self.upper, self.vstep)
        return out, names[: cfg.seeds]

    def _sides(self, q0: np.ndarray, line: np.ndarray, points: np.ndarray) -> list[np.ndarray]:
        """The line bent to distinct sides of the obstacle nearest its worst step (module doc)."""
        if len(points) == 0:
            return []
        sj = self.sj
        k = len(line)
        rot, trans = self.robot.forward_kinematics(line)
        c = sj.centres(rot, trans)  # (k, S, 3)
        none = np.zeros(len(points))  # points as zero-radius spheres: point_sdf gives each centre its nearest point
        d_ball = point_sdf(sj.balls(rot, trans).reshape(-1, 3), points, none).reshape(k, -1) - sj.ball_radius
        t = int(np.argmin(d_ball.min(1)))  # the worst step, by the links' bounding balls
        si = np.flatnonzero((d_ball[t] <= d_ball[t].min() + 0.02)[sj.sphere_link_pos])  # its closest links' spheres
        s = int(si[np.argmin(point_sdf(c[t, si], points, none) - sj.radius[si])])
        p = points[np.argmin(((points - c[t, s]) ** 2).sum(1))]
        ctr = c[t, s]
        motion = c[min(t + 1, k - 1), s] - (c[t - 1, s] if t > 0 else sj.centres(*self.robot.forward_kinematics(q0))[s])
        mn = np.linalg.norm(motion)
        motion = motion / mn if mn > 1e-9 else np.array([1.0, 0.0, 0.0])
        out_dir = ctr - p
        out_dir -= motion * (out_dir @ motion)
        if np.linalg.norm(out_dir) < 1e-6:  # heading straight at the point: any direction across
            out_dir = np.cross(motion, [0.0, 0.0, 1.0] if abs(motion[2]) < 0.9 else [1.0, 0.0, 0.0])
        out_dir /= np.linalg.norm(out_dir)
        across = np.cross(motion, out_dir)
        axes, origins = sj.joint_frames(rot[t], trans[t])
        jac = sj.jacobian(ctr, s, axes, origins)  # (3, n)
        damp = 1e-3 * np.eye(3)
        ramp = np.arange(1, k + 1, dtype=float)
        tw = t + 1
        bump = np.where(ramp <= tw, np.sin(0.5 * np.pi * ramp / tw) ** 2,
                        np.cos(0.5 * np.pi * (ramp - tw) / max(k - tw, 1)) ** 2)[:, None]
        sides = []
        for direction in (out_dir, across, -across, -out_dir):
            dq = jac.T @ np.linalg.solve(jac @ jac.T + damp, self.cfg.side_m * direction)
            sides.append(line + bump * dq[None])
        return sides

    # -- the optimiser -----------------------------------------------------------------------
    def optimise(self, x: np.ndarray, q0: np.ndarray, points: np.ndarray, clock: Callable[[], float] = time.perf_counter,  # noqa: E501
                 t_start: float | None = None, goal: np.ndarray | None = None,
                 end: np.ndarray | None = None) -> tuple[np.ndarray, int, str]:
        """Refine seeds ``x (B, k, n)`` from ``q0`` against ``points (P, 3)`` -> ``(B, k, n)``,
        iterations run, and why it stopped. ``goal``: where the margin tapers (:meth:`margins`);
        ``end (B, n)``: where the end term holds each seed (default: its own last pose)."""
        cfg = self.cfg
        t_start = clock() if t_start is None else t_start
        # what the accept test and the choice took last time is kept for them: the stage as a
        # whole, not only its loop, stays within the budget (it ran 27 ms a dead-end tick on a
        # 20 ms budget in the demo before)
        budget = cfg.budget_ms * 1e-3 - self._tail
        end = x[:, -1].copy() if end is None else np.array(end, float)
        x = x.copy()
        it, why = 0, "iterations"
        live = np.arange(len(x))  # seeds still with a hinge-active pair; a clear one is frozen as it is
        sub = self.ranker.substeps  # the hinge sees every pose the accept test checks (robot/clearance.py)
        for it in range(1, cfg.iterations + 1):
            poses = driven(q0, x[live], sub)
            cost, g_obs, _ = clearance_cost(self.sj, poses, points, self.margins(poses, goal))
            live, g_obs = live[cost > 0], driven_adjoint(g_obs[cost > 0], sub)
            if live.size == 0:
                it -= 1
                why = "converged"
                break
            xl = x[live]
            prev = np.concatenate([np.broadcast_to(q0, xl[:, :1].shape), xl[:, :-1]], axis=1)
            vel = xl - prev  # K x - e1 q0
            g_smooth = vel - np.concatenate([vel[:, 1:], np.zeros_like(vel[:, :1])], axis=1)  # K^T (K x - e1 q0)
            g = cfg.w_obs * g_obs + g_smooth
            g[:, -1] += cfg.w_end * (xl[:, -1] - end[live])
            delta = precondition(g) * (cfg.step / x.shape[1])
            big = np.abs(delta).max((1, 2), keepdims=True)
            delta *= np.minimum(1.0, cfg.max_step_rad / np.maximum(big, 1e-12))
            x[live] = project(xl - delta, q0, self.lower, self.upper, self.vstep)
            if clock() - t_start >= budget:
                why = "budget"
                break
        self._active = np.zeros(len(x), bool)  # the seeds a further step would still move
        if why != "converged":
            self._active[live] = True
        return x, it, why

    def refine(self, q0, goal, points, t: float, cands=None, min_sdf=None,
               clock: Callable[[], float] = time.perf_counter, seen=None) -> Refined:
        """Seed, prune, optimise, check with the ranker and choose (module doc)."""
        t_start = clock()
        q0 = np.asarray(q0, float)
        goal = np.asarray(goal, float)
        points = np.asarray(points, float)
        k = cands.shape[1] if cands is not None else 15
        x0, names = self.seeds(q0, goal, k, points, t, cands, min_sdf)
        pts = self._pruned
        end = np.array([x0[i, -1] if e is None else e for i, e in enumerate(self._ends)])
        x, iters, why = self.optimise(x0, q0, pts, clock, t_start, goal, end)
        self.tries += 1
        t_tail = clock()
        self.last = self._choose(t, q0, goal, points, x, x0, names, end, iters, why, seen)
        self._tail = clock() - t_tail
        return self.last

    def _choose(self, t, q0, goal, points, x, x0, names, end, iters, why, seen) -> Refined:
        """The accept test and the choice among the refined chunks ``x`` (module doc); on a hold
        the closest seeds a further step would still move are kept to carry on next tick (one the
        optimiser froze, with no hinge left against its thinned cloud, fails the same way again)."""
        sdf = self.ranker.min_sdf(x, points, q0)  # the runtime's own accept test (the clearance rule), every chunk
        clear = self.ranker.is_clear(sdf)
        info = {n: float(v) for n, v in zip(names, sdf)}
        if not clear.any():
            # the robot holds: the closest seeds carry their progress to the next tick (a loaded
            # machine may give each tick a few iterations only; several ticks then add up)
            best = [i for i in np.argsort(-sdf) if self._active[i]][: self.cfg.carried]
            self._carry = (float(t), q0.copy(), goal.copy(), x[best].copy(), end[best].copy(),
                           [self._origin[i] for i in best]) if best else None
            return Refined(None, float(sdf.max()), "", 0.0, iters, len(x), 0, why, info)
        self._carry = None
        goal_err = np.linalg.norm(x[:, -1] - goal, axis=1)
        best = goal_err[clear].min()
        ok = clear & (goal_err <= best + self.ranker.goal_slack)
        steps = np.diff(np.concatenate([np.broadcast_to(q0, x[:, :1].shape), x], axis=1), axis=1)
        length = np.linalg.norm(steps, axis=-1).sum(1)
        # chunks the optimiser finished (the whole margin kept) before ones it left between the
        # ranker's clearance and the margin: within a few cm the self-filter hides an obstacle
        roomy = np.zeros(len(x), bool)  # of the eligible ones, those that kept the wider (tapered) margin too
        idx = np.flatnonzero(ok)
        poses = driven(q0, x[idx], self.ranker.substeps)
        roomy[idx] = clearance_cost(self.sj, poses, points, self.margins(poses, goal), grad=False)[0] == 0
        score = length + np.where(roomy, 0.0, 1e3) + self.cfg.unseen_rad * self._unseen(x, seen)
        i = int(np.argmin(np.where(ok, score, np.inf)))
        moved = float(np.abs(x[i] - x0[i]).max())
        return Refined(x[i], float(sdf[i]), names[i], moved, iters, len(x), int(clear.sum()), why, info)

    def _unseen(self, x: np.ndarray, seen) -> np.ndarray:
        """``(B,)`` the share of each chunk's hand positions ``(B, k, 2)`` that no sensor saw empty
        (``seen``: points -> bool, perception's ``seen_free``); zeros without one."""
        if seen is None or self.cfg.unseen_rad == 0:
            return np.zeros(len(x))
        hands = self.robot.hand_positions(x)  # (B, k, 2, 3)
        free = seen(hands.reshape(-1, 3))
        if free is None:
            return np.zeros(len(x))
        return 1.0 - np.asarray(free, float).reshape(len(x), -1).mean(1)

    def won(self, t: float, goal, trajectory: np.ndarray) -> None:
        """The refined chunk was sent: keep it as the next tick's warm start."""
        self.wins += 1
        self._prev = (float(t), np.asarray(goal, float).copy(), np.asarray(trajectory, float).copy())

    def prune(self, x: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The points within ``prune_m`` plus the hinge margin of some seed's swept links: per seed
        and link, one ball round the link's bounding balls at every step ``(B * Lm)`` balls."""
        if len(points) == 0:
            return points
        rot, trans = self.robot.forward_kinematics(x)
        balls = self.sj.balls(rot, trans)  # (B, k, Lm, 3)
        centre = 0.5 * (balls.max(1) + balls.min(1))  # (B, Lm, 3)
        radius = np.linalg.norm(balls - centre[:, None], axis=-1).max(1) + self.sj.ball_radius  # (B, Lm)
        kept = points[point_sdf(points, centre.reshape(-1, 3), radius.reshape(-1)) < self.cfg.prune_m + self.margin]
        if self.cfg.voxel_m > 0 and len(kept):  # one point per voxel: the memory's 2 cm voxels and
            # overlapping zones give several points per few cm, which cost the optimiser and add no direction
            _, first = np.unique(np.floor(kept / self.cfg.voxel_m).astype(np.int64), axis=0, return_index=True)
            kept = kept[np.sort(first)]
        return kept

    def status(self) -> dict:
        last = self.last
        out = {"enabled": self.enabled, "tries": self.tries, "wins": self.wins}
        if last is not None:
            out["last"] = {"won": last.trajectory is not None, "seed": last.seed, "moved_rad": round(last.moved_rad, 4),
                           "min_sdf": round(last.min_sdf, 4), "iterations": last.iterations,
                           "clear": last.clear, "tried": last.tried, "stopped": last.stopped}
        return out


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``a (A, 3)``, ``b (B, 3) -> (A, B)`` (float64)."""
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.sqrt(np.maximum(d2, 0.0))
