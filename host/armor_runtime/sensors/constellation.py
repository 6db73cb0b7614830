"""The sensor constellation: which sensor sits where, on which board and bus slot, with what optics.

One TOML file lists the optics models and the sensors. The egocentric constellation
(``robots/gr1t2/constellations/armor_tof40.toml``) has 40 VL53L5CX on the arms, four per XIAO
ESP32-S3 board; the exocentric comparison rig (``.../exo_d435x4.toml``) has four RealSense D435 in the same
format. Training, simulation, evaluation and the runtime all load constellations here.

File format::

    [constellation]
    name = "armor-tof40"

    [optics.tof8x8]
    kind = "tof"            # or "pinhole"
    resolution = [8, 8]     # zones (tof) or pixels (pinhole), width x height
    fov_deg = [45.0, 45.0]
    range_m = [0.02, 4.0]
    rate_hz = 15.0

    [[sensor]]
    id = 0                  # unique, dense from 0: the sensor's index in every array
    board = 0               # tof only: board 0..9 ...
    slot = 0                # ... and its bus slot 0..3 (LPn line and I2C address)
    link = "left_upper_arm_yaw_link"
    xyz = [0.0, 0.039, -0.04]     # mount position in the link frame (m)
    rpy = [1.5708, 0.0, 0.0]      # or rotation = [[...], [...], [...]]
    optics = "tof8x8"
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armor_runtime.core.errors import InputError
from armor_runtime.core.geometry import rotation_error, rpy_to_matrix
from armor_runtime.core.tomlio import load_toml
from armor_runtime.robot.model import SHIPPED_ROBOT, RobotModel
from armor_runtime.sensors.optics import Optics

#: The shipped robot's sensor layouts, as its robot.toml names them ([constellations]).
DEFAULT_CONSTELLATION = SHIPPED_ROBOT.constellation()
EXO_CONSTELLATION = SHIPPED_ROBOT.constellation("exo")
SENSORS_PER_BOARD = 4  # XIAO ESP32-S3 boards carry four VL53L5CX on one bus (paper, Sec. III)


@dataclass(frozen=True)
class Sensor:
    id: int
    link: str
    link_index: int
    rotation: np.ndarray  # (3, 3) sensor frame in the link frame
    position: np.ndarray  # (3,)
    optics: Optics
    board: int | None = None
    slot: int | None = None


class Constellation:
    """A validated set of sensors on one robot model, with batched pose and ray arrays."""

    def __init__(self, name: str, sensors: list[Sensor], optics: dict[str, Optics], path: Path):
        self.name = name
        self.sensors = tuple(sensors)
        self.optics = optics
        self.path = path
        self.link_index = np.array([s.link_index for s in sensors])
        self.mount_rotation = np.stack([s.rotation for s in sensors])
        self.mount_position = np.stack([s.position for s in sensors])

    def __len__(self) -> int:
        return len(self.sensors)

    @property
    def boards(self) -> list[int]:
        return sorted({s.board for s in self.sensors if s.board is not None})

    def sensor_at(self, board: int, slot: int) -> Sensor | None:
        for s in self.sensors:
            if s.board == board and s.slot == slot:
                return s
        return None

    @property
    def uniform_optics(self) -> Optics:
        """The one optics model every sensor shares (the policy's image size depends on it)."""
        names = {s.optics.name for s in self.sensors}
        if len(names) != 1:
            raise InputError(f"{self.path}: sensors use several optics ({', '.join(sorted(names))})")
        return self.sensors[0].optics

    def sensor_poses(self, robot: RobotModel, q, fk=None):
        """Sensor frames in the base frame at joints ``q: (..., 14)``: ``R (..., M, 3, 3), t (..., M, 3)``."""
        return robot.frames(q, self.link_index, self.mount_rotation, self.mount_position, fk=fk)

    def canonical(self) -> dict:
        return {
            "name": self.name,
            "optics": {
                n: [o.kind, o.width, o.height, list(o.fov_deg), list(o.range_m), o.rate_hz]
                for n, o in sorted(self.optics.items())
            },
            "sensors": [
                [s.id, s.board, s.slot, s.link, np.round(s.rotation, 12).tolist(), np.round(s.position, 12).tolist(),
                 s.optics.name]
                for s in self.sensors
            ],
        }


def _num_list(v, n: int, where: str, key: str) -> list[float]:
    if not (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and np.isfinite(x) for x in v)):
        raise InputError(f"{where}: '{key}' must be a list of {n} numbers, got {v!r}")
    return [float(x) for x in v]


