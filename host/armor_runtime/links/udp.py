"""The local interface to the robot controller: goals and joint states in, trajectories out.

**Transport: UDP datagrams of UTF-8 JSON, bound to localhost by default.** Why: the Python
standard library speaks it (the runtime stays numpy + pyserial + cobs + onnxruntime), every
robot stack and language can send a datagram, a datagram never blocks the 15 Hz loop, and
the newest message wins, which is what a stream of poses needs (a late trajectory is
superseded, not queued). ZeroMQ would add a native dependency for features (brokers,
reliable queues) a localhost pose stream does not use; msgpack would save bytes that do not
matter at 15 datagrams of about 4 kB per second. The schema is in docs/runtime.md. The same
datagrams also travel over a Unix socket (``listen = "unix:PATH"``, :mod:`armor_runtime.links.unixsock`),
where the kernel names each sender's user: the shipped service's mode, since on loopback UDP
any local user can send.

Messages to the runtime (``[interface] listen``):

- ``{"type": "joint_state", "q": [14 floats], "joint_names": [...]?, "t": float?}``: the arm
  joints, in ARM_JOINTS order or named by ``joint_names`` (any order, extra joints ignored);
  ``t`` is the sender's ``CLOCK_MONOTONIC`` seconds on this host (default: receive time).
- ``{"type": "goal", "q": [14 floats] | null, "joint_names": [...]?}``: the goal pose; null
  clears it (the runtime then holds).

Messages from the runtime (``[interface] controller``): ``{"type": "trajectory", ...}`` as in
:meth:`armor_runtime.core.command.Command.to_json`.

Every datagram either applies or is refused and counted under its reason
(:attr:`ControllerLink.refused`, ``last_error``; in ``status.json``, ``armor doctor`` and a
rate-limited log line: :mod:`armor_runtime.links.refusals`); nothing a sender puts in a datagram can raise
out of :meth:`ControllerLink.poll`, and a refused datagram changes nothing. Refusals (docs/runtime.md, "Threat model
and sender policy"):

- ``sender``: the datagram did not come from an allowed address (default: the controller's
  host from the configuration, loopback); each such address is logged once;
- ``auth`` / ``replay``: in authenticated mode, a missing or wrong HMAC, or a sequence number
  not above the last accepted one or outside the clock window;
- ``malformed``: not UTF-8 JSON, not an object, wrong types, too deep, numbers out of range;
- ``future``: a joint state stamped later than the host clock by more than
  ``future_tolerance_s`` (such a state would make the stale-joint-state hold never fire);
- ``old``: a joint state older than one already applied (the history keeps the newest).

**Authenticated mode** (``[interface] auth_key_file``): a datagram is ``b"AH1" | HMAC-SHA256(key,
body) (32 bytes) | body``, and the JSON body carries ``"seq"``: the sender's wall clock
(``time.time_ns()``), strictly increasing, accepted within ``AUTH_WINDOW_S`` of the runtime's wall
clock: a captured datagram is refused once a newer one was accepted, and at any time more than
5 s after it was sent (also across a restart of the runtime, which forgets the last seq). The
runtime signs its trajectories the same way (their ``seq`` is the command number).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import logging
import math
import socket
import stat
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armor_runtime.core.command import Command
from armor_runtime.core.errors import InputError
from armor_runtime.core.joints import JointHistory
from armor_runtime.core.settings import setting
from armor_runtime.links.refusals import Refusals
from armor_runtime.links.unixsock import CredentialSocket, allowed_senders, is_unix, unix_path
from armor_runtime.robot.model import ARM_JOINTS

log = logging.getLogger("armor.interface")

MAX_DATAGRAM = 65507
MAX_DEPTH = 8  # deeper JSON is refused before it is parsed (no message nests more than 2)
FUTURE_TOLERANCE_S = 0.05  # a joint state may be stamped this far after its receive time
AUTH_MAGIC = b"AH1"
AUTH_MAC_SIZE = 32
AUTH_WINDOW_S = 5.0  # an authenticated datagram's seq (sender's wall clock) must be this close to ours
MIN_KEY_BYTES = 16
MAX_LOGGED_SENDERS = 64  # refused senders logged once each, up to this many


class MessageError(ValueError):
    """A datagram that is not a valid interface message (kept as ``last_error``)."""


def _depth_ok(text: str, limit: int = MAX_DEPTH) -> bool:
    # json.loads recurses once per nesting level: 60 kB of "[" would raise RecursionError.
    depth = 0
    for ch in text:
        if ch in "[{":
            depth += 1
            if depth > limit:
                return False
        elif ch in "]}":
            depth -= 1
    return True


def _number(v) -> float | None:
    """A finite float from a JSON number, None for anything else (bools, huge ints, NaN)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        f = float(v)
    except OverflowError:  # an int of 10**400
        return None
    return f if math.isfinite(f) else None


