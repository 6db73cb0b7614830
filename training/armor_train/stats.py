"""Statistics of an expert dataset a user can check: what the policy will actually be asked to learn.

Why: a dataset can look fine (many samples, tight clearances) and still never require the
policy to look, e.g. when the straight joint-space line from start to goal is always clear
or there is one expert per start and goal. :func:`dataset_stats` measures exactly those
properties, per strategy, from the stored columns (scene JSON, expert chunks, generator-v4
bookkeeping); :func:`plot_samples` draws a few samples (robot at the start pose, obstacles,
expert hand paths, the straight line's hand path).

Generator-v3 files lack the v4 columns (``straight_clearance``, ``n_modes``, ``source``,
...): the figures that need them are reported as missing, not guessed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .dataset import DatasetReader
from .sim.experts import ExpertConfig
from .strategies import AVOIDANCE, STRATEGIES

V4_COLUMNS = ("mode", "n_modes", "straight_clearance", "source", "fallback", "time_scale", "rejected")


def _pct(x: np.ndarray, qs=(0, 5, 50, 95, 100)) -> dict[str, float] | None:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return {f"p{q}": float(np.percentile(x, q)) for q in qs} if x.size else None


def speed_ratio(qpos: np.ndarray, actions: np.ndarray, rate_hz: float, vlim: np.ndarray) -> np.ndarray:
    """Peak ``|dq| * rate / velocity limit`` of each expert chunk, from its start pose: ``(S,)``."""
    path = np.concatenate([qpos[:, None], actions], axis=1)
    return (np.abs(np.diff(path, axis=1)) * rate_hz / vlim).max(axis=(1, 2))


def hand_bend(robot, qpos: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """How far each expert's hand path leaves its chord (start to end hand point), max over hands: ``(S,)`` m."""
    path = np.concatenate([qpos[:, None], actions], axis=1)  # (S, T, 14)
    hands = robot.hand_positions(path)  # (S, T, 2, 3)
    a, b = hands[:, :1], hands[:, -1:]
    ab = b - a
    t = np.clip(((hands - a) * ab).sum(-1, keepdims=True) / np.maximum((ab * ab).sum(-1, keepdims=True), 1e-12), 0, 1)
    return np.linalg.norm(hands - (a + t * ab), axis=-1).max(axis=(1, 2))


def obstacle_sides(robot, qpos: np.ndarray, actions: np.ndarray, scenes) -> np.ndarray:
    """Distinct sides (of +-x, +-y, +-z) on which a scene's obstacles lie, seen from the nearest
    point of the expert's hand paths: ``(S,)`` counts 0-6."""
    path = np.concatenate([qpos[:, None], actions], axis=1)
    hands = robot.hand_positions(path).reshape(len(path), -1, 3)  # (S, 2T, 3)
    out = np.zeros(len(path), int)
    for i, sc in enumerate(scenes):
        pos = np.array([o["pos"] for o in json.loads(sc)["obstacles"]]).reshape(-1, 3)
        if not len(pos):
            continue
        near = hands[i][np.argmin(((pos[:, None] - hands[i][None]) ** 2).sum(-1), axis=1)]
        d = pos - near
        axis = np.argmax(np.abs(d), axis=1)
        out[i] = len({(int(a), bool(d[k, a] > 0)) for k, a in enumerate(axis)})
    return out


ADMISSION_ROWS = 2000  # avoidance rows checked for admission at most (evenly spaced): ~4 ms each


def admission_stats(ds, strategy: np.ndarray, robot, max_rows: int = ADMISSION_ROWS) -> dict:
    """For avoidance rows, per rig the file has: the share whose expert chunk the runtime's own
    perception and ranker would execute from the row's stored images, the same for the straight
    line, and how far perceived points near the robot lie off the true surfaces (admission.py)."""
    from .admission import admission

    rows = np.flatnonzero(strategy == AVOIDANCE)
    if rows.size > max_rows:
        rows = rows[np.linspace(0, rows.size - 1, max_rows).astype(int)]
    out = {}
    if not rows.size:
        return out
    for rig in ("tof", "exo") if "exo_depth" in ds._h5[0] else ("tof",):
        a = admission(ds, rows, robot, rig)
        out[rig] = {"rows": int(rows.size), "expert_admitted": float(a.expert.mean()),
                    "straight_admitted": float(a.straight.mean()),
                    "expert_sdf_to_cloud_m": _pct(a.expert_sdf, (5, 50)),
                    "point_error_m": _pct(a.point_error, (50, 95, 99))}
    return out


