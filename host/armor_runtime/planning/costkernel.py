"""The ranker's exact cost as one compiled loop (numba), with the numpy fast path as fallback.

Why a kernel: the numpy fast path (``ranker.FastCost``) does the right arithmetic but pays
Python and temporary-array overhead per link group and block of steps (59 ms for N = 32 x
15 steps x 2 560 points on the 2-core CI machine against a 20 ms share of the tick). The work
itself is about 1.2 M point-step-candidate SDF values, each the minimum over a handful of
spheres once the provably irrelevant ones are pruned: a few milliseconds of one core in a
compiled loop.

What it computes is the definition in ``ranker.py`` (float64 for every distance that enters a
cost, no thinning unless point weights are given): for every step ``t`` and point ``p``

1. the SDF to the fixed bodies (torso, pelvis, legs, head: no arm joint moves them), once per
   point;
2. stage 1, all candidates at once: per moving link group ``g`` (one link, one radius, at most
   4 spheres), a ball around that group's centroid over all N candidates (centre ``E``, radius
   ``R``) and every sphere surface within ``rho`` of the centroid: ``|p - E| - R - rho`` bounds
   the group's SDF from below for every candidate and ``|p - E| + R + near`` from above; groups
   whose lower bound exceeds the smallest upper bound (or the fixed bodies' SDF) are dropped;
3. stage 2, per candidate: the surviving groups' own centroids give each candidate its bounds
   (``|p - c_n| - rho`` and ``|p - c_n| + near``); a group is evaluated only if some
   candidate's lower bound does not exceed that candidate's smallest upper bound. The bounds
   are float32 with a 0.1 mm slack (they only prune; the slack can only keep more groups);
4. for every candidate, the minimum over the remaining groups' squared sphere distances
   (equal radius within a group: one root per group), candidates innermost so the loop is
   SIMD over N.

Stage 2 exists because stage 1's ball spans every candidate's pose: with 32 diverse candidates
it kept about three times more sphere pairs than the candidates need (``bench_ranker``). Sphere
centres, group centroids and the per-step balls are placed from the link poses by one
compiled pass that reads the forward kinematics' strided output in place; the numpy gather,
transposes and reductions it replaced took longer than the ranking.

``numba`` is optional (the ``[fast]`` extra; wheels for x86-64 and aarch64, i.e. the Jetson):
:data:`AVAILABLE` says whether the kernel can run. The first call compiles (about 2 s, then
cached on disk under ``__pycache__`` or ``NUMBA_CACHE_DIR``), so :meth:`KernelCost.warmup`
runs at start-up, never in a tick.
"""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np

from armor_runtime.planning.ranker import thin_far

try:  # optional: the runtime falls back to the numpy fast path without it
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised only where numba is absent
    numba = None
    AVAILABLE = False

_BOUND_SLACK = 1e-9  # float64 rounding of the bounds; only ever keeps more groups
_PRUNE_SLACK32 = 1e-4  # m: the float32 per-candidate bounds (rounding ~1e-6 m at 10 m); only keeps more