def _load_optics(path: Path, name: str, d: dict) -> Optics:
    where = f"{path}: optics {name!r}"
    if not isinstance(d, dict):
        raise InputError(f"{where}: must be a table")
    kind = d.get("kind")
    if kind not in ("tof", "pinhole"):
        raise InputError(f"{where}: kind must be 'tof' or 'pinhole', got {kind!r}")
    w, h = (int(x) for x in _num_list(d.get("resolution"), 2, where, "resolution"))
    fov = _num_list(d.get("fov_deg"), 2, where, "fov_deg")
    rng = _num_list(d.get("range_m"), 2, where, "range_m")
    rate = d.get("rate_hz")
    if kind == "tof" and (w, h) not in ((4, 4), (8, 8)):
        raise InputError(f"{where}: a VL53L5CX has 4x4 or 8x8 zones, got {w}x{h}")
    if kind == "tof" and (w, h) == (8, 8) and isinstance(rate, (int, float)) and rate > 15:
        raise InputError(f"{where}: 8x8 ranging runs at most at 15 Hz (UM2884 Table 2), got {rate}")
    if not (0 < fov[0] < 180 and 0 < fov[1] < 180):
        raise InputError(f"{where}: fov_deg must be between 0 and 180 degrees, got {fov}")
    if not (0 <= rng[0] < rng[1]):
        raise InputError(f"{where}: range_m must be [min, max] with 0 <= min < max, got {rng}")
    if not isinstance(rate, (int, float)) or rate <= 0:
        raise InputError(f"{where}: rate_hz must be a positive number, got {rate!r}")
    return Optics(name, kind, w, h, tuple(fov), tuple(rng), float(rate))


def _rotation(path: Path, where: str, s: dict) -> np.ndarray:
    if ("rpy" in s) == ("rotation" in s):
        raise InputError(f"{where}: give exactly one of 'rpy' or 'rotation'")
    if "rpy" in s:
        return rpy_to_matrix(_num_list(s["rpy"], 3, where, "rpy"))
    rows = s["rotation"]
    if not (isinstance(rows, list) and len(rows) == 3):
        raise InputError(f"{where}: 'rotation' must be 3 rows of 3 numbers")
    m = np.array([_num_list(r, 3, where, "rotation row") for r in rows])
    err = rotation_error(m)
    if err > 1e-6:
        raise InputError(f"{where}: 'rotation' is not a rotation matrix (orthonormality/determinant error {err:.2g})")
    return m


def load_constellation(path: str | Path = DEFAULT_CONSTELLATION, robot: RobotModel | None = None) -> Constellation:
    """Load and validate a constellation against a robot model (the default GR1T2 if None)."""
    path = Path(path)
    robot = robot or RobotModel.load()
    doc = load_toml(path)
    head = doc.get("constellation", {})
    name = head.get("name") if isinstance(head, dict) else None
    if not isinstance(name, str) or not name:
        raise InputError(f"{path}: [constellation] needs a 'name'")
    optics = {k: _load_optics(path, k, v) for k, v in (doc.get("optics") or {}).items()}
    rows = doc.get("sensor")
    if not isinstance(rows, list) or not rows:
        raise InputError(f"{path}: no [[sensor]] entries")
    sensors: list[Sensor] = []
    seen_ids: set[int] = set()
    per_board: dict[int, list[int]] = {}
    slots: dict[tuple[int, int], int] = {}
    for i, s in enumerate(rows):
        sid = s.get("id")
        where = f"{path}: sensor {sid!r} (entry {i})"
        if not isinstance(sid, int) or isinstance(sid, bool) or sid < 0:
            raise InputError(f"{where}: 'id' must be a non-negative integer")
        if sid in seen_ids:
            raise InputError(f"{where}: duplicate sensor id {sid}")
        seen_ids.add(sid)
        link = s.get("link")
        if link not in robot.link_names:
            raise InputError(f"{where}: unknown link {link!r} (not in {robot.urdf_path.name})")
        opt = optics.get(s.get("optics"))
        if opt is None:
            raise InputError(f"{where}: unknown optics {s.get('optics')!r} (defined: {', '.join(optics) or 'none'})")
        board, slot = s.get("board"), s.get("slot")
        if opt.kind == "tof":
            if not isinstance(board, int) or not 0 <= board <= 9:
                raise InputError(f"{where}: 'board' must be an integer 0..9, got {board!r}")
            per_board.setdefault(board, []).append(sid)
            if len(per_board[board]) > SENSORS_PER_BOARD:  # checked before slots: the clearer message
                raise InputError(
                    f"{where}: board {board} has {len(per_board[board])} sensors "
                    f"({per_board[board]}); a board drives at most {SENSORS_PER_BOARD}"
                )
            if not isinstance(slot, int) or not 0 <= slot < SENSORS_PER_BOARD:
                raise InputError(f"{where}: 'slot' must be 0..{SENSORS_PER_BOARD - 1}, got {slot!r}")
            if (board, slot) in slots:
                raise InputError(f"{where}: board {board} slot {slot} is already used by sensor {slots[board, slot]}")
            slots[board, slot] = sid
        elif board is not None or slot is not None:
            raise InputError(f"{where}: 'board'/'slot' apply to tof sensors only")
        pos = np.array(_num_list(s.get("xyz"), 3, where, "xyz"))
        rot = _rotation(path, where, s)
        sensors.append(Sensor(sid, link, robot.link_index(link), rot, pos, opt, board, slot))
    ids = sorted(seen_ids)
    if ids != list(range(len(ids))):
        raise InputError(f"{path}: sensor ids must be 0..{len(ids) - 1} without gaps (they index every array)")
    sensors.sort(key=lambda s: s.id)
    return Constellation(name, sensors, optics, path)