def dataset_stats(data, robot=None, admission_rows: int = ADMISSION_ROWS, ambiguity_rows: int = 0) -> dict:
    """The figures of ``armor-train stats`` for one dataset (folder or shard files); ``admission_rows``
    caps the avoidance rows checked by the runtime (0: no admission figures), ``ambiguity_rows`` the
    avoidance observations of the bounds on what looking could win (ambiguity.py; 0: none)."""
    from armor_runtime.robot.model import RobotModel

    from .ambiguity import ambiguity

    robot = robot or RobotModel.load()
    with DatasetReader(*([data] if isinstance(data, (str, Path)) else data)) as ds:
        cols = {k: ds.column(k) for k in ("qpos", "actions", "strategy", "seed", "clearance")}
        v4 = all(k in ds._h5[0] for k in V4_COLUMNS)
        if v4:
            cols.update({k: ds.column(k) for k in V4_COLUMNS})
        n_obs = ds.n_obstacles()
        scene_json = ds.column("scene")
        attrs = ds.attrs
        admitted = admission_stats(ds, cols["strategy"], robot, admission_rows) if admission_rows > 0 else {}
        looking = (ambiguity(ds, cols["strategy"], cols["seed"], robot, ambiguity_rows)
                   if ambiguity_rows > 0 else {})
    strategy = cols["strategy"]
    first = cols["mode"] == 0 if v4 else np.ones(len(strategy), bool)  # one row per scene
    speed = speed_ratio(cols["qpos"], cols["actions"], float(attrs["rate_hz"]), robot.velocity_limit)
    bend = hand_bend(robot, cols["qpos"], cols["actions"])
    expert = json.loads(attrs["config"]).get("expert", {}) if "config" in attrs else {}
    out = {"rows": int(len(strategy)), "scenes": int(first.sum()),
           "generator_version": str(attrs.get("generator_version", "?")),
           "avoidance_path": expert.get("avoidance_path", ExpertConfig.avoidance_path),
           "avoidance_choice": expert.get("avoidance_choice", ExpertConfig.avoidance_choice), "per_strategy": {}}
    for code, name in enumerate(STRATEGIES):
        rows = strategy == code
        scenes = rows & first
        if not rows.any():
            continue
        s = {"scenes": int(scenes.sum()), "rows": int(rows.sum()),
             "obstacles_per_scene": {str(k): int(v) for k, v in enumerate(np.bincount(n_obs[scenes]))},
             "obstacles_mean": float(n_obs[scenes].mean()),
             "obstacle_sides_mean": float(obstacle_sides(robot, cols["qpos"][scenes], cols["actions"][scenes],
                                                         scene_json[scenes]).mean()),
             "clearance_m": _pct(cols["clearance"][rows]),
             "speed_ratio": _pct(speed[rows], (50, 95, 99, 100)),
             "within_speed_limit": float(np.mean(speed[rows] <= 1.0 + 1e-6)),
             "hand_bend_m": _pct(bend[rows], (5, 50, 95))}
        if v4:
            sc = cols["straight_clearance"][scenes]
            with_obs = n_obs[scenes] > 0
            s["straight_line_collides"] = float(np.mean(sc[with_obs] < 0)) if with_obs.any() else None
            nm = cols["n_modes"][scenes]
            s["multimodal_scenes"] = float(np.mean(nm > 1))
            s["modes_per_scene"] = {str(k): int(v) for k, v in enumerate(np.bincount(nm)) if v}
            s["from_amass"] = float(np.mean(cols["source"][scenes] == 1))
            s["fallbacks"] = int(cols["fallback"][scenes].sum())
            s["time_scaled"] = float(np.mean(cols["time_scale"][scenes] > 1.0))
            s["rejected_windows_per_scene"] = float(cols["rejected"][scenes].mean())
        out["per_strategy"][name] = s
    if admitted:
        out["admission"] = admitted
    if looking:
        out["ambiguity"] = looking
    if not v4:
        out["missing"] = "generator v3 file: no straight-line, multimodal, source or fallback columns"
    return out


