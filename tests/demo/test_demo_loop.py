"""``armor demo`` end to end, shortened: the closed loop runs, moves the robot and leaves its files."""

from __future__ import annotations

import json
import re

import pytest

from armor_runtime.cli import main
from armor_runtime.planning.policy import DEFAULT_MODEL

SHORT = ["--goals", "2", "--goal-timeout", "3", "--frames", "2", "--quiet"]


def functional_problems(summary) -> list[str]:
    """The loop's problems but its rate: that depends on what else the machine runs, and is
    measured by `make bench` (bench_tick), never asserted in a test."""
    return [p for p in summary["problems"] if not p.startswith("the loop ran at")]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory, model_path):
    out = tmp_path_factory.mktemp("demo")
    rc = main(["demo", "--out", str(out), "--model", str(model_path), *SHORT])
    return rc, out, json.loads((out / "summary.json").read_text())


def test_demo_loop_runs_closed_and_writes_its_files(demo_run):
    rc, out, s = demo_run
    assert not functional_problems(s), s["problems"]
    # the exit status is the run's verdict: every goal reached and no contact, nothing else
    assert s["ok"] == (s["goals_reached"] == s["goals_total"] and s["contacts_any_robot_part"] == 0)
    assert rc == (0 if s["ok"] else 1)
    assert len(s["failures"]) == len(s["goals_missed"]) + (1 if s["contacts_any_robot_part"] else 0)
    assert s["hold_share"] == pytest.approx(sum(s["hold_reasons"].values()) / s["ticks"])
    assert s["holds"] == sum(s["hold_reasons"].values()) + 1  # and the final hold after the course
    assert s["executor"] == "retime" and s["recovery"]["enabled"]
    assert s["model_data"]["note"] == "test fixture, not trained"  # what the model is, from its own metadata
    for name in ("run.mcap", "commands.jsonl", "timeline.png", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    frames = sorted((out / "frames").glob("*.png"))
    assert len(frames) >= 2 and all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in frames)
    # every sensor frame the boards sent went through the ptys and was decoded
    assert s["sensor_frames_sent"] > 40 * 10
    assert s["sensor_frames_applied"] >= 0.95 * s["sensor_frames_sent"]
    # the loop is closed: the runtime's commands moved the simulated robot toward its goals
    assert s["moving_ticks"] > 0
    assert s["hand_travel_m"] > 0.05
    assert any(g["final_hand_error_m"] < g["start_hand_error_m"] - 0.02 for g in s["goals"])
    # a goal the hands were already at when it was sent is told apart from one a move reached
    for g in s["goals"]:
        assert g["already_there"] == (g["reached"] and g["start_hand_error_m"] <= 0.10)
    assert s["goals_reached_by_moving"] == sum(g["reached"] and not g["already_there"] for g in s["goals"])
    cmds = (out / "commands.jsonl").read_text().splitlines()
    assert len(cmds) == s["ticks"]
    assert any(not json.loads(c)["hold"] for c in cmds)


def test_a_missed_goal_fails_the_demo_with_exit_1(tmp_path, model_path, capsys):
    """A 1 cm reach in half a second cannot be met: the run is a failure, said so, exit 1."""
    rc = main(["demo", "--out", str(tmp_path), "--model", str(model_path), "--goals", "1", "--goal-timeout", "0.5",
               "--reach", "0.01", "--frames", "0", "--quiet"])
    s = json.loads((tmp_path / "summary.json").read_text())
    assert rc == 1
    assert not s["ok"] and s["goals_reached"] == 0  # (loop_ok is about the machine: not asserted here)
    assert s["goals_missed"] == ["reach forward"]
    assert "goal 'reach forward' not reached" in capsys.readouterr().err


def test_demo_recording_replays_through_armor_replay(demo_run, capsys):
    _, out, s = demo_run
    assert main(["replay", str(out / "run.mcap")]) == 0
    text = capsys.readouterr().out
    m = re.search(r"from (\d+) ports, (\d+) sensor frames", text)
    assert m and int(m.group(1)) == 10
    assert int(m.group(2)) == s["sensor_frames_applied"]
    assert "0 CRC, 0 malformed" in text


def test_demo_without_the_model_fails_naming_it(tmp_path, capsys):
    missing = tmp_path / "armor_small.onnx"
    assert main(["demo", "--out", str(tmp_path / "o"), "--model", str(missing), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "no such policy model" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason=f"{DEFAULT_MODEL.name} is not shipped in this checkout")
def test_demo_with_the_shipped_model(tmp_path, shipped_model_mismatch):
    stale = shipped_model_mismatch(DEFAULT_MODEL)
    if stale:
        pytest.skip(stale)
    rc = main(["demo", "--out", str(tmp_path), "--goals", "1", "--goal-timeout", "3", "--frames", "0", "--quiet"])
    if rc == 2:  # the shipped model was made for other robot geometry: refused at start-up, by name
        pytest.skip("the shipped model does not match this robot model's hash")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert not functional_problems(s), s["problems"]
    assert rc == (0 if s["ok"] else 1)
    assert s["model"] == str(DEFAULT_MODEL) and s["moving_ticks"] > 0


def test_demo_scene_mcap_holds_foxglove_point_clouds_and_scene_updates(demo_run):
    import base64

    import numpy as np
    from mcap.reader import make_reader

    _, out, s = demo_run
    with open(out / "scene.mcap", "rb") as f:
        msgs = [(schema.name, json.loads(m.data)) for schema, _, m in make_reader(f).iter_messages()]
    clouds = [m for name, m in msgs if name == "foxglove.PointCloud"]
    updates = [m for name, m in msgs if name == "foxglove.SceneUpdate"]
    assert len(clouds) == len(updates) > 0.5 * s["ticks"]
    pts = np.frombuffer(base64.b64decode(clouds[-1]["data"]), np.float32).reshape(-1, 3)
    assert clouds[-1]["point_stride"] == 12 and np.isfinite(pts).all()
    ent = updates[-1]["entities"][0]
    assert ent["frame_id"] == "torso_link"
    assert len(ent["cubes"]) + len(ent["cylinders"]) >= 3  # the course's obstacles
    assert len(ent["spheres"]) > 80  # the robot's collision spheres, the lamp and the goal marks
