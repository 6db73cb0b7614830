"""`armor run` as a real process for the interface tests: a silent pty board (every sensor stale),
status.json in the test's folder, the [interface] table given."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
import tty

from armor_runtime.core.stagetiming import read_status


@contextlib.contextmanager
def live_service(tmp_path, model_path, interface: str, *args: str):
    """Yields ``(proc, status_path)``; the process is killed and the pty closed afterwards."""
    master, slave = os.openpty()
    tty.setraw(slave)
    status = tmp_path / "status.json"
    cfg = tmp_path / "armor.toml"
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 2\n'
                   f'[ingest]\nports = ["{os.ttyname(slave)}"]\nwait_for_boards_s = 0.0\n'
                   f'[loop]\nstatus_path = "{status}"\n[interface]\n{interface}')
    proc = subprocess.Popen([sys.executable, "-m", "armor_runtime", "run", "--config", str(cfg), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    try:
        yield proc, status
    finally:
        stop(proc, master, slave)


def stop(proc, *fds: int) -> None:
    """Kill ``proc`` if it still runs (a failed test), then close the pty ends ``fds``."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    for fd in fds:
        os.close(fd)


def wait_interface(proc, status, predicate, timeout: float = 120.0) -> dict:
    """The ``interface`` part of status.json once ``predicate`` holds for it (events, not seconds:
    the timeout only bounds a hang); AssertionError if the service exits or it never does."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()
        iface = (read_status(status) or {}).get("interface") or {}
        if predicate(iface):
            return iface
        time.sleep(0.05)
    raise AssertionError(f"status.json never showed it: {read_status(status)}")
