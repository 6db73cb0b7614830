"""The UDP JSON controller interface and the simulated robot, over real localhost sockets."""

import json
import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armor_runtime.core.command import Command
from armor_runtime.links.sim import SimRobot
from armor_runtime.links.udp import ControllerLink, MessageError, parse_message
from armor_runtime.robot.model import ARM_JOINTS

LOCAL = ("127.0.0.1", 0)


def _wait(cond, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return False


@pytest.fixture
def pair():
    link = ControllerLink(LOCAL, ("127.0.0.1", 9))
    sim = SimRobot(LOCAL, link.address, q0=np.full(14, 0.1))
    link.controller = sim.address
    yield link, sim
    link.close()
    sim.sock.close()


def test_joint_state_and_goal_arrive_and_a_trajectory_is_followed(pair):
    link, sim = pair
    sim.step(now=5.0)
    goal = np.linspace(-0.2, 0.2, 14)
    sim.send_goal(goal)
    assert _wait(lambda: link.poll() or link.goal is not None)
    assert _wait(lambda: link.poll() >= 0 and link.history.latest is not None)
    np.testing.assert_allclose(link.goal, goal)
    np.testing.assert_allclose(link.history.latest, 0.1)
    assert link.joint_state_time == 5.0 and link.bad == 0

    pts = np.tile(np.linspace(0.1, 0.5, 3)[:, None], (1, 14))
    link.send(Command(1, 4.9, 0.1, pts, np.zeros_like(pts), False, "", 0))
    assert _wait(lambda: (sim.step(now=10.0), sim.trajectories)[1] == 1)
    sim.step(now=10.15)  # 1.5 steps after it arrived: halfway between points 1 and 2
    np.testing.assert_allclose(sim.q, 0.5 * (pts[0] + pts[1]))
    sim.step(now=20.0)
    np.testing.assert_allclose(sim.q, pts[-1])
    link.send(Command(2, 5.0, 0.1, pts[:1], np.zeros((1, 14)), True, "no goal"))
    assert _wait(lambda: (sim.step(now=21.0), sim.holds)[1] == 1)
    assert sim.last["hold"] and sim.last["reason"] == "no goal" and sim.last["t_plan"] == 5.0
    np.testing.assert_allclose(sim.q, pts[-1])  # a hold stops where it is


def test_joints_by_name_in_any_order(pair):
    link, _ = pair
    names = list(reversed(ARM_JOINTS)) + ["waist_yaw_joint"]
    vals = list(range(14, 0, -1)) + [99]  # joint i of ARM_JOINTS gets value i + 1
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.sendto(json.dumps({"type": "joint_state", "q": vals, "joint_names": names}).encode(), link.address)
    tx.close()
    assert _wait(lambda: link.poll() == 1 or link.history.latest is not None)
    np.testing.assert_allclose(link.history.latest, np.arange(1, 15))


def test_bad_datagrams_are_counted_and_change_nothing(pair):
    link, _ = pair
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    link.goal = np.zeros(14)
    for d in (b"\xff\xfe", b"[1,2]", b'{"type":"goal"}', b'{"type":"goal","q":[1,2]}',
              b'{"type":"joint_state","q":[NaN,0,0,0,0,0,0,0,0,0,0,0,0,0]}', b'{"type":"dance"}'):
        tx.sendto(d, link.address)
    tx.close()
    assert _wait(lambda: (link.poll(), link.bad)[1] == 6)
    assert np.all(link.goal == 0) and link.history.latest is None
    assert "unknown message type" in link.last_error


def test_a_null_goal_clears_it():
    msg = parse_message(b'{"type": "goal", "q": null}')
    assert msg == {"type": "goal", "q": None}


@settings(max_examples=200, deadline=None)
@given(data=st.one_of(st.binary(max_size=200),
                      st.recursive(st.none() | st.booleans() | st.floats() | st.text(max_size=8) | st.integers(),
                                   lambda c: st.lists(c, max_size=16) | st.dictionaries(
                                       st.sampled_from(["type", "q", "t", "joint_names", "x"]), c, max_size=5),
                                   max_leaves=30).map(lambda v: json.dumps(v).encode())))
def test_any_datagram_parses_or_is_a_message_error(data):
    try:
        msg = parse_message(data)
    except MessageError:
        return
    assert msg["type"] in ("goal", "joint_state")
    assert msg["q"] is None or (msg["q"].shape == (14,) and np.isfinite(msg["q"]).all())


def test_a_busy_listen_port_is_one_clear_error(pair):
    link, _ = pair
    from armor_runtime.core.errors import InputError

    with pytest.raises(InputError, match=r"\[interface\] listen: cannot bind 127.0.0.1:\d+"):
        ControllerLink(link.address, ("127.0.0.1", 9))


# -- issue #16: hostile datagrams, timestamps, senders, authentication --------------------------
HOSTILE = [
    b"[" * 60_000,  # RecursionError in json.loads
    json.dumps({"type": "joint_state", "q": list(range(14)), "joint_names": [[1]] * 14}).encode(),  # TypeError
    ('{"type":"joint_state","q":[' + ",".join(["1" + "0" * 400] + ["0"] * 13) + "]}").encode(),  # OverflowError
    ('{"type":"joint_state","q":[' + ",".join(["0"] * 14) + '],"t":1' + "0" * 400 + "}").encode(),  # huge t
    b'{"type":"goal","q":[' + b"1e999," * 13 + b"1]}",  # inf
    b'{"type":"joint_state","q":"abcdefghijklmn"}', b'{"type":[],"q":{}}',
    b'{"type":"goal","q":[true' + b",1" * 13 + b"]}",
]


def test_hostile_datagrams_are_counted_and_never_escape_poll():
    link = ControllerLink(LOCAL, ("127.0.0.1", 9))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for d in HOSTILE:
            tx.sendto(d, link.address)
        assert _wait(lambda: (link.poll(), link.bad)[1] == len(HOSTILE))
        assert link.refused["malformed"] == len(HOSTILE) and link.received == 0
        assert link.goal is None and link.history.latest is None
    finally:
        tx.close()
        link.close()


_json = st.recursive(st.none() | st.booleans() | st.floats() | st.text(max_size=8)
                     | st.integers(min_value=-(10**500), max_value=10**500),
                     lambda c: st.lists(c, max_size=16) | st.dictionaries(
                         st.sampled_from(["type", "q", "t", "joint_names", "seq", "x"]), c, max_size=5),
                     max_leaves=40)
_messages = st.fixed_dictionaries({"type": st.sampled_from(["joint_state", "goal", "x"])},
                                  optional={"q": _json, "t": _json, "joint_names": _json, "seq": _json})


@pytest.fixture(scope="module")
def lone_link():
    link = ControllerLink(LOCAL, ("127.0.0.1", 9))
    yield link
    link.close()


@settings(max_examples=300, deadline=None)
@given(data=st.one_of(st.binary(max_size=300), _json.map(lambda v: json.dumps(v).encode()),
                      _messages.map(lambda v: json.dumps(v).encode()),
                      st.integers(1, 5000).map(lambda n: b"[" * n + b"]" * n),
                      st.integers(1, 5000).map(lambda n: b'{"a":' * n + b"1" + b"}" * n)))
def test_every_datagram_applies_or_is_counted_with_its_reason(lone_link, data):
    link = lone_link
    before = (link.received, link.bad, sum(link.refused.values()))
    n = link._datagram(data, ("127.0.0.1", 5), t_rx=1e6)
    assert n in (0, 1)
    assert link.received - before[0] == n and link.bad - before[1] == 1 - n
    assert sum(link.refused.values()) - before[2] == 1 - n
    if link.goal is not None:
        assert link.goal.shape == (14,) and np.isfinite(link.goal).all()
    assert link.history.latest_time <= 1e6


def _send(link, msg, src=("127.0.0.1", 0)):
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(src)
    tx.sendto(msg if isinstance(msg, bytes) else json.dumps(msg).encode(), link.address)
    tx.close()


def _state(t=None, v=0.0):
    return {"type": "joint_state", "q": [v] * 14, **({} if t is None else {"t": t})}


@pytest.mark.parametrize("ahead", [1.0, 60.0, 2900.0, 3600.0, 1e300])
def test_a_joint_state_from_the_future_is_refused_and_cannot_defeat_the_stale_hold(ahead):
    clock = [100.0]
    link = ControllerLink(LOCAL, ("127.0.0.1", 9), clock=lambda: clock[0])
    try:
        _send(link, _state(100.0 + ahead, 0.7))
        assert _wait(lambda: (link.poll(), link.bad)[1] == 1)
        assert link.refused["future"] == 1 and link.history.latest is None
        _send(link, _state(100.0, 0.1))  # the real controller's state is applied
        assert _wait(lambda: link.poll() == 1 or link.history.latest is not None)
        np.testing.assert_allclose(link.history.latest, 0.1)
        clock[0] = 100.3  # nothing new for 0.3 s: the state is older than joint_state_timeout_s (0.2)
        assert clock[0] - link.history.latest_time == pytest.approx(0.3)
        # Within the tolerance a slightly early stamp is taken at its receive time, never later.
        _send(link, _state(100.3 + 0.04, 0.2))
        assert _wait(lambda: link.poll() == 1 or link.history.latest_time == 100.3)
        assert link.history.latest_time == 100.3
    finally:
        link.close()


def test_an_old_joint_state_is_counted_not_applied():
    link = ControllerLink(LOCAL, ("127.0.0.1", 9), clock=lambda: 50.0)
    try:
        _send(link, _state(49.0, 0.1))
        assert _wait(lambda: link.poll() == 1 or link.received == 1)
        _send(link, _state(48.0, 0.9))
        assert _wait(lambda: (link.poll(), link.bad)[1] == 1)
        assert link.refused["old"] == 1 and link.received == 1
        np.testing.assert_allclose(link.history.latest, 0.1)
    finally:
        link.close()


def test_only_the_controller_address_is_accepted_and_others_are_logged_once(caplog):
    link = ControllerLink(LOCAL, ("127.0.0.1", 9))
    try:
        with caplog.at_level("WARNING", logger="armor.interface"):
            for src in ("127.0.0.2", "127.0.0.53", "127.0.0.2"):
                _send(link, {"type": "goal", "q": [0.5] * 14}, (src, 0))
            assert _wait(lambda: (link.poll(), link.bad)[1] == 3)
        assert link.refused["sender"] == 3 and link.goal is None
        logged = [r.getMessage() for r in caplog.records if "refusing datagrams" in r.getMessage()]
        assert len(logged) == 2 and "127.0.0.2" in logged[0] and "127.0.0.53" in logged[1]
        _send(link, {"type": "goal", "q": [0.5] * 14})
        assert _wait(lambda: link.poll() == 1 or link.goal is not None)
    finally:
        link.close()


def test_listening_beyond_loopback_warns_at_start(caplog):
    with caplog.at_level("WARNING", logger="armor.interface"):
        link = ControllerLink(("0.0.0.0", 0), ("127.0.0.1", 9))
        link.close()
    assert any("beyond loopback" in r.getMessage() and "UNAUTHENTICATED" in r.getMessage() for r in caplog.records)


def test_authenticated_mode_needs_a_private_key_file_a_valid_mac_and_a_fresh_seq(tmp_path):
    import os

    from armor_runtime.core.errors import InputError
    from armor_runtime.links.udp import load_key, sign, verify

    keyfile = tmp_path / "controller.key"
    keyfile.write_text(os.urandom(32).hex() + "\n")
    keyfile.chmod(0o644)
    with pytest.raises(InputError, match="readable by others .*chmod 600"):
        load_key(keyfile)
    keyfile.chmod(0o600)
    key = load_key(keyfile)
    wall = [1_700_000_000 * 10**9]
    link = ControllerLink(LOCAL, ("127.0.0.1", 9), key=key, wall_ns=lambda: wall[0])
    try:
        def goal(v, seq, k=key):
            return sign(k, json.dumps({"type": "goal", "q": [v] * 14, "seq": seq}).encode())

        ok = goal(0.3, wall[0])
        _send(link, ok)
        assert _wait(lambda: link.poll() == 1 or link.goal is not None)
        np.testing.assert_allclose(link.goal, 0.3)
        for d in (ok,  # replayed
                  goal(0.4, wall[0] + 1, k=b"x" * 32),  # wrong key
                  json.dumps({"type": "goal", "q": [0.4] * 14}).encode(),  # unsigned
                  goal(0.4, wall[0] - 10**9),  # behind the last seq
                  goal(0.4, wall[0] + 60 * 10**9)):  # a minute off the clock
            _send(link, d)
        assert _wait(lambda: (link.poll(), link.bad)[1] == 5)
        assert link.refused["auth"] == 2 and link.refused["replay"] == 3
        np.testing.assert_allclose(link.goal, 0.3)
        # The runtime's trajectories are signed with the same key.
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(LOCAL)
        link.controller = rx.getsockname()
        pts = np.zeros((2, 14))
        link.send(Command(7, 1.0, 0.1, pts, pts, False, "", 0))
        rx.settimeout(2.0)
        body = verify(key, rx.recv(65536))
        rx.close()
        assert body is not None and json.loads(body)["seq"] == 7
    finally:
        link.close()


def test_a_listen_address_beyond_loopback_needs_a_key_or_an_explicit_opt_in(tmp_path):
    from armor_runtime.core.errors import InputError
    from armor_runtime.service.config import config_from_dict

    with pytest.raises(InputError, match=r"listen = '0.0.0.0:47610' is beyond loopback and no auth_key_file"):
        config_from_dict({"interface": {"listen": "0.0.0.0:47610"}}, "a.toml")
    cfg = config_from_dict({"interface": {"listen": "0.0.0.0:47610", "allow_unauthenticated": True}}, "a.toml")
    assert cfg.interface.allow_unauthenticated
    assert config_from_dict({"interface": {"listen": "10.0.0.5:47610", "auth_key_file": "k"}}).interface.auth_key_file
    assert config_from_dict({}).interface.listen == "127.0.0.1:47610"


def test_armor_doctor_warns_about_a_command_port_beyond_loopback(tmp_path, capsys):
    from armor_runtime.cli import main

    conf = tmp_path / "armor.toml"
    conf.write_text('[interface]\nlisten = "0.0.0.0:47610"\nallow_unauthenticated = true\n')
    main(["doctor", "--once", "--wait", "0.1", "--ports", str(tmp_path / "none"), "--config", str(conf)])
    err = capsys.readouterr().err
    assert "warning: [interface] listen 0.0.0.0 is beyond loopback" in err and "UNAUTHENTICATED" in err
    conf.write_text('[interface]\nlisten = "127.0.0.1:47610"\n')
    main(["doctor", "--once", "--wait", "0.1", "--ports", str(tmp_path / "none"), "--config", str(conf)])
    assert "beyond loopback" not in capsys.readouterr().err


def test_armor_run_survives_every_hostile_datagram_and_still_stops_with_a_final_hold(tmp_path, model_path):
    """As landed, one of these made `armor run` exit 1 within 3 s, with no final hold."""
    import os
    import signal
    import subprocess
    import sys
    import tty

    controller = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    controller.bind(("127.0.0.1", 0))
    controller.settimeout(30)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    listen = probe.getsockname()[1]
    probe.close()
    master, slave = os.openpty()
    tty.setraw(slave)
    cfg = tmp_path / "armor.toml"
    ctl = controller.getsockname()[1]
    cfg.write_text(f'[planner]\nmodel = "{model_path}"\ncandidates = 2\n'
                   f'[ingest]\nports = ["{os.ttyname(slave)}"]\nwait_for_boards_s = 0.0\n[loop]\nstatus_path = ""\n'
                   f'[interface]\nlisten = "127.0.0.1:{listen}"\ncontroller = "127.0.0.1:{ctl}"\n')
    proc = subprocess.Popen([sys.executable, "-m", "armor_runtime", "run", "--config", str(cfg)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        controller.recv(65536)  # the loop is ticking
        for d in HOSTILE + [json.dumps(_state(time.monotonic() + 3600, 0.3)).encode()]:
            tx.sendto(d, ("127.0.0.1", listen))
        tx.sendto(json.dumps(_state(None, 0.2)).encode(), ("127.0.0.1", listen))
        time.sleep(3.0)
        assert proc.poll() is None, proc.stderr.read()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        controller.settimeout(0.5)
        last = None
        try:
            while True:
                last = json.loads(controller.recv(65536))
        except TimeoutError:
            pass
        assert last["hold"] and last["reason"].startswith("runtime stopping")
        np.testing.assert_allclose(last["positions"], [[0.2] * 14])  # the real state, not the spoofed one
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        tx.close()
        controller.close()
        os.close(master)
        os.close(slave)


def test_armor_run_refuses_an_unauthenticated_listen_beyond_loopback(tmp_path, capsys):
    from armor_runtime.cli import main

    conf = tmp_path / "armor.toml"
    conf.write_text('[interface]\nlisten = "0.0.0.0:47610"\n')
    assert main(["run", "--config", str(conf), "--check"]) == 2
    err = capsys.readouterr().err
    assert "beyond loopback and no auth_key_file" in err and len(err.strip().splitlines()) == 1


def test_refusals_are_counted_by_reason_and_logged_at_a_limited_rate(caplog):
    """Refusals were counted but invisible: logged only for the first datagram of each sender.
    Now the first refusal is logged at once and the rest summed up in a line per interval of the
    link's clock (a fake one here, so the test counts lines per interval, not per second)."""
    from armor_runtime.core.stagetiming import render_status
    from armor_runtime.links.refusals import LOG_EVERY_S

    clock = [100.0]
    link = ControllerLink(LOCAL, ("127.0.0.1", 9), clock=lambda: clock[0])
    try:
        with caplog.at_level("WARNING", logger="armor.interface"):
            for _ in range(20):
                _send(link, b"{not json")
            for _ in range(5):
                _send(link, _state(1e6, 0.1))  # stamped far after the (fake) host clock
            assert _wait(lambda: (link.poll(), link.bad)[1] == 25)
            lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("refused")]
            assert len(lines) == 1 and lines[0].startswith("refused 1 datagrams (malformed 1;")
            clock[0] += LOG_EVERY_S
            link.poll()  # nothing new arrives: the summary of the interval is still written
        lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("refused")]
        assert len(lines) == 2 and lines[1].startswith("refused 24 datagrams (malformed 19, future 5;"), lines
        st = link.status()
        assert st["mode"] == "plain" and st["received"] == 0
        assert st["refused"]["malformed"] == 20 and st["refused"]["future"] == 5 and st["refused"]["total"] == 25
        shown = render_status({"interface": st})
        assert "refused 25 (malformed 20, future 5; last future: joint state stamped" in shown
    finally:
        link.close()


def test_the_service_reports_refusals_and_its_simulated_robot_signs(tmp_path, model_path):
    """`--sim-robot` with an auth_key_file held silently forever (the simulated controller did not
    sign), and a controller with the wrong key saw only holds: status.json and the log now count
    its refusals by reason."""
    import os
    import signal

    from live_service import live_service, wait_interface

    from armor_runtime.core.stagetiming import read_status
    from armor_runtime.links.udp import sign

    keyfile = tmp_path / "armor.key"
    keyfile.write_text(os.urandom(32).hex())
    keyfile.chmod(0o600)
    ports = []
    for _ in range(2):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(LOCAL)
            ports.append(s.getsockname()[1])
    iface = (f'listen = "127.0.0.1:{ports[0]}"\ncontroller = "127.0.0.1:{ports[1]}"\n'
             f'auth_key_file = "{keyfile}"\n')
    with live_service(tmp_path, model_path, iface, "--sim-robot") as (proc, status):
        wait_interface(proc, status, lambda i: i.get("received", 0) > 0)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for i in range(4):  # a controller with the wrong key
                tx.sendto(sign(b"w" * 32, json.dumps({**_state(None, 0.1), "seq": time.time_ns() + i}).encode()),
                          ("127.0.0.1", ports[0]))
        wait_interface(proc, status, lambda i: i.get("refused", {}).get("auth") == 4, timeout=60)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    final = read_status(status)["interface"]
    assert final["mode"] == "hmac" and final["received"] > 0 and final["refused"]["auth"] == 4
    assert final["refused"]["total"] == 4  # the simulated robot's own datagrams were all accepted
    assert "refused 1 datagrams (auth 1;" in err and "same auth_key_file" in err
