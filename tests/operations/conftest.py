"""Fixtures for running the CLIs as an operator meets them: real subprocesses, a real full disk
(a small tmpfs), a real read-only file system (tmpfs mounted ro) and a real unprivileged user.

Mounting needs root (or CAP_SYS_ADMIN); where it is not allowed the tests that need it skip."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
NOBODY = 65534


def cli_env(**extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "host"), str(ROOT / "training"), str(ROOT)])
    env.setdefault("MPLCONFIGDIR", "/tmp/armor-tests-mpl")
    env.setdefault("OMP_NUM_THREADS", "1")
    env.pop("ARMOR_DEBUG", None)
    env.update(extra)
    return env


def command(prog: str, *args, user: int | None = None) -> list[str]:
    module = {"armor": "armor_runtime", "armor-train": "armor_train.cli"}.get(prog, prog)
    argv = [sys.executable, "-m", module, *map(str, args)]
    if user is not None:
        argv = ["setpriv", f"--reuid={user}", f"--regid={user}", "--clear-groups", *argv]
    return argv


def run_cli(prog: str, *args, user: int | None = None, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run a CLI; stdout and stderr are decoded exactly (no universal-newline translation, which
    would turn a carriage return into a newline and hide it)."""
    env = cli_env(**({"HOME": "/tmp"} if user is not None else {}))  # nobody's home is not writable
    proc = subprocess.run(command(prog, *args, user=user), capture_output=True, timeout=timeout,
                          env=env, cwd=kw.pop("cwd", "/tmp"), **kw)
    proc.stdout, proc.stderr = proc.stdout.decode(errors="replace"), proc.stderr.decode(errors="replace")
    return proc


def assert_one_sentence(proc: subprocess.CompletedProcess, code: int, *needles: str) -> str:
    """The README's promise: the documented exit code and one line on stderr, never a traceback."""
    err = proc.stderr
    assert "Traceback" not in err, err
    assert proc.returncode == code, (proc.returncode, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


class Mounts:
    """tmpfs mounts made for one test, unmounted afterwards."""

    def __init__(self, base: Path):
        self.base, self.points = base, []

    def tmpfs(self, name: str, size: str = "1m", ro: bool = False) -> Path:
        point = self.base / name
        point.mkdir(parents=True, exist_ok=True)
        opts = f"size={size},mode=1777" + (",ro" if ro else "")
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(point)], capture_output=True, text=True)
        if res.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
        self.points.append(point)
        return point

    def full(self, name: str = "full", size: str = "512k", leave: int = 0, files: dict | None = None) -> Path:
        """A tmpfs with (almost) no space left: ``leave`` bytes stay free; ``files`` are written first."""
        point = self.tmpfs(name, size)
        for fname, text in (files or {}).items():
            (point / fname).write_text(text)
        ballast = point / ".ballast"
        fd = os.open(ballast, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            while True:
                os.write(fd, b"\0" * 4096)
        except OSError:
            pass
        finally:
            os.close(fd)
        if leave:
            os.truncate(ballast, max(0, ballast.stat().st_size - leave))
        return point

    def resize(self, point: Path, size: str) -> None:
        subprocess.run(["mount", "-o", f"remount,size={size}", str(point)], check=True)

    def close(self) -> None:
        for p in reversed(self.points):
            subprocess.run(["umount", "-l", str(p)], capture_output=True)


@pytest.fixture
def mounts(tmp_path):
    m = Mounts(tmp_path)
    yield m
    m.close()


@pytest.fixture
def nobody(tmp_path):
    """Run as an unprivileged user (root ignores file modes); skip where setpriv cannot switch."""
    res = subprocess.run(["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", "true"],
                         capture_output=True)
    if res.returncode != 0:
        pytest.skip("cannot switch to an unprivileged user here")
    os.chmod(tmp_path, 0o755)
    return NOBODY


@pytest.fixture(scope="session")
def small_recording(tmp_path_factory, robot, tof40):
    """0.5 s of all 40 sensors at 15 Hz, a room 1.2 m away: enough for `armor run --replay`."""
    from armor_runtime.ingest import protocol
    from armor_runtime.ingest.recording import RecordingWriter
    from armor_runtime.sensors.fingerprint import content_hash

    d = tmp_path_factory.mktemp("rec")
    os.chmod(d, 0o755)
    path = d / "room.mcap"
    w = RecordingWriter(path, {"constellation_hash": content_hash(robot, tof40), "constellation_name": tof40.name})
    t0 = 1_000_000_000_000
    for i in range(8):
        for s in tof40.sensors:
            d_mm = np.full(64, 1200, np.int16)
            w.write((t0 + int(i * 1e9 / 15) + s.slot * 1_000_000, f"/dev/ttyACM{s.board}",
                     protocol.encode_range(s.board, s.slot, i, i * 66_667 + s.slot * 1000, d_mm,
                                           np.full(64, 5, np.uint8))))
    w.close()
    os.chmod(path, 0o644)
    return path


@pytest.fixture(scope="session")
def replay_config(tmp_path_factory, model_path):
    d = tmp_path_factory.mktemp("cfg")
    os.chmod(d, 0o755)
    os.chmod(model_path, 0o644)
    os.chmod(Path(model_path).parent, 0o755)
    cfg = d / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 4\n')
    os.chmod(cfg, 0o644)
    return cfg


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """A 40-sample dataset in the generator's schema (the training tests' writer)."""
    sys.path.insert(0, str(ROOT / "tests" / "training" / "policy"))
    from policy_fixtures import write_dataset

    d = tmp_path_factory.mktemp("data")
    write_dataset(d, 40)
    return d


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory, tiny_data):
    """A real checkpoint: one optimiser step of the tiny preset through the CLI."""
    out = tmp_path_factory.mktemp("run")
    proc = run_cli("armor-train", "train", tiny_data, "--out", out, "--config", "tiny", "--max-steps", "1",
                   "--quiet", "--threads", "1", "--epochs", "1")
    assert proc.returncode == 0, proc.stderr
    return out / "last.pt"


