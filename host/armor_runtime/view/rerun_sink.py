"""View frames as Rerun entities, and the layout the viewer opens with.

Entity tree (all 3D in the robot base frame ``torso_link``, z up):

- ``world/robot/{boxes,cylinders,spheres}``: the URDF's collision primitives at the measured
  joints (blue while moving, red while holding);
- ``world/sensors``: one frustum per sensor, green fresh, orange stale, red in fault;
- ``world/cloud/points`` (coloured by sensor, the frustum labels say which) and
  ``world/cloud/self_filtered`` (grey: points the self-filter removed as the robot's body);
- ``world/plan/candidates`` (both hands' paths of each of the N candidates, grey, dark red when
  the ranker found it colliding), ``world/plan/chosen`` (green), ``world/plan/refined`` (cyan:
  the refined chunk a dead-end tick sent, issue #27), ``world/plan/goal`` (gold);
- ``sensors/depth``: the depth images as one mosaic, 8 tiles a row in sensor order;
- ``timing/stages_ms`` (one series per stage: assemble, perceive, infer, rank, refine, send, tick),
  ``latency/sensor_to_command_ms``, ``clearance/chosen_min_sdf_m`` (the chosen candidate's
  smallest SDF; the best one's while holding), ``status/hold`` (1 while holding),
  ``status/sensors`` (stale and faulty sensor counts) and ``status/log`` (each change of hold
  reason).

Every frame is about a dozen ``log`` calls: batching (all stages in one entity, one
forward-kinematics call for robot and sensors, one for all candidates' hand paths)
keeps the logging thread's share of the interpreter small (``bench_tick`` measures it).

Timelines: ``tick`` (the runtime's tick counter) and ``time`` (the snapshot's host time, s).
"""

from __future__ import annotations

import numpy as np

from armor_runtime.robot.model import RobotModel
from armor_runtime.sensors.constellation import Constellation
from armor_runtime.view.frame import ERROR, STALE, STATE_NAMES, ViewFrame, sensor_states
from armor_runtime.view.geometry import (
    RobotShapes,
    frustum_local,
    frustum_strips,
    hand_paths,
    sensor_palette,
    tile_images,
)

STATE_COLORS = np.array([[60, 180, 75], [245, 130, 48], [230, 25, 75]], np.uint8)  # fresh, stale, error
MOVING = (74, 120, 181, 110)
HOLDING = (214, 39, 40, 130)
SELF_COLOR = (150, 150, 150, 160)
STAGES = ("assemble", "perceive", "infer", "rank", "refine", "send", "tick")
STAGE_COLORS = [(128, 128, 128), (60, 180, 75), (0, 130, 200), (245, 130, 48), (0, 190, 190), (145, 30, 180),
                (0, 0, 0)]
REFINED = (0, 190, 190)  # the refined chunk (issue #27): cyan, under the chosen (green) command


def import_rerun():
    """``rerun``, or an InputError that says how to install the extra."""
    try:
        import rerun as rr
    except ImportError as e:
        from armor_runtime.core.errors import InputError

        raise InputError(f"the live view needs the viewer extra: pip install 'armor-runtime[view]' ({e})") from None
    return rr


