"""The ranker: score each candidate trajectory by the paper's cost and pick the one to execute.

**Cost** (ARMOR, Sec. III-C): for candidate ``n`` with ``k`` steps and a point cloud of ``P``
points, ``cost[n] = sum_t sum_p 1 / max(eps, sdf(n, t, p))`` where ``sdf`` is the signed
distance from point ``p`` to the robot's sphere model at step ``t`` (``min_s |p - c_s| - r_s``
over every sphere, fixed bodies included).

**Selection rule** (:func:`select`), the same for both implementations:

1. A candidate whose smallest SDF over all steps and points is ``<= 0`` *collides*. Its SDF is
   clamped at ``eps`` (so the sum stays finite) and it is flagged. Only a *clear* candidate can
   win: one whose smallest SDF exceeds ``clearance`` (0 by default in :func:`select`;
   :class:`Ranker` passes ``[ranker] clearance_m``, 2 cm, because the cloud samples surfaces about
   2 cm apart near the hands and a sphere can sink between the samples). When no candidate
   is clear there is no winner and safety holds.
2. Among clear candidates, keep those that still head for the goal: the final step's joint
   error ``|q_k - goal|`` (L2, rad) is within ``goal_slack`` of the best clear candidate's. This
   is Neural MP's goal-distance filter made relative, because a one-second chunk does not
   reach a distant goal; it stops a detour that is cheap only because it goes nowhere.
3. The winner is the lowest cost among those; ties go to the lowest index (candidate 0 is
   the z = 0 sample, plain ACT-Depth).

Three implementations compute the same costs:

- :func:`exact_costs` follows the definition literally: every point against every sphere at
  every step, float64. It is the reference the tests hold the fast one to.
- :class:`armor_runtime.planning.costkernel.KernelCost` is what runs on the robot where numba is
  installed: the same pruning as the fast path below in one compiled float64 loop (its
  module doc says how), about 8x faster than the numpy fast path (``bench_ranker``).
- :class:`FastCost` is the numpy fallback. It does the same arithmetic on far fewer
  point-sphere pairs, skipping only pairs that provably cannot hold the minimum, so its costs
  equal the reference's up to float rounding (relative 1e-6) and the argmin is unchanged:

  * spheres on fixed bodies (torso, pelvis, thighs, head: no arm joint moves them) sit in
    the same place at every step of every candidate, so their distances are computed once;
  * the moving spheres form *groups* (one link, one radius, at most 4 spheres). Per step, the
    group's centroid over all N candidates lies within a ball (centre ``E``, radius ``R``) and
    every sphere surface of the group within ``rho`` of the centroid, so ``|p - E| - R - rho``
    is a lower bound of the group's SDF for every candidate and ``|p - E| + R + near`` an upper
    bound. A group whose lower bound exceeds the smallest upper bound (or the fixed bodies'
    exact SDF) is skipped for that point and step;
  * within a group the radius is one, so the minimum is taken over squared distances before
    the square root; squared distances come from one float32 matrix product per group and
    block of steps about the group's ball centre, and pairs within 5 mm of contact are
    redone in float64 (deeper penetrations are clamped to ``eps`` anyway).

  With ``far_stride > 1`` (the runtime's default is 4, ``[ranker]`` in the config) it also
  thins points farther than ``far_m`` from every group at every step to every
  ``far_stride``-th, each weighted ``far_stride``. Far points change every candidate's cost by
  similar, smooth amounts, so this is where an approximation is cheap; it is the one
  approximation in the fast path, and its winner agreement with the reference is measured in
  the tests and the benchmark (``far_stride = 1`` keeps the costs exact).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armor_runtime.core.errors import ContractError, InputError
from armor_runtime.core.settings import setting
from armor_runtime.robot import clearance as clearance_rule
from armor_runtime.robot.model import RobotModel

DEFAULT_EPS_M = 1e-3  # 1 mm floor on the SDF (docs/runtime.md, "Cost and the selection rule")
_BOUND_SLACK = 1e-3  # keep a group unless its bound clears by more than this (covers float32 bounds)
_REFINE_M = 0.005  # pairs closer than this are recomputed in float64 (float32 rounding)


@dataclass(frozen=True)
class Ranking:
    """The ranker's verdict on one batch. Arrays are ``(N,)``."""

    cost: np.ndarray  # sum over steps and points of 1 / max(eps, sdf)
    min_sdf: np.ndarray  # smallest SDF over all steps and points (m); <= 0 means collision
    collided: np.ndarray  # bool
    goal_error: np.ndarray  # |q_k - goal| of the final step (rad)
    eligible: np.ndarray  # bool: clear and within goal_slack of the best clear goal error
    winner: int | None  # index of the chosen candidate, None when every candidate collides