def format_stats(st: dict) -> str:
    """The report as text (what the command prints)."""
    lines = [f"{st['rows']} rows, {st['scenes']} scenes, generator v{st['generator_version']}"
             + (", avoidance experts bend the straight line (--avoidance-path line)"
                if st.get("avoidance_path") == "line" else "")
             + (", each takes the least clear detour (--avoidance-choice least)"
                if st.get("avoidance_choice") == "least" else "")]
    for name, s in st["per_strategy"].items():
        lines.append(f"{name}: {s['scenes']} scenes, {s['rows']} rows")
        hist = ", ".join(f"{k}: {v}" for k, v in s["obstacles_per_scene"].items() if v)
        lines.append(f"  obstacles per scene: mean {s['obstacles_mean']:.2f} ({hist}); on "
                     f"{s['obstacle_sides_mean']:.1f} of 6 sides (+-x, +-y, +-z) of the hand paths on average")
        if s["clearance_m"]:
            c = s["clearance_m"]
            lines.append(f"  clearance (cm): min {100 * c['p0']:.2f}, p5 {100 * c['p5']:.2f}, "
                         f"median {100 * c['p50']:.2f}, p95 {100 * c['p95']:.2f}, max {100 * c['p100']:.2f}")
        v = s["speed_ratio"]
        lines.append(f"  peak speed / URDF limit: median {v['p50']:.2f}, p99 {v['p99']:.2f}, max {v['p100']:.2f}; "
                     f"within the limits {100 * s['within_speed_limit']:.1f} %")
        b = s["hand_bend_m"]
        lines.append(f"  hand path off its chord (cm): p5 {100 * b['p5']:.1f}, median {100 * b['p50']:.1f}, "
                     f"p95 {100 * b['p95']:.1f}")
        if "multimodal_scenes" in s:
            if s["straight_line_collides"] is not None:
                lines.append(f"  straight joint-space line start -> goal collides: "
                             f"{100 * s['straight_line_collides']:.1f} % of scenes with obstacles")
            modes = ", ".join(f"{k}: {v}" for k, v in s["modes_per_scene"].items())
            lines.append(f"  scenes with more than one expert: {100 * s['multimodal_scenes']:.1f} % "
                         f"(modes per scene {modes})")
            lines.append(f"  from AMASS {100 * s['from_amass']:.1f} %, fallbacks to free motion {s['fallbacks']}, "
                         f"time-scaled {100 * s['time_scaled']:.1f} %, rejected windows per scene "
                         f"{s['rejected_windows_per_scene']:.2f}")
    for rig, a in st.get("admission", {}).items():
        e = a["point_error_m"]
        lines.append(f"runtime admission ({rig}, {a['rows']} avoidance rows, the runtime's perception and ranker on "
                     f"the stored images): expert admitted {100 * a['expert_admitted']:.1f} %, straight line "
                     f"admitted {100 * a['straight_admitted']:.1f} %")
        if e:
            lines.append(f"  perceived points off the surface (within 0.2 m of the robot, |SDF| to the true "
                         f"obstacles, cm): median {100 * e['p50']:.2f}, p95 {100 * e['p95']:.2f}, "
                         f"p99 {100 * e['p99']:.2f}")
    if "ambiguity" in st:
        from .ambiguity import format_ambiguity

        lines += format_ambiguity(st["ambiguity"])
    if "missing" in st:
        lines.append(f"not reported: {st['missing']}")
    return "\n".join(lines)


