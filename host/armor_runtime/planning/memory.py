"""Obstacle memory: what the sensors saw a moment ago and cannot see now stays in the cloud.

Why it exists: 40 narrow sensors on the arms see a surface only while some zone points at it.
A hand lowered towards a table hides the part of the table under it from every other sensor,
and its own sensors look past it, so the table under the hand drops out of the cloud exactly
when the hand gets close, and the ranker finds candidates that sink into it "clear". In
`armor demo` the table under the hand was in the cloud in 201 of the 268 ticks before the
contact and absent in the last 2.7 s (docs/runtime.md, "Obstacle memory").

The memory keeps one point per voxel (the newest observation) in the base frame for
``horizon_s`` and adds back what no sensor sees now: a remembered point that a fresh zone
measures at its own depth is left to the current frame's point (copies placed from other
poses, each with its own noise and zone footprint, would thicken a surface in view). A
remembered point is forgotten when

- it is older than the horizon;
- a fresh zone now **sees through it**: the point projects into that zone and the zone
  measures a depth beyond it (a moved or removed obstacle is cleared as soon as a sensor looks
  at the place again);
- the robot occupies it now (it lies inside a collision sphere: it moved away unseen, or it
  was a self-return placed wrongly). A remembered point between the robot and the self-filter's
  margin is kept: it was farther than the margin when it was seen, so it is no self-return, and
  that shell is exactly where the self-filter hides a surface the hand approaches;
- time runs backwards (another episode or a replay restarted).

It assumes the base frame does not move relative to the scene within the horizon (the arms
move, the torso stands): on a robot that walks or turns its torso, set ``memory_s = 0``.
"""

from __future__ import annotations

import numpy as np

from armor_runtime.core.errors import ContractError
from armor_runtime.planning import costkernel

_OFFSET = 1 << 20  # voxel indices are shifted by this into [0, 2^21) per axis before packing


def _voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    idx = np.floor(points / voxel).astype(np.int64) + _OFFSET
    idx = np.clip(idx, 0, (1 << 21) - 1)  # points farther than ~20 km share the edge voxel
    return (idx[:, 0] << 42) | (idx[:, 1] << 21) | idx[:, 2]


