"""The unit's IP address policy, derived from ``[interface]`` (docs/runtime.md, "Threat model").

The service talks to the network only to its controller, so systemd can deny every other
address at the socket level (``IPAddressDeny=any`` in ``deploy/armor.service.in``, with loopback
allowed). This module writes the drop-in that adds the configured controller and
``allow_from`` hosts when they are beyond loopback; ``make install-service`` runs it on the
installed configuration::

    python -m armor_runtime.service.netpolicy /etc/armor/armor.toml \
        > /etc/systemd/system/armor.service.d/ip-address.conf
"""

from __future__ import annotations

import ipaddress
import socket
import sys

from armor_runtime.core.errors import InputError
from armor_runtime.links.udp import is_loopback
from armor_runtime.service.config import InterfaceConfig, load_config, parse_endpoint


def allowed_peers(iface: InterfaceConfig) -> list[str]:
    """Addresses beyond loopback the service must reach: the controller and ``allow_from``."""
    controller = parse_endpoint(iface.controller)
    hosts = [*([] if isinstance(controller, str) else [controller[0]]), *iface.allow_from]  # a unix: path: none
    out: list[str] = []
    for h in hosts:
        if is_loopback(h):
            continue
        try:
            addr = str(ipaddress.ip_address(h))
        except ValueError:
            try:
                addr = socket.gethostbyname(h)
            except OSError as e:
                raise InputError(f"[interface]: cannot resolve {h!r} for the unit's IPAddressAllow= ({e})") from None
        if addr not in out:
            out.append(addr)
    return out


def drop_in(iface: InterfaceConfig, source: str = "") -> str:
    """The text of ``armor.service.d/ip-address.conf``."""
    peers = allowed_peers(iface)
    lines = ["# Written by 'make install-service' from " + (source or "the [interface] table")
             + " (python -m armor_runtime.service.netpolicy).",
             "# The unit denies every IP address but loopback (IPAddressDeny=any in armor.service);",
             "# this adds the configured controller and [interface] allow_from beyond loopback."]
    if peers:
        lines += ["[Service]", "IPAddressAllow=" + " ".join(peers)]
    else:
        lines.append("# Controller on loopback: nothing beyond loopback is allowed.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m armor_runtime.service.netpolicy CONFIG.toml", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args[0])
        sys.stdout.write(drop_in(cfg.interface, args[0]))
    except InputError as e:
        print(f"armor_runtime.service.netpolicy: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