def _joints(msg: dict, key: str = "q", joint_names: tuple[str, ...] = ARM_JOINTS) -> np.ndarray | None:
    q = msg.get(key)
    if q is None:
        return None
    names = msg.get("joint_names")
    if not isinstance(q, list):
        raise MessageError(f"'{key}' must be a list of numbers")
    vals = [_number(v) for v in q]
    if any(v is None for v in vals):
        raise MessageError(f"'{key}' must be a list of finite numbers")
    if names is None:
        if len(vals) != len(joint_names):
            raise MessageError(f"'{key}' has {len(vals)} values; {len(joint_names)} in ARM_JOINTS order, "
                               "or give joint_names")
        return np.array(vals, float)
    if not isinstance(names, list) or len(names) != len(vals) or not all(isinstance(n, str) for n in names):
        raise MessageError("'joint_names' must be a list of strings as long as the values")
    index = {n: i for i, n in enumerate(names)}
    missing = [j for j in joint_names if j not in index]
    if missing:
        raise MessageError(f"joint_names lacks {missing[0]}")
    return np.array([vals[index[j]] for j in joint_names], float)


def parse_message(data: bytes, joint_names: tuple[str, ...] = ARM_JOINTS) -> dict:
    """Decode one datagram to a message dict with numpy joint arrays; :class:`MessageError` if bad.

    ``joint_names``: the robot's arm joints (``RobotModel.joint_names``), the order joint
    arrays come out in."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise MessageError("not UTF-8") from None
    if not _depth_ok(text):
        raise MessageError(f"JSON nested deeper than {MAX_DEPTH} levels")
    try:
        msg = json.loads(text)
    except (ValueError, RecursionError) as e:
        raise MessageError(f"not JSON ({type(e).__name__})") from None
    if not isinstance(msg, dict):
        raise MessageError("a message must be a JSON object")
    kind = msg.get("type")
    out: dict = {"type": kind}
    if "seq" in msg:
        seq = msg["seq"]
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 1 << 63:
            raise MessageError("'seq' must be an integer 0..2**63-1")
        out["seq"] = seq
    if kind == "joint_state":
        q = _joints(msg, "q", joint_names)
        if q is None:
            raise MessageError("joint_state needs 'q'")
        t = msg.get("t")
        if t is not None:
            t = _number(t)
            if t is None:
                raise MessageError("'t' must be a finite number")
        out.update(q=q, t=t)
        return out
    if kind == "goal":
        if "q" not in msg:
            raise MessageError("goal needs 'q' (a list, or null to clear)")
        out["q"] = _joints(msg, "q", joint_names)
        return out
    raise MessageError(f"unknown message type {str(kind)[:40]!r}")


# -- authentication ---------------------------------------------------------------------------
def load_key(path: str | Path) -> bytes:
    """The shared HMAC key from ``path`` (hex text, or raw bytes); InputError if it is readable by
    anyone but its owner, or too short."""
    path = Path(path)
    try:
        st = path.stat()
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"[interface] auth_key_file {path}: cannot read ({e.strerror})") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise InputError(f"[interface] auth_key_file {path}: readable by others (mode {stat.S_IMODE(st.st_mode):03o}); "
                         f"make it readable by the service user only: chmod 600 {path}")
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) < MIN_KEY_BYTES:
        raise InputError(f"[interface] auth_key_file {path}: key of {len(key)} bytes, need at least {MIN_KEY_BYTES} "
                         f"(e.g. 'openssl rand -hex 32 > {path}')")
    return key


def sign(key: bytes, body: bytes) -> bytes:
    """An authenticated datagram: magic, HMAC-SHA256 of ``body``, ``body`` (for controllers too)."""
    return AUTH_MAGIC + hmac.new(key, body, hashlib.sha256).digest() + body


def verify(key: bytes, data: bytes) -> bytes | None:
    """The body of an authenticated datagram whose MAC is right, else None."""
    n = len(AUTH_MAGIC) + AUTH_MAC_SIZE
    if len(data) < n or not data.startswith(AUTH_MAGIC):
        return None
    mac, body = data[len(AUTH_MAGIC):n], data[n:]
    return body if hmac.compare_digest(mac, hmac.new(key, body, hashlib.sha256).digest()) else None


# -- addresses --------------------------------------------------------------------------------
def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``; False for anything else (0.0.0.0 included)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposure_warning(listen_host: str, authenticated: bool) -> str | None:
    """One sentence when the interface listens beyond loopback (start-up log, ``armor doctor``)."""
    if is_loopback(listen_host):
        return None
    return (f"[interface] listen {listen_host} is beyond loopback: hosts on that network can reach the robot's "
            f"command port ({'authenticated by HMAC' if authenticated else 'UNAUTHENTICATED'}; "
            f"docs/runtime.md, 'Threat model and sender policy')")


@dataclass(frozen=True)
class InterfaceConfig:
    listen: str = "127.0.0.1:47610"  # goals and joint states in (UDP JSON, docs/runtime.md)
    controller: str = "127.0.0.1:47611"  # trajectories out
    allow_from: tuple[str, ...] = ()  # sender addresses accepted; empty: the controller's host only
    # unix: listen only: users (names or uids) who may command; empty: the service's user, root, its group
    allow_users: tuple[str, ...] = ()
    auth_key_file: str = ""  # HMAC key (mode 0600) for authenticated datagrams; empty: plain JSON
    allow_unauthenticated: bool = False  # listen beyond loopback without a key (a trusted link only)
    # a joint state stamped later than this past the host clock is refused
    future_tolerance_s: float = setting(FUTURE_TOLERANCE_S, ge=0, le=1)



def endpoint(where: str, key: str, text: str) -> tuple[str, int]:
    """``HOST:PORT`` to ``(host, port)``; a bad one is an InputError naming ``where`` and ``key``."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"{where}: '{key}' must be HOST:PORT with a port 1..65535, got {text!r}")
    return host, int(port)


