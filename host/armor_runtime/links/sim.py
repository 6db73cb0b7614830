"""A simulated robot controller on the runtime's UDP interface, for demos and tests.

It speaks the same datagrams a real controller would (``links/udp.py``): it publishes its joint
state at ``rate_hz``, accepts goals to forward, and follows the newest trajectory by linear
interpolation between its points at the trajectory's ``dt``, starting from when it arrived.
A hold stops it where it is. It is kinematic (a perfect position servo), which is what the
closed-loop demo needs to exercise the runtime, not a dynamics model.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import threading
import time

import numpy as np

from armor_runtime.links.udp import MAX_DATAGRAM, sign, verify
from armor_runtime.robot.model import ARM_JOINTS


class SimRobot:
    def __init__(self, listen: tuple[str, int], runtime: tuple[str, int], q0=None, rate_hz: float = 100.0,
                 joint_names: tuple[str, ...] = ARM_JOINTS, key: bytes | None = None):
        # a unix: path (links/unixsock.py) or a UDP (host, port), as the service's [interface] is
        self.sock = socket.socket(socket.AF_UNIX if isinstance(listen, str) else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if isinstance(listen, str):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(listen)  # a socket left by an earlier run
        self.sock.bind(listen)
        self.runtime = runtime
        self.joint_names = tuple(joint_names)  # the robot's arm joints (RobotModel.joint_names)
        self.key = key  # authenticated mode: signs what it sends, takes only signed trajectories
        self._seq = 0
        self.q = np.zeros(len(self.joint_names)) if q0 is None else np.asarray(q0, float).copy()
        self.rate_hz = float(rate_hz)
        self.trajectories = 0
        self.holds = 0
        self.last: dict | None = None
        self._traj: tuple[float, np.ndarray, float] | None = None  # (start time, points (k, n_joints), dt)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send_goal(self, goal) -> None:
        q = None if goal is None else [float(v) for v in goal]
        msg = {"type": "goal", "q": q, "joint_names": list(self.joint_names)} if q else {"type": "goal", "q": None}
        self._send(msg)

    def _send(self, msg: dict) -> None:
        if self.key is not None:  # seq: the wall clock in ns, strictly increasing (links/udp.py)
            self._seq = max(self._seq + 1, time.time_ns())
            data = sign(self.key, json.dumps({**msg, "seq": self._seq}).encode())
        else:
            data = json.dumps(msg).encode()
        with contextlib.suppress(OSError):  # nobody listening yet
            self.sock.sendto(data, self.runtime)

    def step(self, now: float | None = None) -> None:
        """Receive trajectories, advance the pose to ``now``, publish the joint state."""
        now = time.monotonic() if now is None else now
        while True:
            try:
                data, _ = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            if self.key is not None:
                data = verify(self.key, data)
                if data is None:
                    continue
            try:
                msg = json.loads(data)
            except ValueError:
                continue
            if not isinstance(msg, dict) or msg.get("type") != "trajectory":
                continue
            self.last = msg
            pts = np.asarray(msg.get("positions") or [], float).reshape(-1, len(self.joint_names))
            if msg.get("hold") or len(pts) == 0:
                self.holds += 1
                self._traj = None
            else:
                self.trajectories += 1
                self._traj = (now, np.vstack([self.q, pts]), float(msg["dt"]))
        if self._traj is not None:
            start, pts, dt = self._traj
            s = (now - start) / dt
            i = int(min(np.floor(s), len(pts) - 1))
            w = min(s - i, 1.0) if i < len(pts) - 1 else 0.0
            self.q = pts[i] + w * (pts[min(i + 1, len(pts) - 1)] - pts[i])
        self._send({"type": "joint_state", "q": self.q.tolist(), "t": now})

    def start(self) -> SimRobot:
        def run():
            while not self._stop.is_set():
                self.step()
                self._stop.wait(1.0 / self.rate_hz)

        self._thread = threading.Thread(target=run, name="armor-sim-robot", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        path = self.address if isinstance(self.address, str) else None
        self.sock.close()
        if path:
            with contextlib.suppress(OSError):
                os.unlink(path)
