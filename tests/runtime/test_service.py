"""The service under a fake systemd: READY then WATCHDOG on NOTIFY_SOCKET, STATUS, and SIGTERM ->
a final hold; plus the notify protocol itself and the configuration's errors."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
import tty

import numpy as np
import pytest
from live_service import stop

from armor_runtime.cli import main
from armor_runtime.core.errors import InputError
from armor_runtime.core.stagetiming import read_status, render_status, runtime_section
from armor_runtime.service.config import config_from_dict, load_config
from armor_runtime.service.sdnotify import Notifier

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_notifier_writes_the_protocol_to_an_abstract_or_path_socket(tmp_path):
    for name in (str(tmp_path / "notify"), f"@armor-test-{os.getpid()}"):
        srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        srv.bind(("\0" + name[1:]) if name.startswith("@") else name)
        n = Notifier({"NOTIFY_SOCKET": name, "WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid())})
        assert n.enabled and n.watchdog_s == 0.5
        assert n.ready("up") and n.watchdog() and n.status("a\nb")
        got = [srv.recv(4096).decode() for _ in range(3)]
        assert got == ["READY=1\nSTATUS=up", "WATCHDOG=1", "STATUS=a b"]
        n.close()
        srv.close()
    quiet = Notifier({})
    assert not quiet.enabled and not quiet.ready() and quiet.watchdog_s is None
    assert Notifier({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"}).watchdog_s is None


def test_service_notifies_ready_then_watchdog_and_sigterm_sends_a_final_hold(tmp_path, model_path):
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.settimeout(20)
    controller = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    controller.bind(("127.0.0.1", 0))
    controller.settimeout(20)
    listen = _free_port()
    master, slave = os.openpty()  # a board port that stays silent: every sensor is stale
    tty.setraw(slave)
    status = tmp_path / "status.json"
    ctl = controller.getsockname()[1]
    cfg = tmp_path / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 4\n'
                   f'[ingest]\nports = ["{os.ttyname(slave)}"]\nwait_for_boards_s = 0.0\n'
                   f'[loop]\nstatus_path = "{status}"\n'
                   f'[interface]\nlisten = "127.0.0.1:{listen}"\ncontroller = "127.0.0.1:{ctl}"\n')
    env = {**os.environ, "NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": "300000",
           "OPENBLAS_NUM_THREADS": "1"}
    env.pop("WATCHDOG_PID", None)
    proc = subprocess.Popen([sys.executable, "-m", "armor_runtime", "run", "--config", str(cfg)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        msgs = []
        while not any("WATCHDOG=1" in m for m in msgs):
            msgs.append(notify.recv(4096).decode())
        ready = next(i for i, m in enumerate(msgs) if "READY=1" in m)
        assert ready < next(i for i, m in enumerate(msgs) if "WATCHDOG=1" in m)
        q = [0.1] * 14
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(json.dumps({"type": "joint_state", "q": q}).encode(), ("127.0.0.1", listen))
        first = json.loads(controller.recv(65536))
        assert first["hold"] and ("sensors stale" in first["reason"] or "joint state" in first["reason"])
        deadline = time.monotonic() + 10
        while not status.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        st = read_status(status)
        assert st["state"] == "running" and st["stages"]["tick"]["n"] >= 1
        assert "tick" in render_status(st) and "runtime  pid" in runtime_section(status)
        tx.sendto(json.dumps({"type": "joint_state", "q": q}).encode(), ("127.0.0.1", listen))
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        last = None
        controller.settimeout(0.5)
        try:
            while True:
                last = json.loads(controller.recv(65536))
        except TimeoutError:
            pass
        assert last["hold"] and last["reason"] == "runtime stopping (signal 15)"
        np.testing.assert_allclose(last["positions"], [q])
        assert all(v == 0 for v in last["velocities"][0])
        notify.settimeout(0.5)
        rest = []
        try:
            while True:
                rest.append(notify.recv(4096).decode())
        except TimeoutError:
            pass
        assert any("STOPPING=1" in m for m in rest)
        assert "sent final hold" in err
    finally:
        stop(proc, master, slave)
        notify.close()
        controller.close()


def test_the_example_config_is_the_defaults():
    """The shipped file is the built-in defaults but for one choice: the service listens on a Unix
    socket (only named local users command), the defaults on loopback UDP (development, demos)."""
    from dataclasses import replace

    ex = load_config(os.path.join(ROOT, "deploy", "armor.toml"))
    d = config_from_dict({})
    assert ex.planner.candidates == d.planner.candidates and ex.ranker == d.ranker and ex.safety == d.safety
    assert ex.interface.listen == "unix:/run/armor/interface.sock"
    unix = {"listen": ex.interface.listen, "controller": "unix:/run/armor/controller.sock"}
    assert ex.interface == replace(d.interface, **unix)
    assert ex.loop == d.loop and ex.perception == d.perception
    assert ex.executor == d.executor and ex.recovery == d.recovery


@pytest.mark.parametrize("doc, words", [
    ({"planer": {}}, "unknown table [planer]"),
    ({"planner": {"candidatez": 3}}, "[planner]: unknown key 'candidatez'"),
    ({"planner": {"candidates": "8"}}, "'candidates' must be a int"),
    ({"planner": {"candidates": 0}}, "'candidates' must be >= 1"),
    ({"ranker": {"kind": "quick"}}, "'kind' must be one of auto, kernel, fast, exact"),
    ({"safety": {"velocity_scale": 1.5}}, "'velocity_scale' must be > 0 and <= 1"),
    ({"interface": {"listen": "localhost"}}, "'listen' must be HOST:PORT"),
    ({"loop": {"rate_hz": float("nan")}}, "'rate_hz' must be a finite number"),
    ({"planner": {"providers": []}}, "at least one execution provider"),
    ({"ingest": {"ports": [1]}}, "'ports' must be a list of str"),
    ({"executor": {"kind": "smooth"}}, "'kind' must be one of retime, ensemble, commit, replan"),
    ({"executor": {"commit_steps": 0}}, "'commit_steps' must be >= 1"),
    ({"recovery": {"enabled": 1}}, "'enabled' must be a bool"),
    ({"recovery": {"after_s": -0.1}}, "'after_s' must be >= 0"),
    ({"recovery": {"strategies": ["retreat", "pray"]}}, "'strategies' must list distinct names out of"),
    ({"recovery": {"strategies": ["retreat", "retreat"]}}, "'strategies' must list distinct names out of"),
])
def test_config_errors_name_the_file_table_and_key(doc, words):
    with pytest.raises(InputError) as e:
        config_from_dict(doc, "/etc/armor/armor.toml")
    assert words in str(e.value) and str(e.value).startswith("/etc/armor/armor.toml")


def test_armor_run_with_a_bad_config_is_one_line_and_exit_2(tmp_path, capsys):
    cfg = tmp_path / "armor.toml"
    cfg.write_text("[ranker]\nkind = 'quick'\n")
    assert main(["run", "--config", str(cfg), "--check"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'kind' must be one of auto, kernel, fast, exact" in err
    cfg.write_text("[planner]\nmodel = 'nowhere.onnx'\n")
    assert main(["run", "--config", str(cfg), "--check"]) == 2
    assert "no such policy model" in capsys.readouterr().err


def test_armor_run_check_loads_the_model(tmp_path, model_path, capsys):
    cfg = tmp_path / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 8\n')
    assert main(["run", "--config", str(cfg), "--check"]) == 0
    assert "8 candidates" in capsys.readouterr().out
