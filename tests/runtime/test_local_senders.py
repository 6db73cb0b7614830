"""What each interface mode defends against among local processes (docs/runtime.md, "Threat
model"): plain UDP on loopback admits any local user; a Unix socket (``unix:PATH``) admits only
the users its file mode and ``allow_users`` name, checked per datagram by the kernel's
credentials. The other users are real ones (``nobody``, through setpriv)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from armor_runtime.core.errors import InputError
from armor_runtime.links.udp import ControllerLink, link_settings
from armor_runtime.service.config import config_from_dict

NOBODY = 65534
GOAL = {"type": "goal", "q": [0.25] * 14}


def _as_nobody(address) -> str:
    """Send GOAL as user nobody from another process; what happened, as that process saw it."""
    code = ("import json, socket, sys\n"
            f"addr = {address!r}\n"
            "fam = socket.AF_UNIX if isinstance(addr, str) else socket.AF_INET\n"
            "s = socket.socket(fam, socket.SOCK_DGRAM)\n"
            "try:\n"
            f"    s.sendto({json.dumps(GOAL)!r}.encode(), addr)\n"
            "    print('sent')\n"
            "except OSError as e:\n"
            "    print(type(e).__name__)\n")
    res = subprocess.run(["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", sys.executable,
                          "-c", code], capture_output=True, text=True, timeout=60, cwd="/")
    if res.returncode != 0 and "setpriv" in res.stderr:
        pytest.skip(f"cannot switch to an unprivileged user here: {res.stderr.strip()}")
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def _poll_for(link, what, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.poll()
        if what():
            return True
        time.sleep(0.01)
    return False


def _need_root():
    if os.geteuid() != 0:
        pytest.skip("switching users needs root")


def test_plain_udp_on_loopback_admits_any_local_user():
    """The documented limit of plain mode: it keeps other machines out (sender address), not
    other users of this computer. This test holds the docs to that sentence."""
    _need_root()
    link = ControllerLink(("127.0.0.1", 0), ("127.0.0.1", 9))
    try:
        assert _as_nobody(link.address) == "sent"
        assert _poll_for(link, lambda: link.goal is not None)
        np.testing.assert_allclose(link.goal, 0.25)  # obeyed, from user nobody
    finally:
        link.close()


def test_a_unix_socket_keeps_other_users_out_by_its_mode_and_their_credentials(public_dir):
    _need_root()
    path = str(public_dir / "interface.sock")
    link = ControllerLink(path, str(public_dir / "controller.sock"))
    try:
        assert os.stat(path).st_mode & 0o777 == 0o660
        assert _as_nobody(path) == "PermissionError"  # the file's mode: nobody cannot even send
        os.chmod(path, 0o666)  # a mistake in the file's mode: the credentials still refuse
        assert _as_nobody(path) == "sent"
        assert _poll_for(link, lambda: link.refused["sender"] == 1)
        assert link.goal is None and f"uid {NOBODY}" in link.last_error
        # the service's own user (root here) is admitted
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
            s.sendto(json.dumps(GOAL).encode(), path)
        assert _poll_for(link, lambda: link.goal is not None)
        assert link.status()["listen"] == f"unix:{path}" and link.refused["sender"] == 1
    finally:
        link.close()
    assert not os.path.exists(path)  # the service removes its socket when it stops


def test_allow_users_names_who_may_command(public_dir):
    _need_root()
    cfg = config_from_dict({"interface": {"listen": f"unix:{public_dir}/i.sock",
                                          "controller": f"unix:{public_dir}/c.sock", "allow_users": ["nobody"]}})
    settings = link_settings(cfg.interface)
    assert settings["allow"] == (f"uid {NOBODY}",)
    link = ControllerLink(**settings)
    try:
        os.chmod(settings["listen"], 0o666)  # stands in for nobody being in the service's group
        assert _as_nobody(settings["listen"]) == "sent"
        assert _poll_for(link, lambda: link.goal is not None) and link.bad == 0
    finally:
        link.close()


@pytest.mark.parametrize("doc,words", [
    ({"listen": "unix:/run/armor/i.sock"}, "'listen' and 'controller' must both be unix:PATH or both HOST:PORT"),
    ({"listen": "unix:run/i.sock", "controller": "unix:/run/c.sock"}, "'listen' must be unix:/ABSOLUTE/PATH"),
    ({"allow_users": ["armor"]}, "'allow_users' needs a unix: listen"),
    ({"listen": "unix:/run/i.sock", "controller": "unix:/run/c.sock", "allow_from": ["10.0.0.2"]},
     "'allow_from' names network addresses"),
])
def test_interface_modes_are_validated(doc, words):
    with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
        config_from_dict({"interface": doc})


def test_an_unknown_user_is_one_sentence():
    cfg = config_from_dict({"interface": {"listen": "unix:/tmp/i.sock", "controller": "unix:/tmp/c.sock",
                                          "allow_users": ["no-such-user-armor"]}})
    with pytest.raises(InputError, match="allow_users: no user 'no-such-user-armor'"):
        link_settings(cfg.interface)


def test_the_service_runs_on_a_unix_socket_with_its_simulated_robot(tmp_path, model_path):
    """The shipped configuration's mode, end to end: `armor run --sim-robot` over unix: sockets."""
    import signal

    from live_service import live_service, wait_interface

    from armor_runtime.core.stagetiming import read_status

    sock = tmp_path / "interface.sock"
    iface = f'listen = "unix:{sock}"\ncontroller = "unix:{tmp_path / "controller.sock"}"\n'
    with live_service(tmp_path, model_path, iface, "--sim-robot") as (proc, status):
        wait_interface(proc, status, lambda i: i.get("received", 0) > 0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    final = read_status(status)["interface"]
    assert final["listen"] == f"unix:{sock}" and final["received"] > 0 and final["refused"]["total"] == 0
    assert not sock.exists()
