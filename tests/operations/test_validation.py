"""Validation that stops what would fail later: `armor run --check` checks what a live start
needs; `armor constellation check` finds sensors inside the robot's body, off its surface or
facing into it (from the URDF's collision primitives); numeric options are range-checked."""

from __future__ import annotations

import re

import pytest
from conftest import assert_one_sentence, run_cli

from armor_runtime.sensors.constellation import DEFAULT_CONSTELLATION, load_constellation


def _config(tmp_path, model_path, extra: str = "") -> str:
    cfg = tmp_path / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 4\n' + extra)
    return cfg


def test_check_passes_a_good_config(tmp_path, model_path):
    proc = run_cli("armor", "run", "--check", "--config", _config(tmp_path, model_path))
    assert proc.returncode == 0 and " ok;" in proc.stdout and "warning" not in proc.stderr, proc.stderr


def test_check_needs_the_configured_board_map(tmp_path, model_path):
    cfg = _config(tmp_path, model_path, '[ingest]\nboard_map = "boards.toml"\n')
    assert_one_sentence(run_cli("armor", "run", "--check", "--config", cfg), 2, str(tmp_path / "boards.toml"),
                        "not found")


@pytest.mark.parametrize("key,mode,words", [
    ("00" * 32, 0o644, "readable by others (mode 644)"),
    ("xy", 0o600, "key of 2 bytes, need at least 16"),
])
def test_check_refuses_the_key_file_a_live_start_refuses(tmp_path, model_path, key, mode, words):
    """One validation path: `--check` passed a world-readable or 2-byte key that the start refused."""
    keyfile = tmp_path / "armor.key"
    keyfile.write_text(key)
    keyfile.chmod(mode)
    cfg = _config(tmp_path, model_path, f'[interface]\nauth_key_file = "{keyfile}"\n'
                                        f'[loop]\nstatus_path = ""\n[ingest]\nwait_for_boards_s = 0.0\n')
    check = assert_one_sentence(run_cli("armor", "run", "--check", "--config", cfg), 2, str(keyfile), words)
    live = assert_one_sentence(run_cli("armor", "run", "--config", cfg, "--ticks", "1", "--log-level=ERROR"), 2)
    assert check == live


def test_record_refuses_a_serial_port_that_is_not_there(tmp_path):
    proc = run_cli("armor", "record", tmp_path / "r.mcap", "--ports", "/dev/ttyNOPE", "--duration", "2")
    assert_one_sentence(proc, 2, "--ports /dev/ttyNOPE: no such serial port")
    assert not (tmp_path / "r.mcap").exists() and proc.stdout == ""


def test_check_resolves_the_hosts(tmp_path, model_path):
    cfg = _config(tmp_path, model_path, '[interface]\ncontroller = "no-such-controller.invalid:47611"\n')
    assert_one_sentence(run_cli("armor", "run", "--check", "--config", cfg), 2, "no-such-controller.invalid",
                        "does not resolve")


def test_check_flags_a_listen_address_open_to_the_network(tmp_path, model_path):
    cfg = _config(tmp_path, model_path, '[interface]\nlisten = "0.0.0.0:47610"\n')
    assert_one_sentence(run_cli("armor", "run", "--check", "--config", cfg), 2, "0.0.0.0:47610")  # no auth: refused
    cfg = _config(tmp_path, model_path, '[interface]\nlisten = "0.0.0.0:47610"\nallow_unauthenticated = true\n')
    proc = run_cli("armor", "run", "--check", "--config", cfg)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"warning: .*listen = '0\.0\.0\.0:47610' accepts goals .* from other machines", proc.stderr)


def _moved(tmp_path, robot, sensor: int, text: str, new: str):
    src = DEFAULT_CONSTELLATION.read_text()
    head, sep, rest = src.partition(f"[[sensor]]\nid = {sensor}\n")
    block, nxt, tail = rest.partition("[[sensor]]")
    assert text in block
    path = tmp_path / "moved.toml"
    path.write_text(head + sep + block.replace(text, new) + nxt + tail)
    return path


@pytest.mark.parametrize("sensor,old,new,words", [
    (0, "xyz = [0.04, 0.0, -0.05]", "xyz = [0.0, 0.0, -0.05]", "mm inside the collision body of"),  # upper arm axis
    (0, 'link = "left_upper_arm_yaw_link"\nxyz = [0.04, 0.0, -0.05]', 'link = "torso_link"\nxyz = [0.0, 0.0, 0.0]',
     "inside the collision body of torso_link"),  # the torso's origin
    (0, "xyz = [0.04, 0.0, -0.05]", "xyz = [0.20, 0.0, -0.05]", "off its link's surface"),
    (0, "rpy = [-1.570796, -0.0, -1.570796]", "rpy = [1.570796, -0.0, -1.570796]", "faces into its link"),
])
def test_constellation_check_finds_misplaced_sensors(tmp_path, robot, sensor, old, new, words):
    from armor_runtime.sensors.constellation import mounting_problems

    path = _moved(tmp_path, robot, sensor, old, new)
    problems = mounting_problems(load_constellation(path, robot), robot)
    assert len(problems) == 1 and f"sensor {sensor} on" in problems[0] and words in problems[0], problems
    proc = run_cli("armor", "constellation", "check", path)
    assert proc.returncode == 1 and "FAILED: 1 of 40" in proc.stdout and words in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_shipped_constellations_are_on_the_surface(robot):
    from armor_runtime.sensors.constellation import EXO_CONSTELLATION, mounting_problems

    for path in (DEFAULT_CONSTELLATION, EXO_CONSTELLATION):
        assert mounting_problems(load_constellation(path, robot), robot) == []


def test_check_runs_the_mounting_check(tmp_path, robot):
    from conftest_root import make_policy_onnx

    from armor_runtime.sensors.fingerprint import content_hash

    path = _moved(tmp_path, robot, 0, "xyz = [0.04, 0.0, -0.05]", "xyz = [0.0, 0.0, -0.05]")
    model = tmp_path / "m.onnx"  # a model made for the moved constellation, so the hash check passes
    make_policy_onnx(model, content_hash(robot, load_constellation(path, robot)))
    cfg = _config(tmp_path, model, f'[robot]\nconstellation = "{path}"\n')
    proc = run_cli("armor", "run", "--check", "--config", cfg, "--log-level=ERROR")
    assert proc.returncode == 1 and "FAILED: 1 sensors" in proc.stdout, proc.stdout + proc.stderr
    assert "sensor 0 on left_upper_arm_yaw_link is" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("argv,words", [
    (("run", "--ticks", "-1"), "--ticks must be at least 1"),
    (("run", "--ticks", "0"), "--ticks must be at least 1"),
    (("record", "x.mcap", "--duration", "-1"), "--duration must be positive"),
    (("record", "x.mcap", "--duration", "0"), "--duration must be positive"),
    (("demo", "--goals", "0"), "--goals must be at least 1"),
    (("demo", "--goals", "-2"), "--goals must be at least 1"),
])
def test_numeric_options(argv, words, tmp_path):
    proc = run_cli("armor", *argv, cwd=tmp_path, timeout=60)
    assert_one_sentence(proc, 2, words)
    assert not (tmp_path / "x.mcap").exists()