def _place(rot, trans, sphere_link, sphere_local, group_link, group_local):
    """Link poses ``rot (N, k, L, 3, 3)``, ``trans (N, k, L, 3)`` -> what the kernels read, in their
    layouts: the moving spheres' centres ``(k, S, 3, N)`` (kernel order, candidates innermost),
    the groups' centroids per candidate ``(k, G, 3, N)`` (float32: pruning only) and, per step
    and group, the ball around all N centroids: centre ``(k, 3, G)``, radius ``(k, G)``.
    One pass: the numpy transposes and reductions it replaced took longer than the placing."""
    n, k = rot.shape[0], rot.shape[1]
    ns, ng = sphere_link.shape[0], group_link.shape[0]
    ctr = np.empty((k, ns, 3, n))
    gcn = np.empty((k, ng, 3, n), np.float32)
    env = np.empty((k, 3, ng))
    env_r = np.empty((k, ng))
    gc = np.empty((3, n))
    for t in range(k):
        for s in range(ns):
            li = sphere_link[s]
            lx, ly, lz = sphere_local[s, 0], sphere_local[s, 1], sphere_local[s, 2]
            for a in range(3):
                for c in range(n):
                    ctr[t, s, a, c] = (trans[c, t, li, a] + rot[c, t, li, a, 0] * lx
                                       + rot[c, t, li, a, 1] * ly + rot[c, t, li, a, 2] * lz)
        for g in range(ng):
            li = group_link[g]
            lx, ly, lz = group_local[g, 0], group_local[g, 1], group_local[g, 2]
            for a in range(3):
                lo, hi = np.inf, -np.inf
                for c in range(n):
                    v = (trans[c, t, li, a] + rot[c, t, li, a, 0] * lx
                         + rot[c, t, li, a, 1] * ly + rot[c, t, li, a, 2] * lz)
                    gc[a, c] = v
                    gcn[t, g, a, c] = v
                    lo = min(lo, v)
                    hi = max(hi, v)
                env[t, a, g] = 0.5 * (lo + hi)
            r2 = 0.0
            for c in range(n):
                dx = gc[0, c] - env[t, 0, g]
                dy = gc[1, c] - env[t, 1, g]
                dz = gc[2, c] - env[t, 2, g]
                r2 = max(r2, dx * dx + dy * dy + dz * dz)
            env_r[t, g] = np.sqrt(r2)
    return ctr, gcn, env, env_r


def _group_min2(ctr, t, s0, s1, px, py, pz, best2):
    """``best2[i]``: the smallest squared distance from the point to spheres ``s0 .. s1 - 1`` of
    candidate ``i`` at step ``t`` (``ctr (k, S, 3, N)``; candidates innermost: SIMD over N)."""
    n = best2.shape[0]
    for i in range(n):
        best2[i] = np.inf
    for s in range(s0, s1):
        cx, cy, cz = ctr[t, s, 0], ctr[t, s, 1], ctr[t, s, 2]
        for i in range(n):
            dx = px - cx[i]
            dy = py - cy[i]
            dz = pz - cz[i]
            best2[i] = min(best2[i], dx * dx + dy * dy + dz * dz)


def _kernel(points, weight, d_fixed, env, env_r, rho, near, ctr, gcn, grp_start, grp_radius, eps):
    """points (P,3), weight (P,), d_fixed (P,), env (k,3,G), env_r (k,G), rho (G,), near (G,),
    ctr (k,S,3,N) moving sphere centres grouped contiguously, gcn (k,G,3,N) the groups' centroids
    per candidate, grp_start (G+1,), grp_radius (G,)
    -> cost (N,), min_sdf (N,), pairs (int: point-sphere-candidate distances evaluated)."""
    npts = points.shape[0]
    k, ngrp = env_r.shape
    n = ctr.shape[3]
    cost = np.zeros(n)
    min_sdf = np.full(n, np.inf)
    sdf = np.empty(n)
    best2 = np.empty(n)
    cand_bound = np.empty(n, np.float32)
    lower = np.empty(ngrp)
    upper = np.empty(ngrp)
    kept = np.empty(ngrp, np.int64)
    dist = np.empty((ngrp, n), np.float32)
    pairs = 0
    for t in range(k):
        ex, ey, ez, er = env[t, 0], env[t, 1], env[t, 2], env_r[t]
        for p in range(npts):
            px, py, pz = points[p, 0], points[p, 1], points[p, 2]
            for g in range(ngrp):  # groups innermost: SIMD over the group bounds
                dx = px - ex[g]
                dy = py - ey[g]
                dz = pz - ez[g]
                d = np.sqrt(dx * dx + dy * dy + dz * dz)
                lower[g] = d - er[g] - rho[g]
                upper[g] = d + er[g] + near[g]
            bound = d_fixed[p]
            for g in range(ngrp):
                bound = min(bound, upper[g])
            bound += _BOUND_SLACK
            df = d_fixed[p]
            # stage 1, all candidates at once: groups that may hold some candidate's minimum
            nk = 0
            for g in range(ngrp):
                if lower[g] <= bound:
                    kept[nk] = g
                    nk += 1
            # stage 2, per candidate: the kept groups' centroid distances give each candidate its
            # own, much tighter bound (the stage-1 ball spans every candidate's pose)
            # (float32: it only prunes, and the slack covers its rounding many times over)
            qx, qy, qz = np.float32(px), np.float32(py), np.float32(pz)
            for i in range(n):
                cand_bound[i] = np.float32(min(df, 1e30))
            for j in range(nk):
                g = kept[j]
                cx, cy, cz = gcn[t, g, 0], gcn[t, g, 1], gcn[t, g, 2]
                ng = np.float32(near[g])
                for i in range(n):
                    dx = qx - cx[i]
                    dy = qy - cy[i]
                    dz = qz - cz[i]
                    d = np.sqrt(dx * dx + dy * dy + dz * dz)
                    dist[j, i] = d
                    cand_bound[i] = min(cand_bound[i], d + ng)
            for i in range(n):
                sdf[i] = df
                cand_bound[i] += np.float32(_PRUNE_SLACK32)
            for j in range(nk):
                g = kept[j]
                rg = np.float32(rho[g])
                needed = False
                for i in range(n):
                    needed |= dist[j, i] - rg <= cand_bound[i]
                if not needed:
                    continue  # no candidate's minimum can be in this group
                s0, s1 = grp_start[g], grp_start[g + 1]
                _group_min2(ctr, t, s0, s1, px, py, pz, best2)
                pairs += (s1 - s0) * n
                r = grp_radius[g]
                for i in range(n):  # one radius per group: one root per group and candidate
                    sdf[i] = min(sdf[i], np.sqrt(best2[i]) - r)
            w = weight[p]
            for i in range(n):
                d = sdf[i]
                min_sdf[i] = min(min_sdf[i], d)
                cost[i] += w / max(d, eps)
    return cost, min_sdf, pairs


