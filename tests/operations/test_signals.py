"""Ctrl-C exits 130 and SIGTERM exits cleanly (143; the service 0, as systemd expects) for every
long-running command, each leaving consistent outputs: the service's final hold and "stopped"
status, a finished recording, the demo's summary of what ran, a resumable shard, no temporary
checkpoint. The signals go to real subprocesses."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import tty

import pytest
from conftest import ROOT, assert_one_sentence, cli_env, popen_cli, run_cli, wait_for

SIGNALS = [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")]


def _stop(proc, sig, timeout=120):
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return out, err


class Done:
    def __init__(self, proc, out, err):
        self.returncode, self.stdout, self.stderr = proc.returncode, out, err


@pytest.mark.parametrize("sig,code,word", SIGNALS)
def test_run_replay(sig, code, word, long_recording, replay_config, tmp_path):
    out = tmp_path / "cmds.jsonl"
    proc = popen_cli("armor", "run", "--config", replay_config, "--replay", long_recording,
                     "--goal=" + ",".join(["0"] * 14), "--commands-out", out, "--log-level", "ERROR")
    wait_for(lambda: out.exists() and out.stat().st_size > 20_000, what="commands")
    done = Done(proc, *_stop(proc, sig))
    assert_one_sentence(done, code, word)
    lines = out.read_text().splitlines()
    json.loads(lines[-1])  # the file is closed after a complete line
    assert 1 < len(lines) < 1500  # stopped midway


def _live_config(tmp_path, model_path, port):
    status = tmp_path / "status.json"
    ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctl.bind(("127.0.0.1", 0))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        listen = s.getsockname()[1]
    cfg = tmp_path / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 4\n'
                   f'[ingest]\nports = ["{port}"]\nwait_for_boards_s = 0.0\n'
                   f'[loop]\nstatus_path = "{status}"\n'
                   f'[interface]\nlisten = "127.0.0.1:{listen}"\ncontroller = "127.0.0.1:{ctl.getsockname()[1]}"\n')
    return cfg, status, ctl


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 0)])
def test_live_service_stops_with_a_final_hold_and_status_stopped(sig, code, tmp_path, model_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    cfg, status, ctl = _live_config(tmp_path, model_path, os.ttyname(slave))
    try:
        proc = popen_cli("armor", "run", "--config", cfg)
        wait_for(lambda: proc.poll() is not None or (status.exists() and
                                                     json.loads(status.read_text())["state"] == "running"),
                 what="status")
        assert proc.poll() is None, proc.communicate()
        _, err = _stop(proc, sig)
        assert proc.returncode == code, err
        assert "Traceback" not in err and "sent final hold" in err
        assert json.loads(status.read_text())["state"] == "stopped"
    finally:
        os.close(master)
        os.close(slave)
        ctl.close()


@pytest.mark.parametrize("sig,code,word", SIGNALS)
def test_doctor(sig, code, word, tmp_path):
    master, slave = os.openpty()
    try:
        proc = popen_cli("armor", "doctor", "--interval", "0.2", "--ports", os.ttyname(slave),
                         "--runtime-status", tmp_path / "none.json")
        wait_for(lambda: os.path.exists(f"/proc/{proc.pid}") and _has_output(proc), what="the table")
        out, err = _stop(proc, sig)
        assert_one_sentence(Done(proc, out, err), code, word)
    finally:
        os.close(master)
        os.close(slave)


def _has_output(proc):
    import select

    r, _, _ = select.select([proc.stdout], [], [], 0)
    return bool(r)


@pytest.mark.parametrize("sig,code,word", SIGNALS)
def test_record_finishes_the_file(sig, code, word, tmp_path, pty_board_class, two_boards):
    from armor_runtime.ingest.recording import open_recording

    a = pty_board_class(7, str(tmp_path / "b7"), slots=(1, 3), zones=16, rate_hz=10)
    b = pty_board_class(2, str(tmp_path / "b2"), slots=(0,), zones=16, rate_hz=10)
    out = tmp_path / "r.mcap"
    try:
        proc = popen_cli("armor", "record", out, "--ports", a.link, b.link, "--constellation", two_boards.path)
        # events at the recorder, not the boards' own pace: both ports opened and asked for HELLO
        # (a loaded machine once took longer to start the recorder than the boards took to send 15
        # frames, and board 7 was "not found"), then 15 more frames from each
        wait_for(lambda: a.requests >= 1 and b.requests >= 1, timeout=120, what="the recorder to open both ports")
        since = a.sent[1], b.sent[0]
        wait_for(lambda: a.sent[1] >= since[0] + 15 and b.sent[0] >= since[1] + 15, what="the boards to stream")
        stdout, err = _stop(proc, sig)
    finally:
        a.close()
        b.close()
    assert proc.returncode == code, err
    assert "Traceback" not in err and "warning" not in err, err  # both boards were there until the end
    assert err.strip().splitlines()[-1].endswith(word) and "wrote" in stdout
    rec = open_recording(out)
    assert rec.stopped is None and len(list(rec.chunks())) > 20


@pytest.mark.parametrize("sig,code,word", SIGNALS[1:])
def test_demo_writes_its_summary(sig, code, word, tmp_path):
    out = tmp_path / "demo"
    proc = popen_cli("armor", "demo", "--out", out, "--frames", "1", "--quiet")
    wait_for(lambda: (out / "commands.jsonl").exists() and (out / "commands.jsonl").stat().st_size > 300_000,
             timeout=120, what="the loop")
    stdout, err = _stop(proc, sig)
    assert proc.returncode == code, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].endswith(word), err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] == signal.Signals(sig).name and not summary["ok"]
    assert summary["ticks"] > 0 and summary["goals_total"] == 4
    assert "armor demo:" in stdout and "timeline.png" in " ".join(summary["files"])
    assert (out / "run.mcap").exists() and (out / "timeline.png").exists()


def _written(path):
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return int(f.attrs.get("scenes_written", f.attrs["written"]))
    except (OSError, KeyError):
        return 0


@pytest.mark.parametrize("sig,code,word", SIGNALS)
def test_datagen_leaves_a_resumable_shard(sig, code, word, tmp_path):
    args = ("datagen", "--count", "160", "--seed", "2", "--workers", "2", "--no-progress", "--out", tmp_path)
    shard = tmp_path / "shard-00000-of-00001.h5"
    # a new session: Ctrl-C at a terminal reaches the whole process group, workers included
    proc = popen_cli("armor-train", *args, start_new_session=True)
    wait_for(lambda: shard.exists() and shard.stat().st_size > 100_000, timeout=120, what="the first blocks")
    # Ctrl-C reaches the whole group; SIGTERM comes from a scheduler or kill, to the parent
    os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert_one_sentence(Done(proc, out, err), code, word)
    assert 0 < _written(shard) < 160
    again = run_cli("armor-train", *args)
    assert again.returncode == 0, again.stderr
    assert _written(shard) == 160


@pytest.mark.parametrize("sig,code,word", SIGNALS)
def test_train_leaves_no_temporary_checkpoint(sig, code, word, tmp_path, tiny_data):
    import torch

    run = tmp_path / "run"
    proc = popen_cli("armor-train", "train", tiny_data, "--out", run, "--config", "tiny", "--epochs", "100000",
                     "--quiet", "--threads", "1")
    wait_for(lambda: (run / "last.pt").exists(), timeout=180, what="the first checkpoint")
    out, err = _stop(proc, sig)
    # SIGTERM: train saves last.pt at the next step and says so on stdout; Ctrl-C: the CLI's line
    assert proc.returncode == code and "Traceback" not in err, err
    assert len([ln for ln in err.splitlines() if ln.strip()]) <= 1, err
    assert not list(run.glob("*.tmp")), sorted(run.iterdir())
    assert torch.load(run / "last.pt", weights_only=False)["format"]


def test_an_interrupted_checkpoint_write_leaves_no_temporary_file(tmp_path):
    """Ctrl-C inside torch.save (the one-in-two case of the issue), made deterministic."""
    from armor_train.policy.train import save_checkpoint

    class CtrlC:
        def __reduce__(self):
            raise KeyboardInterrupt

    (tmp_path / "last.pt").write_bytes(b"previous")
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(tmp_path / "last.pt", model=CtrlC())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]
    assert (tmp_path / "last.pt").read_bytes() == b"previous"


@pytest.mark.parametrize("where", ["exec", "eval"])
def test_ctrl_c_inside_string_code_still_exits_130_under_python_m(where, tmp_path):
    """CPython remembers a KeyboardInterrupt that ended string ``exec``/``eval`` code (namedtuple,
    dataclass and string annotations run such code during imports) and, under ``python -m``, kills
    itself with SIGINT after ``sys.exit(130)``: CI saw ``armor-train train`` print "interrupted"
    and exit -2. The CLI boundary must keep its documented code."""
    (tmp_path / "ctrlc_cli.py").write_text(
        "import argparse, sys\n"
        "from armor_runtime.cli import dispatch\n"
        f"def run(args):\n    {where}('(_ for _ in ()).throw(KeyboardInterrupt)', {{}})\n"
        "p = argparse.ArgumentParser(prog='ctrlc')\np.set_defaults(func=run)\n"
        "sys.exit(dispatch(p, []))\n")
    env = cli_env(PYTHONPATH=os.pathsep.join([str(ROOT / "host"), str(tmp_path)]))
    proc = subprocess.run([sys.executable, "-m", "ctrlc_cli"], capture_output=True, text=True, env=env, timeout=60)
    assert_one_sentence(proc, 130, "ctrlc: interrupted")


@pytest.mark.parametrize("sig,code,word", SIGNALS)
def test_a_signal_that_lands_in_a_finalizer_still_ends_the_command(sig, code, word, tmp_path):
    """A signal that arrives inside ``__del__`` cannot become an exception there (Python prints it
    as "Exception ignored" and drops it), so the boundary defers it. The deferred signal must end
    the command with its documented code even when the command returns right after the
    finalizer: CI once saw the re-sent SIGTERM arrive after the boundary had restored the default
    action, and the process died of it (-15) instead of exiting 143."""
    (tmp_path / "del_cli.py").write_text(
        "import argparse, sys, time\n"
        "from armor_runtime.cli import dispatch\n"
        "class Slow:\n"
        "    def __del__(self):\n"
        "        print('in finalizer', flush=True)\n"
        "        end = time.monotonic() + 1.0\n"
        "        while time.monotonic() < end:\n"
        "            time.sleep(0.005)\n"
        "def run(args):\n    s = Slow()\n    del s\n    return 0\n"
        "p = argparse.ArgumentParser(prog='delcli')\np.set_defaults(func=run)\n"
        "sys.exit(dispatch(p, []))\n")
    env = cli_env(PYTHONPATH=os.pathsep.join([str(ROOT / "host"), str(tmp_path)]))
    proc = subprocess.Popen([sys.executable, "-m", "del_cli"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    assert proc.stdout.readline().strip() == "in finalizer"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert "Exception ignored" not in err, err
    assert_one_sentence(Done(proc, out, err), code, f"delcli: {word}")


def _loading(pid: int) -> bool:
    """The command is importing its modules: numpy's extension is mapped (CLI boundary not yet entered)."""
    try:
        with open(f"/proc/{pid}/maps") as f:
            return "_multiarray_umath" in f.read()
    except OSError:
        return False