class ZoneGrid:
    """The inverse of a constellation's zone rays: which zone of each sensor a point lies in.

    Both sensor kinds have separable rays (zone ``row * W + col``: ``u`` depends on the column
    only, ``v`` on the row only, optics.py), so a point's zone is the nearest column and the
    nearest row, or none when it lies beyond half a zone outside the field of view."""

    def __init__(self, rays: np.ndarray, width: int, height: int):
        m = rays.shape[0]
        if rays.shape[1] != width * height:
            raise ContractError(f"zone grid: {rays.shape[1]} rays per sensor, expected {width} x {height}")
        grid = rays.reshape(m, height, width, 3)
        u, v = grid[:, 0, :, 0], grid[:, :, 0, 1]  # (M, W), (M, H)
        if not (np.allclose(grid[..., 0], u[:, None, :]) and np.allclose(grid[..., 1], v[:, :, None])):
            raise ContractError("zone grid: the rays are not separable into columns and rows")
        self.width = width
        # One axis pair for all sensors when they share their optics (every shipped rig), else one each.
        shared = np.allclose(u, u[:1]) and np.allclose(v, v[:1])
        self.cols = [_Axis(a) for a in (u[:1] if shared else u)]
        self.rows = [_Axis(a) for a in (v[:1] if shared else v)]

    def zones(self, local: np.ndarray) -> np.ndarray:
        """``local (M, K, 3)`` points in each sensor's frame -> ``(M, K)`` zone index, -1 outside."""
        z = local[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = local[..., 0] / z, local[..., 1] / z
        if len(self.cols) == 1:
            u, v, z = u[None], v[None], z[None]  # one pass over every sensor's points
        out = np.empty(z.shape, int)
        for m, (cols, rows) in enumerate(zip(self.cols, self.rows, strict=True)):
            col, ok_c = cols.nearest(u[m])
            row, ok_r = rows.nearest(v[m])
            out[m] = np.where((z[m] > 0) & ok_c & ok_r, row * self.width + col, -1)
        return out.reshape(local.shape[:-1])


class _Axis:
    """One sensor's ray coordinates along one image axis: nearest index, and whether it is within half a zone."""

    def __init__(self, values: np.ndarray):
        self.order = np.argsort(values)
        self.sorted = values[self.order]
        gaps = np.diff(self.sorted)
        self.half = gaps.max() / 2 if len(gaps) else np.inf
        self.mid = (self.sorted[1:] + self.sorted[:-1]) / 2  # boundaries between neighbouring zones

    def nearest(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = np.searchsorted(self.mid, x)  # NaN sorts last: rejected by the bound below
        return self.order[i], np.abs(x - self.sorted[i]) <= self.half


class ObstacleMemory:
    """Remembered obstacle points (base frame), one per ``voxel_m`` voxel, for ``horizon_s``."""

    def __init__(self, grid: ZoneGrid, horizon_s: float, voxel_m: float = 0.02, max_points: int = 4000,
                 see_through_m: float = 0.02, see_through_rel: float = 0.03,
                 workspace: tuple[np.ndarray, float] | None = None):
        if voxel_m <= 0 or max_points < 1:
            raise ContractError(f"obstacle memory: voxel {voxel_m!r} m, max_points {max_points!r}")
        self.grid = grid
        self.horizon = float(horizon_s)
        self.voxel = float(voxel_m)
        self.max_points = int(max_points)
        self.tol_abs = float(see_through_m)  # a zone must measure this much beyond a point to clear it
        self.tol_rel = float(see_through_rel)  # ... plus this share of the point's depth (ToF accuracy)
        # Only points the arms can reach are remembered (a ball round everything they can sweep).
        self.workspace = None if workspace is None else (np.asarray(workspace[0], float), float(workspace[1]))
        self.forget()

    def forget(self) -> None:
        self.points = np.zeros((0, 3))
        self.times = np.zeros(0)
        self.sensor = np.zeros(0, int)
        self.last_t = -np.inf

    def __len__(self) -> int:
        return len(self.points)

    def recall(self, t: float, current: np.ndarray, depth: np.ndarray, usable: np.ndarray, obstacle: np.ndarray,
               rot: np.ndarray, trans: np.ndarray, body_sdf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Prune the memory for the frame at ``t`` and return the remembered points to add to it.

        ``current (P, 3)``: this frame's cloud (already without the robot); ``depth, usable
        (M, Z)``: each zone's measured depth and whether it counts (valid, fresh, in range);
        ``obstacle (M, Z)``: the usable zones whose point is in ``current`` (not the robot);
        ``rot, trans``: each sensor's pose in the base frame; ``body_sdf(points) -> (K,)``: the
        distance to the robot's sphere model at the current joint state (<= 0: the robot is
        there). Returns ``(points, sensor ids, body distance)`` of the remembered voxels the
        current cloud does not hold."""
        if t < self.last_t:
            self.forget()
        self.last_t = t
        keep = self.times >= t - self.horizon
        idx = np.nonzero(keep)[0]
        visible = np.zeros(len(self.points), bool)
        if len(idx):
            through, seen = self._view(self.points[idx], depth, usable, obstacle, rot, trans)
            keep[idx[through]] = False
            visible[idx[seen]] = True
        idx = np.nonzero(keep)[0]
        sdf = body_sdf(self.points[idx]) if len(idx) else np.zeros(0)
        keep[idx[sdf <= 0]] = False
        sdf = sdf[sdf > 0]
        self.points, self.times, self.sensor = self.points[keep], self.times[keep], self.sensor[keep]
        # Where a sensor sees the surface now, its own point stands for it: the remembered copies
        # (placed from other poses, with their own noise) would only thicken it.
        hidden = ~visible[keep] & ~np.isin(_voxel_keys(self.points, self.voxel), _voxel_keys(current, self.voxel))
        return self.points[hidden], self.sensor[hidden], sdf[hidden]

    def store(self, t: float, points: np.ndarray, sensor: np.ndarray) -> None:
        """Add this frame's points (they replace older points of the same voxels). Perception
        passes only points seen clear of the robot (``memory_min_gap_m``)."""
        points, sensor = np.asarray(points, float), np.asarray(sensor, int)
        if self.workspace is not None and len(points):
            near = ((points - self.workspace[0]) ** 2).sum(1) <= self.workspace[1] ** 2
            points, sensor = points[near], sensor[near]
        if not len(points):
            return
        pts = np.concatenate([points, self.points])  # newest first
        times = np.concatenate([np.full(len(points), float(t)), self.times])
        ids = np.concatenate([sensor, self.sensor])
        _, first = np.unique(_voxel_keys(pts, self.voxel), return_index=True)  # the newest of each voxel
        first = first[np.argsort(-times[first], kind="stable")][: self.max_points]
        self.points, self.times, self.sensor = pts[first], times[first], ids[first]

    def _view(self, pts, depth, usable, obstacle, rot, trans) -> tuple[np.ndarray, np.ndarray]:
        """``(K,)`` twice: a fresh zone measures farther than the point along its own ray (seen
        through), or, not seen through, an obstacle zone measures the point's own depth within
        the tolerance (seen now; a zone that sees the robot's hand just above a remembered table point does not
        count: the hand is not the table)."""
        if costkernel.AVAILABLE and len(self.grid.cols) == 1:  # one compiled pass, no (M, K) temporaries
            return costkernel.zone_view(pts, rot, trans, self.grid.cols[0], self.grid.rows[0], self.grid.width,
                                        depth, usable, obstacle, self.tol_abs, self.tol_rel)
        local = (pts[None] - trans[:, None, :]) @ rot  # R^T (p - t) for row vectors: (M, K, 3)
        zone = self.grid.zones(local)
        m = np.arange(len(rot))[:, None]
        zi = np.maximum(zone, 0)
        ok = (zone >= 0) & usable[m, zi]
        z = local[..., 2]
        tol = self.tol_abs + self.tol_rel * z
        d = depth[m, zi]
        through = (ok & (d > z + tol)).any(axis=0)
        return through, (ok & obstacle[m, zi] & (np.abs(d - z) <= tol)).any(axis=0) & ~through