def _min_sdf_kernel(points, d_fixed, env, env_r, rho, ctr, gcn, grp_start, grp_radius, link_start, link_ball):
    """The smallest SDF per candidate over every step and point, nothing else: a group matters
    only where it could come closer than the candidate's smallest SDF found so far, so once
    one close point is known, almost every other point-step is settled by one bound per link
    (``link_ball (k, L, 4)``: centre and radius around the link's groups ``link_start[l]`` to
    ``link_start[l + 1]``)."""
    npts = points.shape[0]
    k, ngrp = env_r.shape
    n = ctr.shape[3]
    fixed = np.inf
    for p in range(npts):
        fixed = min(fixed, d_fixed[p])
    min_sdf = np.full(n, fixed)
    best2 = np.empty(n)
    lower = np.empty(ngrp)
    for t in range(k):
        ex, ey, ez, er = env[t, 0], env[t, 1], env[t, 2], env_r[t]
        for p in range(npts):
            px, py, pz = points[p, 0], points[p, 1], points[p, 2]
            loosest = min_sdf[0]
            for i in range(1, n):
                loosest = max(loosest, min_sdf[i])
            loosest += _BOUND_SLACK
            qx, qy, qz = np.float32(px), np.float32(py), np.float32(pz)
            for li in range(link_start.shape[0] - 1):
                dx = px - link_ball[t, li, 0]
                dy = py - link_ball[t, li, 1]
                dz = pz - link_ball[t, li, 2]
                if np.sqrt(dx * dx + dy * dy + dz * dz) - link_ball[t, li, 3] > loosest:
                    continue  # no group of this link comes closer than what each candidate has
                g0, g1 = link_start[li], link_start[li + 1]
                for g in range(g0, g1):  # SIMD over the link's group bounds
                    dx = px - ex[g]
                    dy = py - ey[g]
                    dz = pz - ez[g]
                    lower[g] = np.sqrt(dx * dx + dy * dy + dz * dz) - er[g] - rho[g]
                for g in range(g0, g1):
                    if lower[g] > loosest:
                        continue  # closer to no candidate than what each has already
                    cx, cy, cz = gcn[t, g, 0], gcn[t, g, 1], gcn[t, g, 2]
                    rg = np.float32(rho[g] + _PRUNE_SLACK32)
                    needed = False
                    for i in range(n):  # per candidate, float32 (pruning only)
                        dx = qx - cx[i]
                        dy = qy - cy[i]
                        dz = qz - cz[i]
                        needed |= np.sqrt(dx * dx + dy * dy + dz * dz) - rg <= min_sdf[i]
                    if not needed:
                        continue
                    _group_min2(ctr, t, grp_start[g], grp_start[g + 1], px, py, pz, best2)
                    r = grp_radius[g]
                    for i in range(n):
                        min_sdf[i] = min(min_sdf[i], np.sqrt(best2[i]) - r)
    return min_sdf