def wait_for(predicate, timeout: float = 60.0, what: str = "the condition") -> None:
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def popen_cli(prog: str, *args, **kw) -> subprocess.Popen:
    return subprocess.Popen(command(prog, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=cli_env(PYTHONUNBUFFERED="1"), cwd=kw.pop("cwd", "/tmp"), **kw)


@pytest.fixture(scope="session")
def long_recording(tmp_path_factory, robot, tof40):
    """100 s of all 40 sensors at 15 Hz: a replay long enough to be interrupted midway."""
    from armor_runtime.ingest import protocol
    from armor_runtime.ingest.recording import RecordingWriter
    from armor_runtime.sensors.fingerprint import content_hash

    path = tmp_path_factory.mktemp("rec") / "long.mcap"
    w = RecordingWriter(path, {"constellation_hash": content_hash(robot, tof40), "constellation_name": tof40.name})
    t0 = 1_000_000_000_000
    d_mm, st = np.full(64, 1200, np.int16), np.full(64, 5, np.uint8)
    frames = {s.id: protocol.encode_range(s.board, s.slot, 0, 0, d_mm, st) for s in tof40.sensors}
    for i in range(1500):
        for s in tof40.sensors:
            w.write((t0 + int(i * 1e9 / 15) + s.slot * 1_000_000, f"/dev/ttyACM{s.board}",
                     protocol.encode_range(s.board, s.slot, i, i * 66_667, d_mm, st) if i else frames[s.id]))
    w.close()
    return path


@pytest.fixture(scope="session")
def two_boards(tiny):
    """The ingest tests' three 4x4 sensors on boards 7 and 2 (the pty boards)."""
    return tiny


@pytest.fixture
def pty_board_class():
    sys.path.insert(0, str(ROOT / "tests" / "ingest"))
    from pty_board import PtyBoard

    return PtyBoard


def _root_conftest():
    """The suite's top-level conftest (its ONNX model fixture maker), importable by name."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("conftest_root", ROOT / "tests" / "conftest.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["conftest_root"] = mod
    spec.loader.exec_module(mod)


_root_conftest()
