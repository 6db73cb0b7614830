"""Every OS-level failure a user can cause or meet ends as one sentence naming the file and what
to do, with the README's exit code (2 input the user gave, 1 a run that failed), never a
traceback; ``--debug`` shows the traceback. Real directories, a real full disk (tmpfs), a real
read-only file system and a real unprivileged user."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
from conftest import ROOT, assert_one_sentence, cli_env, command, run_cli

# --- a directory where a file was expected -------------------------------------------------------

@pytest.mark.parametrize("args", [
    ("constellation", "check", "{d}"),
    ("run", "--config", "{d}", "--check"),
    ("replay", "{d}"),
    ("robot", "show", "--spheres", "{d}"),
    ("robot", "show", "--urdf", "{d}"),
])
def test_directory_given_as_a_file(tmp_path, args):
    d = tmp_path / "folder"
    d.mkdir()
    proc = run_cli("armor", *(a.format(d=d) for a in args))
    assert_one_sentence(proc, 2, str(d), "is a directory")


def test_directory_given_as_recording_to_run_replay(tmp_path, replay_config):
    proc = run_cli("armor", "run", "--config", replay_config, "--replay", tmp_path)
    assert_one_sentence(proc, 2, str(tmp_path), "is a directory")


# --- text that is not UTF-8 ---------------------------------------------------------------------

def test_config_not_utf8(tmp_path):
    bad = tmp_path / "armor.toml"
    bad.write_bytes(b'[planner]\ncandidates = 8 # \xff\xfe latin-1 \xe9\n')
    assert_one_sentence(run_cli("armor", "run", "--config", bad, "--check"), 2, str(bad), "UTF-8")


def test_sphere_file_not_utf8(tmp_path):
    bad = tmp_path / "spheres.toml"
    bad.write_bytes(b"# \xe9t\xe9\n[meta]\n")
    assert_one_sentence(run_cli("armor", "robot", "show", "--spheres", bad), 2, str(bad), "UTF-8")


# --- permission denied (an unprivileged user: root ignores file modes) ---------------------------

def test_config_permission_denied(public_dir, nobody):
    cfg = public_dir / "armor.toml"
    cfg.write_text("[planner]\ncandidates = 8\n")
    os.chmod(cfg, 0o600)
    assert_one_sentence(run_cli("armor", "run", "--config", cfg, "--check", user=nobody), 2, str(cfg),
                        "permission denied")


def test_commands_out_permission_denied(public_dir, nobody, small_recording, model_path):
    for src in (small_recording, model_path):
        shutil.copy(src, public_dir)
        os.chmod(public_dir / os.path.basename(src), 0o644)
    cfg = public_dir / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{public_dir / os.path.basename(model_path)}"\ncandidates = 4\n')
    os.chmod(cfg, 0o644)
    locked = public_dir / "locked"
    locked.mkdir(mode=0o755)
    out = locked / "cmds.jsonl"
    proc = run_cli("armor", "run", "--config", cfg, "--replay", public_dir / "room.mcap",
                   "--goal=" + ",".join(["0"] * 14), "--commands-out", out, user=nobody)
    assert_one_sentence(proc, 2, str(out), "permission denied")


# --- read-only output folders (tmpfs mounted read-only) -----------------------------------------

def _ro_cases(ro, tiny_data, checkpoint):
    return {
        "demo": ("armor", "demo", "--out", ro / "demo", "--goals", "1", "--frames", "0"),
        "datagen": ("armor-train", "datagen", "--count", "2", "--out", ro / "data", "--workers", "1", "--no-progress"),
        "coverage": ("armor-train", "coverage", "--poses", "2", "--points", "10", "--png", ro / "c.png"),
        "train": ("armor-train", "train", tiny_data, "--out", ro / "run", "--config", "tiny", "--max-steps", "1",
                  "--quiet", "--threads", "1"),
        "export": ("armor-train", "export", checkpoint, "--out", ro / "m.onnx", "--no-check-hash"),
        "fit-spheres": ("armor", "robot", "fit-spheres", "--out", ro / "s.toml"),
    }


@pytest.mark.parametrize("case", ["demo", "datagen", "coverage", "train", "export", "fit-spheres"])
def test_read_only_output(mounts, case, tiny_data, checkpoint):
    ro = mounts.tmpfs("ro", ro=True)
    prog, *args = _ro_cases(ro, tiny_data, checkpoint)[case]
    proc = run_cli(prog, *args)
    assert_one_sentence(proc, 2, str(ro), "read-only file system")


# --- a full disk -------------------------------------------------------------------------------

def test_commands_out_on_a_full_disk(mounts, small_recording, replay_config):
    full = mounts.full()
    out = full / "cmds.jsonl"
    proc = run_cli("armor", "run", "--config", replay_config, "--replay", small_recording,
                   "--goal=" + ",".join(["0"] * 14), "--commands-out", out)
    assert_one_sentence(proc, 1, str(out), "no space left")


def test_coverage_on_a_full_disk(mounts):
    full = mounts.full()
    proc = run_cli("armor-train", "coverage", "--poses", "2", "--points", "10", "--png", full / "c.png")
    assert_one_sentence(proc, 1, str(full / "c.png"), "no space left")


def test_coverage_json_on_a_full_disk(mounts, tmp_path):
    full = mounts.full()
    proc = run_cli("armor-train", "coverage", "--poses", "2", "--points", "10", "--png", tmp_path / "c.png",
                   "--json", full / "c.json")
    assert_one_sentence(proc, 1, str(full / "c.json"), "no space left")


def test_export_on_a_full_disk(mounts, checkpoint):
    full = mounts.full()
    proc = run_cli("armor-train", "export", checkpoint, "--out", full / "m.onnx", "--no-check-hash")
    assert_one_sentence(proc, 1, str(full / "m.onnx"), "no space left")
    assert not (full / "m.onnx").exists() or (full / "m.onnx").stat().st_size == 0


def test_fit_spheres_on_a_full_disk_keeps_the_old_file(mounts):
    full = mounts.full(files={"s.toml": "# the sphere model before\n"})
    proc = run_cli("armor", "robot", "fit-spheres", "--out", full / "s.toml")
    assert_one_sentence(proc, 1, str(full / "s.toml"), "no space left")
    assert (full / "s.toml").read_text() == "# the sphere model before\n"
    assert sorted(p.name for p in full.iterdir()) == [".ballast", "s.toml"]


def test_demo_on_a_full_disk(mounts):
    full = mounts.full()
    proc = run_cli("armor", "demo", "--out", full / "demo", "--goals", "1", "--goal-timeout", "1", "--frames", "0",
                   "--quiet")
    assert_one_sentence(proc, 1, str(full / "demo"), "no space left")


# --- a closed pipe, a missing serial port, --debug ----------------------------------------------

def test_broken_pipe_into_head():
    argv = " ".join(command("armor", "constellation", "check"))
    proc = subprocess.run(["bash", "-c", f"{argv} | head -3; exit ${{PIPESTATUS[0]}}"], capture_output=True,
                          text=True, env=cli_env(), timeout=60)
    assert len(proc.stdout.splitlines()) == 3
    assert proc.stderr == "", proc.stderr
    assert proc.returncode in (0, 141)


def test_flash_with_no_board():
    """`make flash PORT=... BOARD_ID=3` with nothing plugged in."""
    proc = subprocess.run([sys.executable, "-m", "firmware.tools.flash", "--port", "/dev/ttyACM97", "--board", "3"],
                          capture_output=True, text=True, env=cli_env(), cwd=ROOT, timeout=300)
    assert_one_sentence(proc, 2, "/dev/ttyACM97")


def test_debug_shows_the_traceback(tmp_path):
    proc = run_cli("armor", "constellation", "check", tmp_path, "--debug")
    assert proc.returncode == 2 and "Traceback" in proc.stderr and "is a directory" in proc.stderr
    proc = run_cli("armor", "--debug", "robot", "show", "--spheres", tmp_path)
    assert proc.returncode == 2 and "Traceback" in proc.stderr


# --- datagen: a full disk, and its workers when the parent is killed ------------------------------

def _read_shard(path):
    import h5py

    with h5py.File(path, "r") as f:
        n = int(f.attrs["written"])  # rows; a scene can give several
        return int(f.attrs.get("scenes_written", n)), {k: f[k][:n] for k in ("qpos", "goal", "actions", "tof_depth",
                                                                              "seed", "index")}


def test_datagen_on_a_full_disk_stops_cleanly_and_resumes(mounts, tmp_path):
    import numpy as np

    disk = mounts.tmpfs("small", "2000k")
    args = ("datagen", "--count", "120", "--seed", "4", "--workers", "1", "--no-progress", "--out")
    proc = run_cli("armor-train", *args, disk / "d")
    assert proc.returncode != -11  # HDF5 used to segfault here
    assert_one_sentence(proc, 1, "no space left", str(disk / "d"))
    shard = disk / "d" / "shard-00000-of-00001.h5"
    written, _ = _read_shard(shard)  # the partial shard opens and is consistent
    assert 0 < written < 120
    mounts.resize(disk, "16m")
    assert run_cli("armor-train", *args, disk / "d").returncode == 0  # the same command resumes it
    assert run_cli("armor-train", *args, tmp_path / "fresh").returncode == 0
    (n1, resumed), (n2, fresh) = _read_shard(shard), _read_shard(tmp_path / "fresh" / shard.name)
    assert n1 == n2 == 120
    for k in fresh:
        np.testing.assert_array_equal(resumed[k], fresh[k])


def test_datagen_workers_die_quietly_with_a_killed_parent(tmp_path):
    import signal
    import time

    proc = subprocess.Popen(command("armor-train", "datagen", "--count", "4000", "--workers", "2", "--no-progress",
                                    "--out", tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=cli_env(), cwd="/tmp")
    shard = tmp_path / "shard-00000-of-00001.h5"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not shard.exists() or shard.stat().st_size < 60_000):
        time.sleep(0.2)
    assert shard.exists(), "datagen wrote nothing in 120 s"
    time.sleep(1.0)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=60)  # returns once every worker has closed stderr
    assert proc.returncode == -9
    assert "Traceback" not in err and "Error" not in err, err