def _point_sdf(points, cx, cy, cz, radius):
    """``(P, 3)`` -> ``(P,)`` distance to the nearest of the given spheres (coordinates as arrays:
    SIMD over the spheres); +inf without any. The fixed bodies' SDF and perception's self-filter."""
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        px, py, pz = points[p, 0], points[p, 1], points[p, 2]
        best = np.inf
        for s in range(radius.shape[0]):
            dx = px - cx[s]
            dy = py - cy[s]
            dz = pz - cz[s]
            best = min(best, np.sqrt(dx * dx + dy * dy + dz * dz) - radius[s])
        out[p] = best
    return out


def _axis_index(sorted_vals, mids, half, x):
    """The nearest ray coordinate's position in ``sorted_vals`` (binary search on the midpoints),
    or -1 beyond half a zone."""
    lo, hi = 0, mids.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if mids[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo if abs(x - sorted_vals[lo]) <= half else -1


def _zone_view(points, rot, trans, u_sorted, u_order, u_mids, half_u, v_sorted, v_order, v_mids, half_v,
               width, depth, usable, obstacle, tol_abs, tol_rel):
    """Per point: some fresh zone measures beyond it (seen through), or an obstacle zone measures
    its own depth (seen now): memory.py's test, one pass over points x sensors."""
    npts, nsens = points.shape[0], rot.shape[0]
    through = np.zeros(npts, np.bool_)
    seen = np.zeros(npts, np.bool_)
    for k in range(npts):
        for m in range(nsens):
            dx = points[k, 0] - trans[m, 0]
            dy = points[k, 1] - trans[m, 1]
            dz = points[k, 2] - trans[m, 2]
            lz = rot[m, 0, 2] * dx + rot[m, 1, 2] * dy + rot[m, 2, 2] * dz
            if lz <= 0.0:
                continue
            iu = _axis_index(u_sorted, u_mids, half_u, (rot[m, 0, 0] * dx + rot[m, 1, 0] * dy + rot[m, 2, 0] * dz) / lz)
            iv = _axis_index(v_sorted, v_mids, half_v, (rot[m, 0, 1] * dx + rot[m, 1, 1] * dy + rot[m, 2, 1] * dz) / lz)
            if iu < 0 or iv < 0:
                continue
            zone = v_order[iv] * width + u_order[iu]
            if not usable[m, zone]:
                continue
            d = depth[m, zone]
            tol = tol_abs + tol_rel * lz
            if d > lz + tol:
                through[k] = True
                seen[k] = False  # seen through wins: the point goes
                break
            if obstacle[m, zone] and abs(d - lz) <= tol:
                seen[k] = True
    return through, seen


def zone_view(points, rot, trans, cols, rows, width, depth, usable, obstacle, tol_abs, tol_rel):
    """Compiled :meth:`armor_runtime.planning.memory.ObstacleMemory` visibility test for a grid
    whose sensors share one optics (``cols``, ``rows``: its two axes) -> ``(through, seen)``."""
    f64 = np.float64
    return _zone_view_jit(np.ascontiguousarray(points, f64), np.ascontiguousarray(rot, f64),
                          np.ascontiguousarray(trans, f64), cols.sorted, cols.order, cols.mid, float(cols.half),
                          rows.sorted, rows.order, rows.mid, float(rows.half), int(width),
                          np.ascontiguousarray(depth, f64), np.ascontiguousarray(usable, np.bool_),
                          np.ascontiguousarray(obstacle, np.bool_), float(tol_abs), float(tol_rel))


def _far_points(points, env, env_r, rho, far_m):
    """(P,) bool: points farther than ``far_m`` from every moving group's bound at every step.

    A ball per group around its bounds at all steps settles most points with one test per
    group (farther than ``far_m`` from that ball is farther at every step); only the rest are
    tested step by step, with the same result."""
    npts = points.shape[0]
    k, ngrp = env_r.shape
    ball = np.empty((ngrp, 4))
    for g in range(ngrp):
        for a in range(3):
            lo, hi = np.inf, -np.inf
            for t in range(k):
                lo = min(lo, env[t, a, g])
                hi = max(hi, env[t, a, g])
            ball[g, a] = 0.5 * (lo + hi)
        r = 0.0
        for t in range(k):
            dx = env[t, 0, g] - ball[g, 0]
            dy = env[t, 1, g] - ball[g, 1]
            dz = env[t, 2, g] - ball[g, 2]
            r = max(r, np.sqrt(dx * dx + dy * dy + dz * dz) + env_r[t, g] + rho[g])
        ball[g, 3] = r
    far = np.ones(npts, np.bool_)
    for p in range(npts):
        px, py, pz = points[p, 0], points[p, 1], points[p, 2]
        coarse = True
        for g in range(ngrp):
            dx = px - ball[g, 0]
            dy = py - ball[g, 1]
            dz = pz - ball[g, 2]
            coarse &= np.sqrt(dx * dx + dy * dy + dz * dz) - ball[g, 3] > far_m
        if coarse:
            continue
        for t in range(k):
            for g in range(ngrp):
                dx = px - env[t, 0, g]
                dy = py - env[t, 1, g]
                dz = pz - env[t, 2, g]
                if np.sqrt(dx * dx + dy * dy + dz * dz) - env_r[t, g] - rho[g] <= far_m:
                    far[p] = False
                    break
            if not far[p]:
                break
    return far


def _fk(q, slot, parent, order, basis, zero, out):
    """The body of :func:`forward_kinematics`: ``q (B, n)`` -> ``out (B, L, 3, 4)``."""
    nb, nq = q.shape
    loc = np.empty(16)
    for b in range(nb):
        out[b] = zero
        for ii in range(order.shape[0]):
            lk = order[ii]
            p = parent[lk]
            a = q[b, slot[lk]] if slot[lk] < nq else 0.0
            s1, s2 = np.sin(a), 1.0 - np.cos(a)
            for e in range(16):
                loc[e] = basis[lk, 0, e] + s1 * basis[lk, 1, e] + s2 * basis[lk, 2, e] + a * basis[lk, 3, e]
            for r in range(3):  # [R | t] of the parent times the local 4 x 4 (last row 0 0 0 1)
                p0, p1, p2, p3 = out[b, p, r, 0], out[b, p, r, 1], out[b, p, r, 2], out[b, p, r, 3]
                for c in range(4):
                    out[b, lk, r, c] = p0 * loc[c] + p1 * loc[4 + c] + p2 * loc[8 + c] + p3 * loc[12 + c]


def forward_kinematics(robot, q: np.ndarray, tables: dict | None = None,
                       buffers: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``robot.forward_kinematics(q)`` (head at zero) compiled: ``(..., L, 3, 3)``, ``(..., L, 3)``.

    Why: the refinement's iterations each need the links of ``seeds x steps x substeps`` poses,
    and numpy's level-by-level matmuls (about 0.6 ms for 240 poses) were half of an iteration.
    ``tables``: ``robot.fk_tables()``, computed once by the caller. Falls back to the robot's
    own numpy FK without numba. ``buffers``: a dict the caller keeps, holding one output array
    per batch size: the result is a view of it, valid until the next call with that dict (a
    fresh 0.7 MB array each call cost more in page faults than the FK itself)."""
    q = np.asarray(q, float)
    if not AVAILABLE:
        return robot.forward_kinematics(q)
    t = tables if tables is not None else robot.fk_tables()
    flat = np.ascontiguousarray(q.reshape(-1, q.shape[-1]))
    shape = (len(flat),) + t["zero"].shape
    out = None if buffers is None else buffers.get(shape)
    if out is None:
        out = np.empty(shape)
        if buffers is not None:
            buffers[shape] = out
    _fk_jit(flat, t["slot"], t["parent"], t["order"], t["basis"], t["zero"], out)
    out = out.reshape(q.shape[:-1] + t["zero"].shape)
    return out[..., :3], out[..., 3]


def point_sdf(points: np.ndarray, centers: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``points (P, 3)``, sphere ``centers (S, 3)``, ``radius (S,)`` -> ``(P,)`` SDF: compiled, one pass
    without the ``(P, S)`` temporaries of the matrix form; the matrix form without numba.
    Perception's self-filter and recovery's clearance direction."""
    if not AVAILABLE:
        pts = np.asarray(points, np.float64)
        c = np.asarray(centers, np.float64)
        d2 = (pts * pts).sum(1)[:, None] + (c * c).sum(1)[None] - 2.0 * (pts @ c.T)
        return (np.sqrt(np.maximum(d2, 0.0)) - radius).min(1)
    c = np.ascontiguousarray(np.asarray(centers, np.float64).T)
    return _point_sdf_jit(np.ascontiguousarray(points, np.float64), c[0], c[1], c[2],
                          np.ascontiguousarray(radius, np.float64))


if AVAILABLE:
    # fastmath without nnan/ninf: the loop relies on +inf as "no sphere yet"
    _FLAGS = {"nsz", "arcp", "contract", "reassoc"}
    def _jit(fn, **opts):
        """Compiled with an on-disk cache where numba finds a writable place for one (the
        service sets NUMBA_CACHE_DIR under its state directory), else without: never fail."""
        try:
            return numba.njit(cache=True, **opts)(fn)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return numba.njit(cache=False, **opts)(fn)

    # nogil: the ingest readers (and the demo's simulated world) keep running during the ranking
    # the kernels below call it by its global name, so it must be compiled first (and is inlined)
    _group_min2 = numba.njit(inline="always", fastmath=_FLAGS, error_model="numpy", boundscheck=False)(_group_min2)
    _kernel_jit = _jit(_kernel, nogil=True, fastmath=_FLAGS, error_model="numpy", boundscheck=False)
    _point_sdf_jit = _jit(_point_sdf, nogil=True, fastmath=_FLAGS, error_model="numpy", boundscheck=False)
    _min_sdf_jit = _jit(_min_sdf_kernel, nogil=True, fastmath=_FLAGS, error_model="numpy", boundscheck=False)
    _place_jit = _jit(_place, nogil=True, fastmath=_FLAGS, boundscheck=False)
    _axis_index = numba.njit(inline="always", boundscheck=False)(_axis_index)
    _zone_view_jit = _jit(_zone_view, nogil=True, boundscheck=False)
    _far_jit = _jit(_far_points, nogil=True)
    _fk_jit = _jit(_fk, nogil=True, boundscheck=False)


class KernelCost:
    """Same interface and costs as ``ranker.FastCost`` (built from it: groups, bounds, fixed
    bodies), computed by the compiled loop. Raises ``RuntimeError`` without numba."""

    def __init__(self, fast):
        if not AVAILABLE:
            raise RuntimeError("the compiled ranker kernel needs numba (pip install 'armor-runtime[fast]')")
        self.fast = fast
        self.robot = fast.robot
        self.eps = fast.eps
        self.far_m = fast.far_m
        self.far_stride = fast.far_stride
        order = np.concatenate(fast.groups)
        self.order = order  # moving spheres, group by group
        sizes = np.array([len(g) for g in fast.groups])
        self.grp_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        sp = self.robot.spheres
        self.sphere_link = np.ascontiguousarray(sp.link[order], np.int64)
        self.sphere_local = np.ascontiguousarray(sp.center[order], np.float64)
        self.group_link = np.ascontiguousarray(fast.group_link, np.int64)
        self.group_local = np.ascontiguousarray(fast.group_centroid, np.float64)
        fc = np.ascontiguousarray(fast.fixed_centers.T, np.float64)
        self._fixed = (fc[0], fc[1], fc[2], np.ascontiguousarray(fast.fixed_radius, np.float64))
        # groups of one link are contiguous (FastCost builds them link by link)
        change = np.flatnonzero(np.diff(self.group_link)) + 1
        self.link_start = np.concatenate([[0], change, [len(self.group_link)]]).astype(np.int64)
        self.last_pairs = 0
        self._fk_tables = self.robot.fk_tables()
        self._fk_local = threading.local()  # .buffers: FK outputs, one set per thread (forward_kinematics)

    def warmup(self) -> None:
        """Compile (or load the cached compilation) before the first tick."""
        q = np.zeros((1, 1, self.robot.n_joints))
        point = np.array([[1.0, 0.0, 0.0]])
        self.costs(q, point)
        self.min_sdf(q, point)
        point_sdf(point, point, np.ones(1))  # also perception's self-filter: compiled here, not in a tick
        axis = SimpleNamespace(sorted=np.zeros(1), order=np.zeros(1, np.int64), mid=np.zeros(0), half=1.0)  # one zone
        one = np.ones((1, 1))
        zone_view(point, np.eye(3)[None], np.zeros((1, 3)), axis, axis, 1, one, one > 0, one > 0, 0.02, 0.03)  # memory

    def _prepare(self, q: np.ndarray, fk):
        """Sphere centres ``(k, S, 3, N)``, per-candidate group centroids ``(k, G, 3, N)``
        (float32, pruning only) and the ball around all candidates' centroids per step and
        group: centre ``(k, 3, G)``, radius ``(k, G)``."""
        if fk is None:
            if not hasattr(self._fk_local, "buffers"):
                self._fk_local.buffers = {}
            fk = forward_kinematics(self.robot, q, self._fk_tables, self._fk_local.buffers)
        rot, trans = fk
        # FK's strided views, read in place: a contiguous copy took longer than the placing itself
        return _place_jit(np.asarray(rot, np.float64), np.asarray(trans, np.float64), self.sphere_link,
                          self.sphere_local, self.group_link, self.group_local)

    def costs(self, q: np.ndarray, points: np.ndarray, fk=None) -> tuple[np.ndarray, np.ndarray]:
        """``q (N, k, 14)``, ``points (P, 3)`` -> ``cost (N,)``, ``min_sdf (N,)`` (float64)."""
        f = self.fast
        q = np.asarray(q, float)
        points = np.ascontiguousarray(points, np.float64)
        n, k = q.shape[:2]
        if len(points) == 0:
            self.last_pairs = 0
            return np.zeros(n), np.full(n, np.inf)
        ctr, gcn, env, env_r = self._prepare(q, fk)
        d_fixed = _point_sdf_jit(points, *self._fixed)
        weight = np.ones(len(points))
        if self.far_stride > 1:
            keep, weight = thin_far(_far_jit(points, env, env_r, f.group_rho, self.far_m), self.far_stride)
            points, d_fixed = np.ascontiguousarray(points[keep]), d_fixed[keep]
        cost, min_sdf, pairs = _kernel_jit(points, weight, np.ascontiguousarray(d_fixed, np.float64), env, env_r,
                                           f.group_rho, f.group_near, ctr, gcn, self.grp_start, f.group_radius,
                                           self.eps)
        self.last_pairs = int(pairs) + len(f.fixed_radius) * len(points)
        return cost, min_sdf

    def min_sdf(self, q: np.ndarray, points: np.ndarray, fk=None) -> np.ndarray:
        """``q (N, k, 14)``, ``points (P, 3)`` -> the smallest SDF of each candidate ``(N,)`` over every
        point (never thinned: :meth:`costs` gives the same unless its thinning dropped the minimum,
        which then lies beyond ``far_m``), for checks that need only the clearance."""
        f = self.fast
        q = np.asarray(q, float)
        points = np.ascontiguousarray(points, np.float64)
        if len(points) == 0:
            return np.full(q.shape[0], np.inf)
        ctr, gcn, env, env_r = self._prepare(q, fk)
        reach = env_r + f.group_rho  # (k, G): every surface of group g within this of env[:, :, g]
        lo = np.minimum.reduceat(env - reach[:, None], self.link_start[:-1], axis=2)  # (k, 3, L)
        hi = np.maximum.reduceat(env + reach[:, None], self.link_start[:-1], axis=2)
        centre = 0.5 * (lo + hi)
        link_of_group = np.repeat(np.arange(len(self.link_start) - 1), np.diff(self.link_start))
        radius = np.sqrt(((env - centre[:, :, link_of_group]) ** 2).sum(1)) + reach  # (k, G)
        ball = np.concatenate([centre.transpose(0, 2, 1),
                               np.maximum.reduceat(radius, self.link_start[:-1], axis=1)[:, :, None]], axis=2)
        return _min_sdf_jit(points, _point_sdf_jit(points, *self._fixed), env, env_r, f.group_rho,
                            ctr, gcn, self.grp_start, f.group_radius, self.link_start, np.ascontiguousarray(ball))