def exact_costs(centers: np.ndarray, radius: np.ndarray, points: np.ndarray, eps: float = DEFAULT_EPS_M):
    """The definition, literally. ``centers (N, k, S, 3)``, ``radius (S,)``, ``points (P, 3)``.

    Returns ``cost (N,)`` and ``min_sdf (N,)`` in float64. With no points the cost is 0 and the
    SDF +inf. One candidate at a time keeps the temporaries to ``k * P * S`` values.
    """
    centers = np.asarray(centers, np.float64)
    points = np.asarray(points, np.float64)
    n = centers.shape[0]
    cost, min_sdf = np.zeros(n), np.full(n, np.inf)
    if len(points) == 0:
        return cost, min_sdf
    for i in range(n):
        diff = points[None, :, None, :] - centers[i][:, None, :, :]  # (k, P, S, 3)
        sdf = (np.sqrt((diff * diff).sum(-1)) - radius).min(-1)  # (k, P)
        cost[i] = (1.0 / np.maximum(sdf, eps)).sum()
        min_sdf[i] = sdf.min()
    return cost, min_sdf


def finite_rows(q: np.ndarray) -> np.ndarray:
    """``(N,)``: which trajectories of ``q (N, ...)`` hold only finite joint values. The others rank as
    colliding (SDF ``-inf``): NaN compares false with every margin, so a NaN chunk from a broken model
    would otherwise pass as clear wherever nothing is seen (no points: SDF ``+inf``) and reach the robot."""
    return np.isfinite(q).reshape(len(q), -1).all(axis=1)


def select(cost, min_sdf, final_q, goal, goal_slack: float,
           clearance: float = 0.0) -> tuple[int | None, np.ndarray, np.ndarray]:
    """Apply the selection rule. ``final_q (N, 14)``, ``goal (14,)``; a candidate is clear when its
    ``min_sdf`` exceeds ``clearance`` (m).

    Returns ``(winner or None, eligible (N,) bool, goal_error (N,))``.
    """
    cost = np.asarray(cost)
    clear = clearance_rule.is_clear(min_sdf, clearance)
    goal_error = np.linalg.norm(np.asarray(final_q, float) - np.asarray(goal, float), axis=-1)
    if not clear.any():
        return None, np.zeros(len(cost), bool), goal_error
    best = goal_error[clear].min()
    eligible = clear & (goal_error <= best + goal_slack)
    masked = np.where(eligible, cost, np.inf)
    return int(np.argmin(masked)), eligible, goal_error


