"""What ``armor run --check`` validates: everything a live start needs, before the robot needs it.

The configuration (parsed by :mod:`armor_runtime.service.config`), the model, robot and constellation
(loaded as the service loads them), and beyond those: the board map file when one is
configured, that both endpoint hosts resolve, and that every ToF sensor is mounted on the
robot's surface. Errors are what would stop or mislead the service (exit 2 for a bad file,
1 for a misplaced sensor); warnings (a listen address reachable from other machines, a port
not present now, a socket:// port on another machine) are printed and leave the exit code alone.
"""

from __future__ import annotations

import ipaddress
import os
import socket
from pathlib import Path

from armor_runtime.core.errors import InputError
from armor_runtime.links.udp import exposure_warning, is_unix
from armor_runtime.service.config import RuntimeConfig, load_config, parse_endpoint


def check_endpoints(cfg: RuntimeConfig) -> list[str]:
    """Raise :class:`InputError` for a host that does not resolve; return warnings."""
    warnings = []
    folders = set()
    for key in ("listen", "controller"):
        text = getattr(cfg.interface, key)
        if is_unix(text):
            folder = Path(parse_endpoint(text)).parent
            if not folder.is_dir() and folder not in folders:
                folders.add(folder)
                warnings.append(f"{cfg.path}: [interface] '{key}': folder {folder} is not there now (systemd makes "
                                "/run/armor when the unit starts: RuntimeDirectory=armor)")
            continue
        host, port = parse_endpoint(text)
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except socket.gaierror as e:
            raise InputError(f"{cfg.path}: [interface] '{key}' host {host!r} does not resolve ({e.strerror}); "
                             "use an IP address or a name in /etc/hosts") from None
        if key == "listen" and not all(_loopback(i[4][0]) for i in infos):
            warnings.append(f"{cfg.path}: [interface] listen = {text!r} accepts goals and joint states from "
                            "other machines (anyone on the network can move the arms); use 127.0.0.1 unless "
                            "the controller runs elsewhere, and then firewall the port")
    return warnings


def _loopback(addr: str) -> bool:
    try:
        return ipaddress.ip_address(addr.split("%")[0]).is_loopback
    except ValueError:
        return False


def check_ingest(cfg: RuntimeConfig) -> list[str]:
    """Load the board map as the live start would (errors raise); warn about ports not present now."""
    if cfg.ingest.board_map:
        from armor_runtime.ingest.discovery import load_board_map

        load_board_map(cfg.ingest.board_map)
    warnings = []
    for p in cfg.ingest.ports:
        if "://" not in p:
            if not os.path.exists(p):
                warnings.append(f"{cfg.path}: [ingest] port {p} is not present now (the service waits for it)")
            continue
        warnings += _network_port(cfg.path, p)
    return warnings


def _network_port(path: str, url: str) -> list[str]:
    """A socket:// or rfc2217:// port beyond loopback: unauthenticated depth from the network,
    and a connection the shipped unit blocks (IPAddressAllow=localhost; docs/ingest.md, Sources)."""
    from urllib.parse import urlsplit

    parts = urlsplit(url)
    if parts.hostname is None:  # loop://
        return []
    try:
        infos = socket.getaddrinfo(parts.hostname, parts.port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        return [f"{path}: [ingest] port {url}: host {parts.hostname!r} does not resolve now ({e.strerror})"]
    if all(_loopback(i[4][0]) for i in infos):
        return []
    return [f"{path}: [ingest] port {url} reads depth from another machine, unauthenticated (whoever controls "
            "that link controls what the robot sees), and the shipped unit allows only localhost "
            "(IPAddressAllow=localhost): use it only on a trusted link, with a drop-in allowing its address"]


def config_warning(path: str | Path) -> str | None:
    """:func:`exposure_warning` for the runtime configuration at ``path`` (``armor doctor``);
    None when the file is absent or listens on loopback, one sentence when it cannot be read."""
    if not Path(path).exists():
        return None
    try:
        iface = load_config(path).interface
    except InputError as e:
        return f"runtime configuration: {e}"
    if is_unix(iface.listen):  # a file on this computer: other machines cannot reach it
        return None
    return exposure_warning(parse_endpoint(iface.listen)[0], bool(iface.auth_key_file))
