"""Ctrl-C or SIGTERM while a command is still starting: one line and the documented exit code.

From the interpreter's start to the CLI's error boundary (:func:`armor_runtime.cli.dispatch`)
a command imports its modules (numpy, onnxruntime, torch: 0.3-3 s on a Jetson or a busy
workstation). Python's own Ctrl-C handler raises ``KeyboardInterrupt`` wherever the import is,
which prints a traceback and can end in death by SIGINT (exit -2) instead of 130; SIGTERM still
has its default action then and kills the process (-15) instead of 143. Nothing has been opened
or written at that point, so there is nothing to clean up: :func:`guard` installs handlers that
print ``PROG: interrupted`` (or ``terminated``) and leave at once with the exit code. The
boundary takes the signals over from the guard when the command itself starts.

This module imports nothing heavy: it must be importable in the first milliseconds.
"""

from __future__ import annotations

import os
import signal

_EXITS = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}
_DEFAULTS = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}


def guard(prog: str) -> None:
    """Until :func:`armor_runtime.cli.dispatch` takes over, Ctrl-C and SIGTERM end the process at
    once with one line and 130 / 143. A signal somebody else already handles is left alone (an
    embedding program, a test harness)."""
    for sig, (code, word) in _EXITS.items():
        if signal.getsignal(sig) is _DEFAULTS[sig]:
            signal.signal(sig, _handler(f"{prog}: {word}\n".encode(), code))


def _handler(line: bytes, code: int):
    def starting(signum, frame):  # noqa: ARG001 - the signal module's signature
        try:
            os.write(2, line)
        finally:
            os._exit(code)

    starting.armor_startup = True
    return starting


def is_guard(handler) -> bool:
    """True for a handler :func:`guard` installed (the boundary replaces it like a default one)."""
    return bool(getattr(handler, "armor_startup", False))
