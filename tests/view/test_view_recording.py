"""The live view logged headless into .rrd files, read back with Rerun's own reader.

`armor run --replay REC --view-save FILE` must log every tick (offline: no frame dropped)
with what the runtime computed: the robot's primitives, a frustum per sensor coloured by its
state, the cloud and the self-filtered points, 2 hand paths per candidate, the chosen one,
the stage times and the hold reasons; and the view must not change a single command.
"""

import json

import numpy as np
import pytest
from view_rrd import GOAL, read_rrd

from armor_runtime.cli import main
from armor_runtime.ingest.assembler import AssemblerConfig
from armor_runtime.ingest.recording import open_recording
from armor_runtime.ingest.replay import replay_snapshots
from armor_runtime.planning.tick import Runtime
from armor_runtime.robot.urdf import load_urdf
from armor_runtime.service.config import load_config
from armor_runtime.service.runner import replay_commands

pytest.importorskip("rerun", reason="the live view needs rerun-sdk (pip install 'armor-runtime[view]')")

from armor_runtime.view.rerun_sink import STATE_COLORS  # noqa: E402


def _rgba(packed) -> tuple:
    """Rerun stores colours as one 0xRRGGBBAA integer."""
    return ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255, packed & 255)


@pytest.fixture(scope="module")
def reference(recording, config_file):
    """What the runtime computes tick by tick on the recording, taken through the same hook."""
    cfg = load_config(config_file)
    rt = Runtime.from_config(cfg, check_deadline=False)
    snaps = replay_snapshots(open_recording(recording), rt.perception.constellation, cfg.loop.rate_hz,
                             AssemblerConfig.from_config(cfg.ingest))
    seen = []

    def observer(snap, res, q, goal, times):
        seen.append({"points": None if res.cloud is None else len(res.cloud),
                     "self": None if res.cloud is None else res.cloud.n_self,
                     "candidates": None if res.candidates is None else len(res.candidates),
                     "hold": res.command.hold, "reason": res.command.reason, "stale": snap.stale.copy(),
                     "times": dict(times)})

    goal = np.array([float(v) for v in GOAL.split(",")])
    cmds = list(replay_commands(rt, snaps, np.zeros(14), goal, observer))
    return seen, cmds