def _surface_points(o: dict, rng: np.random.Generator, n: int = 700, offset: float = 0.0) -> np.ndarray:
    """Points near an obstacle's surface, or ``offset`` outside it (the margin's shell), for a scatter
    picture: base frame ``(P, 3)``."""
    from .sim.scene import Obstacle

    ob = Obstacle(o["kind"], tuple(o["pos"]), tuple(o["quat"]), tuple(o["size"]))
    if ob.kind == "box":
        ext = np.asarray(ob.size) / 2
    elif ob.kind == "sphere":
        ext = np.full(3, ob.size[0])
    else:
        ext = np.array([ob.size[0], ob.size[0], ob.size[1] / 2 + ob.size[0]])
    ext = ext + offset
    local = rng.uniform(-1, 1, (40 * n, 3)) * ext
    world = local @ ob.rotation().T + np.asarray(ob.pos)
    near = np.abs(ob.signed_distance(world) - offset) < 0.004 + 0.01 * max(ext) / 0.3
    return world[near][:n]


def plot_samples(data, path: Path, count: int = 4, robot=None, margin: float | None = None) -> list[int]:
    """Draw ``count`` avoidance scenes (multimodal ones first); returns the rows drawn. With ``margin``
    (m) each obstacle's shell at that distance is drawn too: what the experts keep clear of."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armor_runtime.robot.model import RobotModel

    robot = robot or RobotModel.load()
    with DatasetReader(*([data] if isinstance(data, (str, Path)) else data)) as ds:
        strat = ds.column("strategy")
        v4 = "n_modes" in ds._h5[0]
        mode = ds.column("mode") if v4 else np.zeros(len(strat), int)
        n_modes = ds.column("n_modes") if v4 else np.ones(len(strat), int)
        seeds = ds.column("seed")
        cand = np.flatnonzero((strat == AVOIDANCE) & (mode == 0))
        order = cand[np.argsort(-n_modes[cand], kind="stable")]
        picks = list(order[: max(1, count // 2)]) + [c for c in cand if n_modes[c] == 1][: count]
        picks = list(dict.fromkeys(int(p) for p in picks))[:count]
        if not picks:
            picks = [0]
        rows = [np.flatnonzero(seeds == seeds[p]) for p in picks]  # every mode of each scene
        allrows = np.concatenate(rows)
        got = ds.read(["qpos", "goal", "actions", "scene"], allrows)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(5 * len(picks), 5.2))
    rng = np.random.default_rng(0)
    k = 0
    for i, r in enumerate(rows):
        ax = fig.add_subplot(1, len(picks), i + 1, projection="3d")
        q0, goal = got["qpos"][k].astype(float), got["goal"][k].astype(float)
        _, t = robot.forward_kinematics(q0)
        for c in range(len(robot.link_names)):
            p = robot.parent[c]
            if p >= 0:
                ax.plot(*np.stack([t[p], t[c]]).T, color="0.3", lw=2)
        for j, o in enumerate(json.loads(got["scene"][k])["obstacles"]):
            pts = _surface_points(o, rng)
            ax.scatter(*pts.T, s=1, c="tab:orange", alpha=0.4)
            if margin:
                shell = _surface_points(o, rng, 300, margin)
                ax.scatter(*shell.T, s=1.5, c="tab:purple", alpha=0.35,
                           label=f"{100 * margin:.0f} cm shell" if j == 0 else None)
        s = np.linspace(0, 1, 31)[:, None]
        straight = robot.hand_positions(q0 + s * (goal - q0))
        for h in range(2):
            ax.plot(*straight[:, h].T, "r--", lw=1.5, label="straight line" if h == 0 else None)
        for m in range(len(r)):
            hand = robot.hand_positions(np.concatenate([q0[None], got["actions"][k + m].astype(float)]))
            for h in range(2):
                ax.plot(*hand[:, h].T, color=f"C{m}", lw=2, label=f"expert {m}" if h == 0 else None)
        ax.set_title(f"seed {seeds[picks[i]]}: {len(json.loads(got['scene'][k])['obstacles'])} obstacles, "
                     f"{len(r)} expert(s)", fontsize=9)
        ax.set_xlim(-0.3, 0.6)
        ax.set_ylim(-0.5, 0.5)
        ax.set_zlim(-0.7, 0.4)
        ax.set_box_aspect((0.9, 1.0, 1.1))
        ax.view_init(elev=18, azim=-60 + 35 * i)
        ax.legend(fontsize=7, loc="upper left")
        k += len(r)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)
    return picks