# -- mounting check: on the robot's surface, facing out ----------------------------------------
INSIDE_TOLERANCE_M = 0.005  # deeper inside a collision primitive than this is inside the body
OFF_SURFACE_M = 0.05  # farther than this from its own link's collision geometry is not mounted on it
LOOK_STEP_M = 0.01


def primitive_sdf(kind: str, dims, p: np.ndarray) -> np.ndarray:
    """Signed distance (m, negative inside) of points ``p: (..., 3)`` given in the primitive's frame.

    URDF primitives: a sphere (r,), a box (x, y, z) centred, a cylinder (r, length) along z."""
    if kind == "sphere":
        return np.linalg.norm(p, axis=-1) - dims[0]
    if kind == "box":
        d = np.abs(p) - np.asarray(dims, float) / 2
    else:
        d = np.stack([np.linalg.norm(p[..., :2], axis=-1) - dims[0], np.abs(p[..., 2]) - dims[1] / 2], -1)
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)


def body_sdf(robot: RobotModel, q, points: np.ndarray, links=None) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance of ``points: (..., 3)`` (base frame) to the URDF collision primitives of the
    robot's links at joints ``q`` (or only of ``links``, names), and the index of the nearest link.

    The exact primitives, not the sphere model: spheres cover them with up to ``--tol`` of slack,
    which would hide a sensor a centimetre inside an arm."""
    rot, trans = robot.forward_kinematics(np.asarray(q, float))
    best = np.full(points.shape[:-1], np.inf)
    which = np.full(points.shape[:-1], -1)
    for li, name in enumerate(robot.link_names):
        link = robot.urdf.links.get(name)
        if link is None or (links is not None and name not in links):
            continue
        local = np.einsum("ji,...j->...i", rot[li], points - trans[li])
        for prim in link.collisions:
            d = primitive_sdf(prim.kind, prim.dims,
                              np.einsum("ji,...j->...i", prim.rotation, local - np.asarray(prim.xyz, float)))
            closer = d < best
            best, which = np.where(closer, d, best), np.where(closer, li, which)
    return best, which


def mounting_problems(const: Constellation, robot: RobotModel, q=None) -> list[str]:
    """One sentence per ToF sensor that is inside the robot's body, not on its link's surface, or
    facing into its link, at joints ``q`` (default zero). Cameras (pinhole optics) sit on stands
    or inside a head shell and are not checked."""
    q = np.zeros(len(robot.joint_names)) if q is None else q
    rot, pos = const.sensor_poses(robot, q)
    d_all, nearest = body_sdf(robot, q, pos)
    out = []
    for s, r, p, d, li in zip(const.sensors, rot, pos, d_all, nearest):
        if s.optics.kind != "tof":
            continue
        own = (s.link,)
        if not robot.urdf.links[s.link].collisions:
            continue  # a link with no collision geometry: nothing to be on
        d_own = float(body_sdf(robot, q, p, own)[0])
        axis = r[:, 2]
        where = f"{const.path}: sensor {s.id} on {s.link}"
        if d < -INSIDE_TOLERANCE_M:
            out.append(f"{where} is {-d * 1e3:.0f} mm inside the collision body of {robot.link_names[li]}; "
                       "move its xyz onto the surface")
        elif d_own > OFF_SURFACE_M:
            out.append(f"{where} is {d_own * 1e3:.0f} mm off its link's surface (more than "
                       f"{OFF_SURFACE_M * 1e3:.0f} mm); move its xyz onto the link")
        elif float(body_sdf(robot, q, p + LOOK_STEP_M * axis, own)[0]) <= d_own:
            out.append(f"{where} faces into its link (axis {np.round(axis, 2).tolist()} in the base frame at the "
                       "zero pose); turn its rpy so that +z points away from the body")
    return out


def policy_constellation(constellation: Constellation, image_size: tuple[int, int] | None) -> Constellation:
    """The rig as the policy and perception see it: every sensor's optics at the downsampled image
    size ``(width, height)`` (the D435 policy images), the same rays over the same field of view;
    ``None`` keeps the constellation as it is."""
    if image_size is None:
        return constellation
    w, h = image_size
    opt = {k: dataclasses.replace(o, width=w, height=h) for k, o in constellation.optics.items()}
    sensors = [dataclasses.replace(s, optics=opt[s.optics.name]) for s in constellation.sensors]
    return Constellation(constellation.name, sensors, opt, constellation.path)