def blueprint():
    """3D scene left; depth mosaic, time series and hold log right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="robot, sensors, cloud, candidates"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="sensors", name="depth images (8 per row, sensor order)"),
                rrb.TimeSeriesView(origin="timing", name="tick stages (ms)"),
                rrb.TimeSeriesView(origin="latency", name="sensor-to-command latency (ms)"),
                rrb.TimeSeriesView(origin="clearance", name="chosen candidate's min SDF (m)"),
                rrb.TextLogView(origin="status", name="holds"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class RerunSink:
    """Logs :class:`ViewFrame` objects into one Rerun recording stream (called on the view thread)."""

    def __init__(self, rec, robot: RobotModel, constellation: Constellation, frustum_m: float = 0.25):
        self.rr = import_rerun()
        self.rec = rec
        self.robot = robot
        self.constellation = constellation
        self.shapes = RobotShapes(robot)
        self.palette = sensor_palette(len(constellation))
        self.frustums = frustum_local(constellation, frustum_m)
        self.labels = [f"{s.id}" + (f" (b{s.board}s{s.slot})" if s.board is not None else "")
                       for s in constellation.sensors]
        opt = {(s.optics.height, s.optics.width) for s in constellation.sensors}
        self.tile_hw = opt.pop() if len(opt) == 1 else None
        self.last_reason: str | None = None
        self._goal: tuple | None = None
        self._static()

    def _static(self) -> None:
        rr, rec = self.rr, self.rec
        rec.send_blueprint(blueprint())
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("timing/stages_ms", rr.SeriesLines(colors=STAGE_COLORS, names=list(STAGES)), static=True)
        rec.log("status/sensors", rr.SeriesLines(colors=[STATE_COLORS[1], STATE_COLORS[2]],
                                                 names=["stale sensors", "sensors in fault"]), static=True)

    def obstacles(self, scene) -> None:
        """Ground-truth obstacles of a simulated scene (``kind``, ``pos``, ``quat`` w-first, ``size``)."""
        log_obstacles(self.rr, self.rec, scene, static=True)

    def __call__(self, f: ViewFrame) -> None:
        rr, rec = self.rr, self.rec
        snap = f.snapshot
        rec.set_time("tick", sequence=int(f.tick))
        rec.set_time("time", duration=float(snap.t))
        cmd = f.command
        holding = bool(cmd.hold) if cmd is not None else False
        state = sensor_states(snap, f.faults)
        if f.q is not None:
            fk = self.robot.forward_kinematics(np.asarray(f.q, float))  # once per frame: robot, sensors, hands
            self._robot(fk, holding)
            rot, trans = self.constellation.sensor_poses(self.robot, f.q, fk=fk)
            names = [f"{lab} {STATE_NAMES[s]}" if s else lab for lab, s in zip(self.labels, state)]
            rec.log("world/sensors", rr.LineStrips3D(frustum_strips(self.frustums, rot, trans),
                                                     colors=STATE_COLORS[state], radii=0.002, labels=names,
                                                     show_labels=False))
        if f.cloud is not None:
            c = f.cloud
            rec.log("world/cloud/points", rr.Points3D(c.points, colors=self.palette[c.sensor], radii=0.008))
            sp = getattr(c, "self_points", None)
            rec.log("world/cloud/self_filtered", rr.Points3D(sp if sp is not None else np.zeros((0, 3)),
                                                             colors=SELF_COLOR, radii=0.005))
        self._plan(f, holding)
        if self.tile_hw is not None:
            h, w = self.tile_hw
            depth = np.where(snap.valid, snap.depth_m, 0.0).reshape(len(self.constellation), h, w)
            depth = np.where(snap.stale[:, None, None], 0.0, depth)
            rec.log("sensors/depth", rr.DepthImage(tile_images(depth.astype(np.float32)), meter=1.0,
                                                   colormap="turbo"))
        if f.times:
            rec.log("timing/stages_ms", rr.Scalars([f.times.get(k, np.nan) * 1e3 for k in STAGES]))
        if np.isfinite(f.latency_s):
            rec.log("latency/sensor_to_command_ms", rr.Scalars(f.latency_s * 1e3))
        if cmd is not None:
            rec.log("status/hold", rr.Scalars(1.0 if holding else 0.0))
            reason = cmd.reason if holding else ""
            if reason != self.last_reason:
                rec.log("status/log", rr.TextLog(f"hold: {reason}" if reason else "moving",
                                                 level="WARN" if reason else "INFO"))
                self.last_reason = reason
        rec.log("status/sensors", rr.Scalars([float((state == STALE).sum()), float((state == ERROR).sum())]))

    def _robot(self, fk, holding: bool) -> None:
        log_robot(self.rr, self.rec, self.shapes, fk, HOLDING if holding else MOVING)

    def _plan(self, f: ViewFrame, holding: bool) -> None:
        rr, rec = self.rr, self.rec
        if f.command is None:  # sensors only (replay, doctor): nothing was planned
            return
        goal = None if f.goal is None else tuple(np.asarray(f.goal, float))
        if goal is not None and goal != self._goal:  # logged when it changes (the viewer shows the latest)
            self._goal = goal
            rec.log("world/plan/goal", rr.Points3D(self.robot.hand_positions(np.asarray(f.goal, float)),
                                                   colors=(255, 214, 0), radii=0.025))
        cmd = f.command
        chosen = np.asarray(cmd.positions) if not holding and len(cmd.positions) else None
        if f.candidates is not None and len(f.candidates):
            paths = hand_paths(self.robot, f.q, f.candidates)  # (N, 2, k+1, 3), one FK call for all
            n = len(paths)
            collided = f.ranking.collided if f.ranking is not None else np.zeros(n, bool)
            colors = np.where(np.repeat(collided, 2)[:, None], [[140, 20, 20, 200]], [[150, 150, 150, 170]])
            rec.log("world/plan/candidates", rr.LineStrips3D(paths.reshape(2 * n, -1, 3),
                                                             colors=colors.astype(np.uint8), radii=0.003))
        else:
            rec.log("world/plan/candidates", rr.LineStrips3D(np.zeros((0, 2, 3))))
        if chosen is not None:
            # the command, not candidates[winner]: safety may have clamped or shortened it
            rec.log("world/plan/chosen", rr.LineStrips3D(hand_paths(self.robot, f.q, chosen), colors=(44, 160, 44),
                                                         radii=0.008))
        else:
            rec.log("world/plan/chosen", rr.LineStrips3D(np.zeros((0, 2, 3))))
        refined = getattr(f, "refined", None)  # the refined chunk itself, before the executor shaped it
        if refined is not None and f.q is not None:
            rec.log("world/plan/refined", rr.LineStrips3D(hand_paths(self.robot, f.q, refined), colors=REFINED,
                                                          radii=0.006))
        else:
            rec.log("world/plan/refined", rr.LineStrips3D(np.zeros((0, 2, 3))))
        r = f.ranking
        if r is not None and len(r.min_sdf):
            sdf = float(r.min_sdf[r.winner]) if r.winner is not None else float(np.max(r.min_sdf))
            rec.log("clearance/chosen_min_sdf_m", rr.Scalars(sdf))


def log_robot(rr, rec, shapes: RobotShapes, fk, color) -> None:
    """The URDF's collision primitives at one forward-kinematics result, as ``world/robot/*``."""
    sh = shapes.at(None, fk)
    if "box" in sh:
        b = sh["box"]
        rec.log("world/robot/boxes", rr.Boxes3D(centers=b.centers, half_sizes=b.dims / 2, quaternions=b.quat_xyzw,
                                                colors=color, fill_mode="solid"))
    if "cylinder" in sh:
        c = sh["cylinder"]
        rec.log("world/robot/cylinders", rr.Cylinders3D(centers=c.centers, radii=c.dims[:, 0], lengths=c.dims[:, 1],
                                                        quaternions=c.quat_xyzw, colors=color, fill_mode="solid"))
    if "sphere" in sh:
        s = sh["sphere"]
        rec.log("world/robot/spheres", rr.Ellipsoids3D(centers=s.centers, half_sizes=np.repeat(s.dims[:, :1], 3, 1),
                                                       colors=color, fill_mode="solid"))


