"""Subcommands that other distributions add to ``armor``, found through entry points.

The runtime (armor-runtime, what the Jetson installs) must not carry or import the workstation
package, yet ``armor demo`` belongs to the workstation: it drives the simulator. So a distribution
adds a subcommand by naming its ``register(sub)`` function in the entry-point group :data:`GROUP`
(armor-train's pyproject registers ``demo``), and ``armor`` registers whatever is installed.

A command known to live in another package (:data:`ELSEWHERE`) still parses when that package is
missing and says in one line what to install (exit 2), instead of argparse's "invalid choice". A
plugin that fails to load (a broken or half-removed install) turns into the same kind of one-line
error for that command alone: ``armor run``, the service, never depends on a plugin importing.

Depends on :mod:`armor_runtime.core.errors` only; :mod:`armor_runtime.cli` uses it.
"""

from __future__ import annotations

import argparse
import functools
from typing import TYPE_CHECKING

from armor_runtime.core.errors import InputError

if TYPE_CHECKING:
    from importlib import metadata

GROUP = "armor.commands"
NO_OPTIONS = "\x00"  # the option prefix of a placeholder's parser: a character nobody types
# command -> (its one-line help, the distribution that has it)
ELSEWHERE: dict[str, tuple[str, str]] = {
    "demo": ("closed-loop demo: simulated GR1 and boards, the real runtime, pictures and a recording", "armor-train"),
}


def entry_points(group: str = GROUP) -> list[metadata.EntryPoint]:
    """The installed entry points of ``group``, one per command name (the first found wins).

    ``importlib.metadata`` is imported here, not at the top: it costs more than the rest of
    ``armor_runtime.cli`` together, and the CLI imports this module before its start-up signal
    guard (:mod:`armor_runtime.core.startup`) is installed."""
    from importlib import metadata

    seen: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=group):
        seen.setdefault(ep.name, ep)
    return [seen[name] for name in sorted(seen)]


def register(sub, group: str = GROUP, elsewhere: dict[str, tuple[str, str]] = ELSEWHERE) -> None:
    """Add every installed plugin command of ``group`` to ``sub``; a placeholder for each command of
    ``elsewhere`` that none provides. A name ``sub`` already has (a built-in) is left to it."""
    taken = set(sub.choices)
    for ep in entry_points(group):
        if ep.name in taken:
            continue
        taken.add(ep.name)
        try:
            register_command = ep.load()
        except Exception as e:  # any failure to import a plugin must not take the other commands down
            dist = ep.dist.name if ep.dist is not None else ep.value
            help_text = elsewhere.get(ep.name, ("a plugin command",))[0]
            _placeholder(sub, ep.name, f"{help_text} (could not be loaded)",
                         f"armor {ep.name} could not be loaded from {dist} ({type(e).__name__}: {e}); "
                         f"reinstall it: pip install --force-reinstall {dist}")
            continue
        register_command(sub)
    for name, (help_text, dist) in elsewhere.items():
        if name not in taken:
            _placeholder(sub, name, f"{help_text} (needs {dist})",
                         f"armor {name} needs the workstation package: pip install {dist}")


def _placeholder(sub, name: str, help_text: str, message: str) -> None:
    """A subcommand that takes any arguments and fails with ``message`` (exit 2, bad set-up).

    Its parser has no option prefix, so every argument (``--out x``, ``--help``) is a positional
    it swallows: ``armor demo --out build/demo`` gets the message, not "unrecognized arguments"."""
    p = sub.add_parser(name, help=help_text, description=message, prefix_chars=NO_OPTIONS, add_help=False)
    p.add_argument("args", nargs="*", help=argparse.SUPPRESS)
    p.set_defaults(func=functools.partial(_unavailable, message))


def _unavailable(message: str, args) -> int:
    raise InputError(message)
