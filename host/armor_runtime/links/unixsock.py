"""The controller interface over a Unix datagram socket: only named local users can command.

On loopback UDP any process of any user on the robot's computer can send a goal: a source
address says nothing about who sent it. A Unix socket does: ``[interface] listen =
"unix:/run/armor/interface.sock"`` puts the interface in the file system, where two checks
name who may command.

1. **The file's permissions.** The socket is created mode 0660 (the service's user and group)
   in ``/run/armor``, which the unit makes mode 0770 (``RuntimeDirectoryMode``): a user outside
   the ``armor`` group cannot even reach it (``EACCES`` at ``sendto``).
2. **The sender's credentials, per datagram.** ``SO_PASSCRED`` makes the kernel attach the
   sending process's pid, uid and gid to every datagram (``SCM_CREDENTIALS``); an unprivileged
   process cannot forge them. A datagram whose uid is not allowed is refused as ``sender``
   (counted, logged: :mod:`armor_runtime.links.refusals`), whatever the file's mode became.
   Allowed: ``[interface] allow_users`` (names or numeric uids); empty, the service's own user,
   root, and the members of the service's group (the same people the file's mode admits).

Trajectories go back to the controller's own socket (``controller = "unix:PATH"``), which the
controller binds and makes writable by the service's user. Everything else about a datagram
(the JSON, the HMAC of ``auth_key_file`` if set, the time checks) is as on UDP (``links/udp.py``).
"""

from __future__ import annotations

import contextlib
import grp
import os
import pwd
import socket
import stat
import struct

from armor_runtime.core.errors import InputError

PREFIX = "unix:"
SOCKET_MODE = 0o660
_CREDS = struct.Struct("3i")  # struct ucred: pid, uid, gid
_MAX_PATH = 107  # sun_path is 108 bytes with its NUL


def is_unix(text: str) -> bool:
    return isinstance(text, str) and text.startswith(PREFIX)


def unix_path(where: str, key: str, text: str) -> str:
    """The socket path of ``unix:PATH``; InputError naming ``where`` and ``key`` if it is not absolute."""
    path = text[len(PREFIX):]
    if not path.startswith("/") or len(path.encode()) > _MAX_PATH:
        raise InputError(f"{where}: '{key}' must be unix:/ABSOLUTE/PATH (at most {_MAX_PATH} bytes), got {text!r}")
    return path


def sender_name(uid: int | None) -> str:
    """How a sender appears in the allow list and in refusals: ``uid 1001``."""
    return f"uid {uid}" if uid is not None else "uid unknown"


def allowed_senders(users: tuple[str, ...]) -> tuple[str, ...]:
    """The :func:`sender_name` of every user that may command; InputError for an unknown name."""
    uids: set[int] = set()
    if users:
        for u in users:
            if u.isdigit():
                uids.add(int(u))
                continue
            try:
                uids.add(pwd.getpwnam(u).pw_uid)
            except KeyError:
                raise InputError(f"[interface] allow_users: no user {u!r} on this computer") from None
    else:  # the service's user, root, and who the socket file's group admits
        uids |= {os.getuid(), 0}
        gid = os.getgid()
        with contextlib.suppress(KeyError):
            members = grp.getgrgid(gid).gr_mem
            uids |= {pwd.getpwnam(m).pw_uid for m in members if _known(m)}
        uids |= {p.pw_uid for p in pwd.getpwall() if p.pw_gid == gid}
    return tuple(sender_name(u) for u in sorted(uids))


def _known(name: str) -> bool:
    try:
        pwd.getpwnam(name)
        return True
    except KeyError:
        return False


class CredentialSocket:
    """A bound, non-blocking Unix datagram socket whose :meth:`recvfrom` names the sender by the
    kernel's credentials: ``(data, ("uid N", pid))``. Same face as the UDP socket it replaces."""

    def __init__(self, path: str):
        self.path = path
        with contextlib.suppress(FileNotFoundError):
            if stat.S_ISSOCK(os.lstat(path).st_mode):  # left by a service that was killed
                os.unlink(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
            self.sock.bind(path)
            os.chmod(path, SOCKET_MODE)
        except OSError as e:
            self.sock.close()
            raise InputError(f"[interface] listen: cannot bind unix:{path} ({e.strerror})") from None
        self.sock.setblocking(False)

    def recvfrom(self, size: int):
        data, ancillary, _, _ = self.sock.recvmsg(size, socket.CMSG_SPACE(_CREDS.size))
        pid = uid = None
        for level, kind, payload in ancillary:
            if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS and len(payload) >= _CREDS.size:
                pid, uid, _ = _CREDS.unpack(payload[:_CREDS.size])
        return data, (sender_name(uid), pid)

    def sendto(self, data: bytes, path: str) -> int:
        return self.sock.sendto(data, path)

    def getsockname(self) -> str:
        return self.path

    def close(self) -> None:
        self.sock.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)