@pytest.fixture(scope="module")
def replay_rrd(recording, config_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("view")
    rrd, plain, viewed = out / "run.rrd", out / "plain.jsonl", out / "viewed.jsonl"
    assert main(["run", "--config", str(config_file), "--replay", str(recording), f"--goal={GOAL}",
                 "--commands-out", str(plain)]) == 0
    assert main(["run", "--config", str(config_file), "--replay", str(recording), f"--goal={GOAL}",
                 "--commands-out", str(viewed), "--view-save", str(rrd)]) == 0
    return read_rrd(rrd), plain.read_bytes(), viewed.read_bytes()


def test_the_view_does_not_change_a_command(replay_rrd):
    _, plain, viewed = replay_rrd
    assert plain == viewed and len(plain.splitlines()) >= 20


def test_every_tick_is_logged_with_its_cloud_and_candidates(replay_rrd, reference):
    d, _, _ = replay_rrd
    seen, _ = reference
    ticks = d["/world/sensors"]["tick"]
    assert ticks == list(range(1, len(seen) + 1))  # offline: every tick, none dropped
    planned = [i for i, s in enumerate(seen) if s["points"] is not None]
    assert len(planned) >= 10
    cloud = d["/world/cloud/points"]
    assert [cloud["tick"][k] - 1 for k in range(len(cloud["tick"]))] == planned
    assert [len(p) for p in cloud["Points3D:positions"]] == [seen[i]["points"] for i in planned]
    assert [len(p) for p in d["/world/cloud/self_filtered"]["Points3D:positions"]] == [seen[i]["self"]
                                                                                       for i in planned]
    # each of the N = 8 candidates: both hands' paths, k + 1 = 16 points from the current pose
    cand = d["/world/plan/candidates"]
    strips = [cand["LineStrips3D:strips"][cand["tick"].index(i + 1)] for i in planned]
    assert all(len(s) == 2 * seen[i]["candidates"] for s, i in zip(strips, planned))
    assert all(len(path) == 16 for s in strips for path in s)
    chosen = d["/world/plan/chosen"]
    for i, s in enumerate(seen):
        row = chosen["LineStrips3D:strips"][chosen["tick"].index(i + 1)]
        assert len(row) == (0 if s["hold"] else 2)


def test_self_filtered_points_are_kept_apart(robot, tof40):
    """Zones 5-30 cm away land on the robot's own arms and torso: the cloud keeps them apart, on the body."""
    from armor_runtime.core.snapshot import Snapshot
    from armor_runtime.planning.perception import Perception

    rng = np.random.default_rng(3)
    depth = rng.uniform(0.05, 0.3, (40, 64)).astype(np.float32)
    snap = Snapshot(1.0, depth, np.ones((40, 64), bool), np.full(40, 0.99), np.full(40, 0.01), np.zeros(40, bool))
    per = Perception(robot, tof40)
    q = np.zeros(14)
    c = per.cloud(snap, np.zeros((40, 14)), q)
    assert c.n_self > 50 and c.self_points.shape == (c.n_self, 3) and len(c) + c.n_self == c.n_zones
    centers, radius = robot.sphere_centers(q), robot.spheres.radius
    d = np.linalg.norm(c.self_points[:, None] - centers[None], axis=-1) - radius
    assert (d.min(1) <= per.margin + 1e-9).all()  # every one of them is on the body


def test_frustums_are_coloured_by_sensor_state(replay_rrd, reference):
    d, _, _ = replay_rrd
    seen, _ = reference
    fr = d["/world/sensors"]
    fresh, stale = (tuple(int(v) for v in STATE_COLORS[i]) + (255,) for i in (0, 1))
    last = [_rgba(c) for c in fr["LineStrips3D:colors"][-1]]
    want = [stale if s else fresh for s in seen[-1]["stale"]]
    assert last == want and sum(seen[-1]["stale"]) == 4  # board 9 unplugged: its 4 sensors
    assert all(len(strip) == 11 for strip in fr["LineStrips3D:strips"][-1]) and len(want) == 40


def test_robot_primitives_match_the_urdf(replay_rrd):
    d, _, _ = replay_rrd
    urdf = load_urdf(__import__("armor_runtime.robot.model", fromlist=["DEFAULT_URDF"]).DEFAULT_URDF)
    kinds = [p.kind for link in urdf.links.values() for p in link.collisions]
    for kind, entity, column in (("box", "boxes", "Boxes3D:centers"), ("cylinder", "cylinders", "Cylinders3D:centers"),
                                 ("sphere", "spheres", "Ellipsoids3D:centers")):
        if kinds.count(kind):
            rows = d[f"/world/robot/{entity}"][column]
            assert len(rows[-1]) == kinds.count(kind)


def test_stage_times_and_hold_reasons_are_logged(replay_rrd, reference):
    d, _, _ = replay_rrd
    seen, _ = reference
    planned = [s for s in seen if s["points"] is not None]
    stages = d["/timing/stages_ms"]["Scalars:scalars"]  # assemble, perceive, infer, rank, refine, send, tick
    assert len(stages) == len(seen) and all(len(v) == 7 for v in stages)
    infer = [v[2] for v in stages]
    want = [s["times"].get("infer", float("nan")) * 1e3 for s in seen]
    np.testing.assert_allclose(infer, want, rtol=1e-6)  # replays tick on a zero clock: 0 ms, nan in a hold
    assert len(planned) < len(seen)
    log = [t[0] for t in d["/status/log"]["TextLog:text"]]
    reasons = [s["reason"] for s in seen if s["hold"]]
    assert any("sensors stale" in r for r in reasons)
    assert any(t.startswith("hold: ") and "sensors stale" in t for t in log)
    assert [v[0] for v in d["/status/hold"]["Scalars:scalars"]] == [1.0 if s["hold"] else 0.0 for s in seen]


def test_armor_replay_view_shows_sensors_at_the_zero_pose(recording, tmp_path):
    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(recording), "--view-save", str(rrd)]) == 0
    d = read_rrd(rrd)
    depth = d["/sensors/depth"]
    assert len(depth["tick"]) >= 20
    fmt = json.dumps(depth.get("DepthImage:format", [None])[-1])
    assert "64" in fmt and "40" in fmt  # 40 sensors as a 5 x 8 mosaic of 8 x 8 tiles: 64 wide, 40 high
    assert len(d["/world/cloud/points"]["Points3D:positions"][0]) > 500
    assert "/world/plan/candidates" not in d  # no planning in a plain replay