def address(where: str, key: str, text: str) -> tuple[str, int] | str:
    """An ``[interface]`` address: ``HOST:PORT`` -> ``(host, port)`` (UDP), ``unix:PATH`` -> ``PATH``
    (a Unix datagram socket, :mod:`armor_runtime.links.unixsock`)."""
    return unix_path(where, key, text) if is_unix(text) else endpoint(where, key, text)


def parse_endpoint(text: str) -> tuple[str, int] | str:
    """``"127.0.0.1:47610" -> ("127.0.0.1", 47610)``, ``"unix:/run/armor/interface.sock" -> "/run/..."``."""
    return address("endpoint", "address", text)


def address_name(addr) -> str:
    """An address as the configuration writes it."""
    return f"unix:{addr}" if isinstance(addr, str) else f"{addr[0]}:{addr[1]}"


def _resolve(host: str) -> str:
    try:
        return socket.gethostbyname(host)
    except OSError as e:
        raise InputError(f"[interface]: cannot resolve {host!r} ({e})") from None


class ControllerLink:
    """The runtime's end: a non-blocking UDP socket; :meth:`poll` drains it, :meth:`send` sends.

    ``allow``: sender IP addresses accepted (default: the controller's host only). ``key``: the
    HMAC key of authenticated mode (None: plain JSON). ``clock``: the host clock joint-state
    times are judged against (``time.monotonic``)."""

    def __init__(self, listen: tuple[str, int] | str, controller: tuple[str, int] | str,
                 history: JointHistory | None = None, allow: tuple[str, ...] | None = None, key: bytes | None = None,
                 future_tolerance_s: float = FUTURE_TOLERANCE_S, clock=time.monotonic, wall_ns=time.time_ns,
                 joint_names: tuple[str, ...] = ARM_JOINTS):
        self.unix = isinstance(listen, str)  # a Unix socket path: senders named by their uid
        if self.unix:
            self.sock = CredentialSocket(listen)
            self.allow = frozenset(allow or allowed_senders(()))
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setblocking(False)
            try:
                self.sock.bind(listen)
            except OSError as e:
                self.sock.close()
                raise InputError(f"[interface] listen: cannot bind {listen[0]}:{listen[1]} ({e.strerror})") from None
            self.allow = frozenset(_resolve(h) for h in (allow if allow else (controller[0],)))
        self.controller = controller
        self.key = key
        self.future_tolerance_s = future_tolerance_s
        self.clock = clock
        self.wall_ns = wall_ns
        self.joint_names = tuple(joint_names)  # the robot's arm joints (RobotModel.joint_names)
        self.history = history or JointHistory()
        self.goal: np.ndarray | None = None
        self.joint_state_time = -np.inf
        self.received = 0
        self.refusals = Refusals(clock)  # counted by reason, in status.json, logged at a limited rate
        self.refused = self.refusals.counts
        self.last_error = ""
        self.sent = 0
        self.auth_seq = -1  # last accepted authenticated seq
        self._logged: set[str] = set()
        warn = None if self.unix else exposure_warning(listen[0], key is not None)
        if warn:
            log.warning("%s", warn)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    @property
    def bad(self) -> int:
        """Refused datagrams, all reasons."""
        return self.refusals.total

    def status(self) -> dict:
        """The interface's part of ``status.json`` (``armor doctor`` shows it)."""
        return {"mode": "hmac" if self.key is not None else "plain", "listen": address_name(self.address),
                "received": self.received, "sent": self.sent, "refused": self.refusals.to_json()}

    def _refuse(self, reason: str, why: str) -> None:
        self.refusals.add(reason, why)
        self.last_error = f"{reason}: {why}"

    def poll(self, now: float | None = None) -> int:
        """Apply every datagram waiting; returns how many were applied. Never raises on content."""
        ok = 0
        while True:
            try:
                data, sender = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                self.refusals.report()  # what was refused since the last log line, once it is due
                return ok
            except OSError as e:  # e.g. ICMP port unreachable reported on a later receive
                self.last_error = f"socket: {e}"
                continue
            t_rx = self.clock() if now is None else now
            try:
                ok += self._datagram(data, sender, t_rx)
            except Exception as e:  # noqa: BLE001 - the promise: no datagram stops the loop
                self._refuse("malformed", f"{type(e).__name__} while reading a datagram")

    def _datagram(self, data: bytes, sender, t_rx: float) -> int:
        host = sender[0] if isinstance(sender, tuple) else str(sender)
        if host not in self.allow:
            self._refuse("sender", f"datagram from {host}:{sender[1]}, which is not an allowed controller address")
            if host not in self._logged and len(self._logged) < MAX_LOGGED_SENDERS:
                self._logged.add(host)
                log.warning("refusing datagrams from %s (allowed: %s); counted, logged once per address",
                            host, ", ".join(sorted(self.allow)))
            return 0
        if self.key is not None:
            body = verify(self.key, data)
            if body is None:
                self._refuse("auth", f"datagram from {host} without a valid HMAC")
                return 0
            data = body
        try:
            msg = parse_message(data, self.joint_names)
        except MessageError as e:
            self._refuse("malformed", str(e))
            return 0
        if self.key is not None:
            seq = msg.get("seq")
            if seq is None:
                self._refuse("replay", "authenticated message without 'seq'")
                return 0
            skew = abs(seq - self.wall_ns()) * 1e-9
            if seq <= self.auth_seq or skew > AUTH_WINDOW_S:
                self._refuse("replay", f"seq {seq} not above {self.auth_seq} or {skew:.1f} s off the wall clock")
                return 0
            self.auth_seq = seq
        return self.apply(msg, t_rx)

    def apply(self, msg: dict, t_rx: float) -> int:
        """Apply one parsed message received at host time ``t_rx``; 1 if applied, 0 if refused."""
        if msg["type"] == "goal":
            self.goal = msg["q"]
            self.received += 1
            return 1
        t = t_rx if msg.get("t") is None else msg["t"]
        if t > t_rx + self.future_tolerance_s:
            self._refuse("future", f"joint state stamped {t - t_rx:.3g} s after the host clock")
            return 0
        t = min(t, t_rx)  # within the tolerance: never younger than its arrival
        if t < self.history.latest_time:
            self._refuse("old", f"joint state {self.history.latest_time - t:.3g} s older than the last one")
            return 0
        self.history.add(t, msg["q"])
        self.joint_state_time = max(self.joint_state_time, t)
        self.received += 1
        return 1

    def send(self, cmd: Command) -> None:
        data = json.dumps(cmd.to_json(self.joint_names), separators=(",", ":")).encode()
        if self.key is not None:
            data = sign(self.key, data)
        try:
            self.sock.sendto(data, self.controller)
            self.sent += 1
        except OSError as e:  # nobody listening yet is not a runtime fault; the next tick retries
            self.last_error = f"send to {address_name(self.controller)}: {e}"

    def close(self) -> None:
        self.sock.close()


def link_settings(iface) -> dict:
    """Everything ``[interface]`` asks of a live start short of binding the socket: both endpoints,
    the key file read and judged (mode, length), the allowed senders resolved. The live start
    (:func:`link_from_config`) and ``armor run --check`` both call this, so a file the start would
    refuse is never passed by the check."""
    key = load_key(iface.auth_key_file) if iface.auth_key_file else None
    listen, controller = parse_endpoint(iface.listen), parse_endpoint(iface.controller)
    if isinstance(listen, str):  # who may command: users, by the kernel's credentials of each datagram
        allow = allowed_senders(tuple(iface.allow_users))
    else:
        allow = tuple(_resolve(h) for h in (iface.allow_from or (controller[0],)))
    return {"listen": listen, "controller": controller, "allow": allow, "key": key,
            "future_tolerance_s": iface.future_tolerance_s}


def link_from_config(iface, history: JointHistory | None = None,
                     joint_names: tuple[str, ...] = ARM_JOINTS) -> ControllerLink:
    """The link as ``[interface]`` configures it (:class:`InterfaceConfig`)."""
    return ControllerLink(history=history, joint_names=joint_names, **link_settings(iface))