def log_obstacles(rr, rec, scene, static: bool) -> None:
    """A scene's obstacles (``kind``, ``pos``, ``quat`` w-first, ``size`` as in ``armor_train.sim.scene``)
    as ``world/obstacles/{boxes,spheres,rods}``; not static, every kind is logged (empty when absent)
    so that a sample without one clears the previous sample's."""
    color = (140, 97, 56, 140)
    by = {"boxes": [], "spheres": [], "rods": []}
    for o in scene.obstacles:
        by["boxes" if o.kind == "box" else "spheres" if o.kind == "sphere" else "rods"].append(o)

    def quat(o):
        w, x, y, z = o.quat
        return [x, y, z, w]

    boxes, balls, rods = by["boxes"], by["spheres"], by["rods"]
    if boxes or not static:
        rec.log("world/obstacles/boxes", rr.Boxes3D(
            centers=np.reshape([o.pos for o in boxes], (-1, 3)), half_sizes=np.reshape([np.asarray(o.size) / 2
                                                                                        for o in boxes], (-1, 3)),
            quaternions=np.reshape([quat(o) for o in boxes], (-1, 4)), colors=color, fill_mode="solid"),
            static=static)
    if balls or not static:
        rec.log("world/obstacles/spheres", rr.Ellipsoids3D(
            centers=np.reshape([o.pos for o in balls], (-1, 3)),
            half_sizes=np.reshape([[o.size[0]] * 3 for o in balls], (-1, 3)), colors=color, fill_mode="solid"),
            static=static)
    if rods or not static:
        rec.log("world/obstacles/rods", rr.Cylinders3D(
            centers=np.reshape([o.pos for o in rods], (-1, 3)), radii=[o.size[0] for o in rods],
            lengths=[o.size[1] + (2 * o.size[0] if o.kind == "capsule" else 0.0) for o in rods],
            quaternions=np.reshape([quat(o) for o in rods], (-1, 4)), colors=color, fill_mode="solid"),
            static=static)