STARTING = [
    (("armor", "robot", "show"), signal.SIGINT),
    (("armor", "doctor", "--once", "--wait", "0", "--ports", "/dev/null"), signal.SIGINT),
    (("armor", "run", "--check", "--config", "CONFIG"), signal.SIGINT),
    (("armor", "replay", "RECORDING"), signal.SIGINT),
    (("armor-train", "stats", "--help"), signal.SIGINT),
    (("armor", "robot", "show"), signal.SIGTERM),
]


@pytest.mark.parametrize("argv,sig", STARTING, ids=[" ".join(a[:2]) + f"-{s.name}" for a, s in STARTING])
def test_a_signal_while_the_command_is_starting(argv, sig, replay_config, small_recording):
    """Ctrl-C in the first seconds, while the modules load, was a KeyboardInterrupt traceback and
    death by SIGINT (SIGTERM: death by SIGTERM). The signal is sent once numpy is being loaded,
    which is before the CLI's boundary on any machine however fast or loaded; a run that finished
    before the signal landed proves nothing and is tried again."""
    code, word = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}[sig]
    argv = [{"CONFIG": replay_config, "RECORDING": small_recording}.get(a, a) for a in argv]
    for _ in range(5):
        proc = popen_cli(*argv)
        while proc.poll() is None and not _loading(proc.pid):
            time.sleep(0.001)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
        if proc.returncode == 0 and "Traceback" not in err:
            continue  # finished before the signal arrived
        assert_one_sentence(Done(proc, out, err), code, f"{argv[0]}: {word}")
        return
    pytest.fail("the command always finished before the signal; nothing was tested")