def test_bad_view_options_are_one_line_errors(recording, tmp_path, capsys):
    assert main(["replay", str(recording), "--view-save", str(tmp_path / "no" / "x.rrd")]) == 2
    assert "--view-save" in capsys.readouterr().err
    assert main(["replay", str(recording), "--view", "--view-address", "not-an-ip"]) == 2
    assert "--view-address" in capsys.readouterr().err


def test_a_command_shorter_than_the_candidates_is_drawn(robot, tof40, tmp_path):
    """Safety may clamp or shorten the chosen trajectory: the view draws the command as sent."""
    import rerun as rr

    from armor_runtime.core.command import Command
    from armor_runtime.core.snapshot import Snapshot
    from armor_runtime.view import ViewFrame
    from armor_runtime.view.rerun_sink import RerunSink

    rec = rr.RecordingStream("armor-test")
    rec.save(str(tmp_path / "short.rrd"))
    sink = RerunSink(rec, robot, tof40)
    snap = Snapshot(1.0, np.zeros((40, 64), np.float32), np.zeros((40, 64), bool), np.full(40, 0.95),
                    np.full(40, 0.05), np.zeros(40, bool))
    cands = np.zeros((8, 15, 14))
    cmd = Command(1, 1.0, 1 / 15, np.full((10, 14), 0.1), np.zeros((10, 14)), False, "", 0, False)
    sink(ViewFrame(1, snap, np.zeros(14), np.zeros(14), None, None, cands, cmd, {"tick": 0.01}))
    rec.flush()
    rec.disconnect()
    d = read_rrd(tmp_path / "short.rrd")
    assert [len(p) for p in d["/world/plan/chosen"]["LineStrips3D:strips"][0]] == [11, 11]
    assert len(d["/world/plan/candidates"]["LineStrips3D:strips"][0]) == 16


def test_a_refined_chunk_is_drawn_apart_and_only_when_one_was_sent(robot, tof40, tmp_path):
    """Issue #27: the refined chunk a dead-end tick sent is drawn at world/plan/refined (both
    hands, from the current pose); a tick without one clears it."""
    import rerun as rr

    from armor_runtime.core.command import Command
    from armor_runtime.core.snapshot import Snapshot
    from armor_runtime.view import ViewFrame
    from armor_runtime.view.rerun_sink import RerunSink

    rec = rr.RecordingStream("armor-test")
    rec.save(str(tmp_path / "refined.rrd"))
    sink = RerunSink(rec, robot, tof40)
    snap = Snapshot(1.0, np.zeros((40, 64), np.float32), np.zeros((40, 64), bool), np.full(40, 0.95),
                    np.full(40, 0.05), np.zeros(40, bool))
    cmd = Command(1, 1.0, 1 / 15, np.full((15, 14), 0.1), np.zeros((15, 14)), False, "", -1, False)
    refined = np.linspace(0, 0.2, 15)[:, None] * np.ones(14)
    sink(ViewFrame(1, snap, np.zeros(14), np.zeros(14), None, None, np.zeros((8, 15, 14)), cmd, {"tick": 0.01},
                   refined=refined))
    sink(ViewFrame(2, snap, np.zeros(14), np.zeros(14), None, None, np.zeros((8, 15, 14)), cmd, {"tick": 0.01}))
    rec.flush()
    rec.disconnect()
    strips = read_rrd(tmp_path / "refined.rrd")["/world/plan/refined"]["LineStrips3D:strips"]
    assert [len(p) for p in strips[0]] == [16, 16]
    np.testing.assert_allclose(strips[0][0][-1], robot.hand_positions(refined[-1])[0], atol=1e-6)
    assert len(strips[-1]) == 0