class FastCost:
    """Exact costs with provably irrelevant point-sphere pairs skipped (see the module doc).

    Spheres of one moving link with one radius form a *group* (at most ``max_group`` spheres,
    split along their longest extent): within a group the minimum over squared distances is
    taken before the square root, and the group's bounding ball drives the pruning. Built
    once per robot model; :meth:`costs` is called once per tick.
    """

    def __init__(self, robot: RobotModel, eps: float = DEFAULT_EPS_M, max_group: int = 4, step_block: int = 5,
                 far_m: float = 0.5, far_stride: int = 1):
        if robot.spheres is None:
            raise ContractError("the ranker needs a robot model with its sphere file")
        self.robot = robot
        self.eps = float(eps)
        self.step_block = int(step_block)
        self.far_m = float(far_m)
        self.far_stride = int(far_stride)
        sp = robot.spheres
        moving = robot.moving_links()  # the head is held at zero by the runtime
        fixed = ~moving[sp.link]
        self.fixed_centers = robot.sphere_centers(np.zeros(robot.n_joints))[fixed]  # (F, 3)
        self.fixed_radius = sp.radius[fixed]
        groups = []
        for li in sorted({int(x) for x in sp.link[~fixed]}):
            for r in np.unique(sp.radius[sp.link == li]):
                groups += _split(np.flatnonzero((sp.link == li) & (sp.radius == r)), sp.center, max_group)
        self.groups = groups
        self.group_link = np.array([sp.link[g[0]] for g in groups])
        self.group_radius = np.array([sp.radius[g[0]] for g in groups])
        self.group_centroid = np.stack([sp.center[g].mean(0) for g in groups])  # (G, 3) link frame
        spread = [np.linalg.norm(sp.center[g] - c, axis=1) for g, c in zip(groups, self.group_centroid)]
        # every sphere surface point of the group lies within rho of its centroid ...
        self.group_rho = np.array([s.max() for s in spread]) + self.group_radius
        # ... and the nearest sphere centre sits this far from it (upper bound offset)
        self.group_near = np.array([s.min() for s in spread]) - self.group_radius
        self.last_pairs = 0  # point-sphere pairs evaluated by the last call (for benchmarks)

    def fixed_sdf(self, points: np.ndarray) -> np.ndarray:
        """``(P, 3) -> (P,)`` SDF to the fixed bodies alone (+inf if there are none)."""
        if len(self.fixed_radius) == 0:
            return np.full(len(points), np.inf)
        return (_distances(points, self.fixed_centers) - self.fixed_radius).min(1)

    def envelopes(self, q: np.ndarray, fk=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sphere centres ``(N, k, S, 3)`` and, per step and group, a ball around all N candidates'
        group centroids: centre ``(k, G, 3)`` and radius ``(k, G)`` (:func:`candidate_balls`, which
        the compiled kernel uses on its own centroids too)."""
        rot, trans = fk if fk is not None else self.robot.forward_kinematics(q)
        centers = self.robot.sphere_centers(q, fk=(rot, trans))
        gl = self.group_link
        gc = trans[:, :, gl, :] + np.einsum("nkgij,gj->nkgi", rot[:, :, gl], self.group_centroid)
        return (centers, *candidate_balls(gc))

    def costs(self, q: np.ndarray, points: np.ndarray, fk=None) -> tuple[np.ndarray, np.ndarray]:
        """``q (N, k, 14)``, ``points (P, 3)`` -> ``cost (N,)``, ``min_sdf (N,)`` (float64)."""
        q = np.asarray(q, float)
        points = np.asarray(points, np.float64)
        n, k = q.shape[:2]
        npts = len(points)
        if npts == 0:
            self.last_pairs = 0
            return np.zeros(n), np.full(n, np.inf)
        centers, env, env_r = self.envelopes(q, fk)
        gl = self.group_link
        # float32 is enough for the bounds: its rounding (well under a millimetre here) is
        # covered by _BOUND_SLACK, which only ever keeps more pairs
        dist = _distances(env.reshape(-1, 3).astype(np.float32), points.astype(np.float32))
        dist = dist.reshape(k, len(gl), npts)  # (k, G, P)
        lower = dist - (env_r + self.group_rho)[:, :, None]
        upper = dist + (env_r + self.group_near)[:, :, None]
        d_fixed = self.fixed_sdf(points)  # (P,)
        weight = None
        if self.far_stride > 1:
            # far field: points farther than far_m from every moving group at every step are
            # thinned to every far_stride-th, each standing for far_stride points
            keep, weight = thin_far(lower.min((0, 1)) > self.far_m, self.far_stride)
            points, d_fixed, lower, upper = points[keep], d_fixed[keep], lower[:, :, keep], upper[:, :, keep]
            npts = len(points)
        bound = np.minimum(upper.min(1), d_fixed) + _BOUND_SLACK  # (k, P)
        need = lower <= bound[:, None, :]  # (k, G, P)

        sdf = np.empty((npts, k, n), np.float32)  # point-major: a group's rows gather contiguously
        sdf[:] = d_fixed[:, None, None]
        pairs = len(self.fixed_radius) * npts
        ctn = centers.transpose(1, 2, 0, 3)  # (k, S, N, 3): candidates innermost
        # |p - c|^2 = [p, |p|^2, 1] . [-2c, 1, |c|^2]: one float32 matrix product per group and
        # block of steps, about the group's ball centre so that near pairs keep ~1e-5 relative
        # precision (pairs within 5 mm are redone in float64)
        for t0 in range(0, k, self.step_block):
            t1 = min(t0 + self.step_block, k)
            tb = t1 - t0
            block_need = need[t0:t1].any(0)  # (G, P): the union over the block's steps
            for g in np.flatnonzero(block_need.any(1)):
                idx = np.flatnonzero(block_need[g])
                spheres = self.groups[g]
                sg = len(spheres)
                o = env[t0:t1, g].mean(0)
                pl = points[idx] - o
                pa = np.empty((idx.size, 5), np.float32)
                pa[:, :3] = pl
                pa[:, 3] = (pl * pl).sum(1)
                pa[:, 4] = 1.0
                cl = ctn[t0:t1, spheres] - o  # (tb, Sg, N, 3)
                b = np.empty((5, tb, sg, n), np.float32)
                b[:3] = np.moveaxis(cl, -1, 0) * -2.0
                b[3] = 1.0
                b[4] = (cl * cl).sum(-1)
                b = b.reshape(5, tb * sg * n)
                full = (pa @ b).reshape(idx.size, tb, sg, n)
                d2 = np.array(full[:, :, 0])  # equal radii: the minimum is taken before the root,
                for j in range(1, sg):  # slice by slice (numpy reduces a short middle axis slowly)
                    np.minimum(d2, full[:, :, j], out=d2)
                np.maximum(d2, 0.0, out=d2)
                d = np.sqrt(d2, out=d2)
                d -= np.float32(self.group_radius[g])  # (I, tb, N)
                if d.min() < _REFINE_M:  # float32 rounding matters only near contact: redo in float64
                    close = np.nonzero(np.abs(d) < _REFINE_M)
                    diff = points[idx[close[0]]][:, None, :] - centers[close[2], t0 + close[1]][:, spheres]
                    d[close] = (np.sqrt((diff * diff).sum(-1)) - self.group_radius[g]).min(1)
                sub = sdf[idx, t0:t1]
                np.minimum(sub, d, out=sub)
                sdf[idx, t0:t1] = sub
                pairs += n * idx.size * sg * tb
        self.last_pairs = pairs
        inv = (1.0 / np.maximum(sdf, np.float32(self.eps))).sum(1, dtype=np.float64)  # (P, N)
        cost = inv.sum(0) if weight is None else weight @ inv
        return cost, sdf.min((0, 1)).astype(np.float64)


def candidate_balls(gc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group centroids of every candidate ``(N, k, G, 3)`` -> per step and group a ball around all
    N of them: centre ``(k, G, 3)`` and radius ``(k, G)``, what the numpy fast path prunes against
    (the kernel builds the same ball in its compiled placement, ``costkernel._place``)."""
    env = 0.5 * (gc.max(0) + gc.min(0))
    return env, np.sqrt(((gc - env) ** 2).sum(-1)).max(0)


def thin_far(far: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Far points (``far (P,)``) thinned to every ``stride``-th, each kept one standing for
    ``stride`` points: the rows to keep and their weights (1 near, ``stride`` far)."""
    keep = ~far | (np.cumsum(far) % stride == 0)
    return keep, np.where(far, float(stride), 1.0)[keep]


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``a (A, 3)``, ``b (B, 3) -> (A, B)`` in their dtype."""
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.sqrt(np.maximum(d2, 0.0))


def _split(idx: np.ndarray, centers: np.ndarray, max_group: int) -> list[np.ndarray]:
    """Split sphere indices into groups of at most ``max_group`` along their longest extent."""
    if len(idx) <= max_group:
        return [idx]
    c = centers[idx]
    axis = np.argmax(c.max(0) - c.min(0))
    order = idx[np.argsort(c[:, axis], kind="stable")]
    half = len(order) // 2
    return _split(order[:half], centers, max_group) + _split(order[half:], centers, max_group)


KINDS = ("auto", "kernel", "fast", "exact")


@dataclass(frozen=True)
class RankerConfig:
    """``[ranker]`` of the runtime configuration (docs/runtime.md, "Ranker")."""

    # "auto": the compiled kernel where numba is installed, else "fast" (numpy); "kernel", "fast",
    # "exact" (the reference) force one
    kind: str = setting("auto", choices=KINDS)
    eps_m: float = setting(DEFAULT_EPS_M, gt=0, le=0.1)  # SDF floor: clamped SDF of a touching or penetrating pair
    goal_slack_rad: float = setting(0.1, ge=0, le=100)  # keep candidates within this of the best final goal error
    # fast ranker: points beyond far_m thinned to every n-th, weight n; 1 = exact costs
    far_stride: int = setting(4, ge=1, le=64)
    far_m: float = setting(0.5, ge=0, le=10)
    # a candidate wins only if its smallest SDF exceeds this (m): room for what the sampled cloud misses
    clearance_m: float = setting(clearance_rule.MARGIN_M, ge=0, le=0.5)
    # poses checked per control step, from the current pose (robot/clearance.py; 1: the steps alone)
    substeps: int = setting(clearance_rule.SUBSTEPS, ge=1, le=8)


class Ranker:
    """Scores a batch of candidates and applies :func:`select`.

    ``kind``: ``"kernel"`` the compiled loop (``costkernel``, needs numba), ``"fast"`` the numpy
    fast path, ``"exact"`` the reference, ``"auto"`` the kernel where numba is installed and the
    numpy fast path otherwise. :attr:`kind` is the one in use after that choice."""

    def __init__(self, robot: RobotModel, kind: str = "auto", eps: float = DEFAULT_EPS_M,
                 goal_slack: float = 0.1, far_stride: int = 1, far_m: float = 0.5, clearance_m: float = 0.0,
                 substeps: int = 1):
        if kind not in KINDS:
            raise ValueError(f"ranker kind must be one of {', '.join(KINDS)}, got {kind!r}")
        from armor_runtime.planning import costkernel

        if kind == "auto":
            kind = "kernel" if costkernel.AVAILABLE else "fast"
        self.robot = robot
        self.kind = kind
        self.eps = float(eps)
        self.goal_slack = float(goal_slack)
        self.clearance = float(clearance_m)
        self.substeps = int(substeps)
        self._fast = FastCost(robot, eps, far_stride=far_stride, far_m=far_m)
        self._kernel = None
        if kind == "kernel":
            self._kernel = costkernel.KernelCost(self._fast)  # RuntimeError naming the extra without numba
            self._kernel.warmup()

    @classmethod
    def from_config(cls, table: RankerConfig, robot: RobotModel, where: str = "[ranker]") -> Ranker:
        """The configured ranker; ``kind = "kernel"`` without numba is an InputError starting with ``where``."""
        try:
            return cls(robot, table.kind, table.eps_m, table.goal_slack_rad, table.far_stride, table.far_m,
                       table.clearance_m, table.substeps)
        except RuntimeError as e:
            raise InputError(f"{where}: {e}") from None

    def costs(self, q: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``q (N, k, 14)``, ``points (P, 3)`` -> ``cost (N,)``, ``min_sdf (N,)``."""
        if self.kind == "kernel":
            return self._kernel.costs(q, points)
        if self.kind == "fast":
            return self._fast.costs(q, points)
        return exact_costs(self.robot.sphere_centers(q), self.robot.spheres.radius, points, self.eps)

    def min_sdf(self, q: np.ndarray, points: np.ndarray, q_now: np.ndarray | None = None) -> np.ndarray:
        """``q (N, k, 14)``, ``points (P, 3)`` -> each trajectory's smallest SDF ``(N,)`` over the poses
        the clearance rule checks (``robot/clearance.py``: the steps densified to ``substeps`` per
        step, from ``q_now`` when given): the clearance check of a shaped or recovery trajectory,
        which needs no cost (the kernel then prunes against the closest point found so far,
        several times faster than :meth:`costs`)."""
        return self._min_sdf(clearance_rule.driven(q_now, q, self.substeps), points)

    def _min_sdf(self, q: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The smallest SDF over exactly the poses ``q (N, T, 14)`` (``-inf`` for a non-finite one)."""
        ok = finite_rows(q)
        if not ok.all():
            out = np.full(len(q), -np.inf)
            if ok.any():
                out[ok] = self._min_sdf(q[ok], points)
            return out
        if q.shape[1] == 0:
            return np.full(len(q), np.inf)
        if self.kind == "kernel":
            return self._kernel.min_sdf(q, points)
        if self.kind == "fast":  # thinning drops only points beyond far_m: a clearance below it is unchanged
            return self._fast.costs(q, points)[1]
        return exact_costs(self.robot.sphere_centers(q), self.robot.spheres.radius, points, self.eps)[1]

    def is_clear(self, min_sdf) -> np.ndarray:
        """The clearance rule's test with this ranker's margin, for trajectories checked outside
        :meth:`rank` (the executor's shaped one): ``min_sdf`` above ``clearance_m``."""
        return clearance_rule.is_clear(min_sdf, self.clearance)

    def scored(self, q: np.ndarray, points: np.ndarray, q_now: np.ndarray | None = None):
        """``cost (N,)`` over the chunk's own steps (the paper's definition) and ``min_sdf (N,)`` over
        every pose the clearance rule checks (the steps, the poses between them, from ``q_now``)."""
        ok = finite_rows(q)
        if not ok.all():  # scored without them: the batched fast path would spread a NaN to every cost
            cost, min_sdf = np.full(len(q), np.inf), np.full(len(q), -np.inf)
            if ok.any():
                cost[ok], min_sdf[ok] = self.scored(q[ok], points, q_now)
            return cost, min_sdf
        cost, min_sdf = self.costs(q, points)
        if self.substeps > 1 and len(points):
            min_sdf = np.minimum(min_sdf, self._min_sdf(clearance_rule.intermediate(q_now, q, self.substeps), points))
        return cost, min_sdf

    def rank(self, q: np.ndarray, points: np.ndarray, goal: np.ndarray, q_now: np.ndarray | None = None) -> Ranking:
        """Score ``q (N, k, 14)`` against ``points (P, 3)`` and choose; ``goal (14,)``.

        Whether a candidate is clear covers every pose of the clearance rule (:meth:`scored`)."""
        cost, min_sdf = self.scored(q, points, q_now)
        winner, eligible, goal_error = select(cost, min_sdf, q[:, -1, :], goal, self.goal_slack,
                                              self.clearance)
        return Ranking(cost, min_sdf, min_sdf <= 0, goal_error, eligible, winner)
