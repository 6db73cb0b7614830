"""The ``armor`` command line.

Each subcommand lives in its own module under ``armor_runtime.commands`` and registers
itself; adding one means adding its module name to :data:`COMMAND_MODULES`. Another
distribution adds commands through the entry-point group ``armor.commands``
(:mod:`armor_runtime.commands.plugins`): armor-train adds ``demo`` that way, so the runtime never
imports the workstation package.

Exit codes scripts can rely on: 0 success, 1 a check or run failed, 2 bad input or usage
(one sentence on stderr, no traceback), 130 interrupted (Ctrl-C), 143 terminated (SIGTERM;
the service ``armor run`` exits 0 then, as systemd expects), 141 the reader of a pipe went away.

:func:`dispatch` is the one error boundary of both ``armor`` and ``armor-train``: bad input,
OS errors (see :mod:`armor_runtime.core.errors`), a broken contract between two stages (a bug: exit 1),
a closed pipe and the two stop signals all end here as one sentence and an exit code; ``--debug``
adds the traceback. Before the boundary is entered, while the command modules load,
:func:`armor_runtime.core.startup.guard` answers the two signals the same way.
"""

from __future__ import annotations

import _thread
import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import traceback

from armor_runtime import __version__
from armor_runtime.commands import plugins as plugin_commands
from armor_runtime.core import startup
from armor_runtime.core.errors import (
    EXIT_FAILED,
    EXIT_INPUT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_PIPE,
    EXIT_TERMINATED,
    ContractError,
    InputError,
    Terminated,
    describe_decode_error,
    describe_os_error,
)

COMMAND_MODULES = (
    "armor_runtime.commands.robot",
    "armor_runtime.commands.constellation",
    "armor_runtime.commands.record",
    "armor_runtime.commands.replay",
    "armor_runtime.commands.doctor",
    "armor_runtime.commands.boards",
    "armor_runtime.commands.run",
)

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_INPUT", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "build_parser",
           "dispatch", "main"]
DESCRIPTION = "ARMOR runtime: egocentric ToF perception and learned arm planning for humanoids."


def build_parser(prog: str = "armor", description: str = DESCRIPTION, version: str = __version__,
                 modules: tuple[str, ...] = COMMAND_MODULES, plugins: str | None = None) -> argparse.ArgumentParser:
    """The parser of one CLI: every module in ``modules`` registers its subcommand, then every
    installed entry point of the group ``plugins`` (``armor``'s is ``armor.commands``).

    ``armor-train`` builds its parser here too, so both commands share one convention."""
    parser = argparse.ArgumentParser(
        prog=prog, description=description,
        epilog=f"Run '{prog} COMMAND --help' for the options and an example of each command.",
    )
    parser.add_argument("--version", action="version", version=f"{prog} {version}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    parser.add_argument("--debug", action="store_true", help="show the full traceback of any error")
    for name in modules:
        importlib.import_module(name).register(sub)
    if plugins is not None:
        plugin_commands.register(sub, plugins)
    _add_debug(parser)
    return parser


def _add_debug(parser: argparse.ArgumentParser) -> None:
    """``--debug`` after any (sub)command too: ``armor run ... --debug`` is how people type it."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):
                if "-" not in child.prefix_chars:  # a placeholder taking any arguments (commands.plugins)
                    continue
                if not any("--debug" in a.option_strings for a in child._actions):
                    child.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                                       help="show the full traceback of any error")
                _add_debug(child)


def dispatch(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Run the chosen subcommand with the exit-code convention above (the CLI's one error boundary)."""
    args = parser.parse_args(argv)
    debug = bool(getattr(args, "debug", False)) or os.environ.get("ARMOR_DEBUG", "") not in ("", "0")
    prog = parser.prog

    def fail(message: str, code: int) -> int:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {message}", file=sys.stderr)
        return code

    try:
        with _signals_raise():
            rc = args.func(args)
            sys.stdout.flush()  # a closed pipe shows up here, inside the boundary, not at exit
    except InputError as e:
        return fail(str(e), EXIT_INPUT)
    except ContractError as e:  # a bug between two stages, not the user's input (core/errors.py)
        return fail(f"internal error: {e}; this is a bug, please report it with the output of --debug",
                    EXIT_FAILED)
    except KeyboardInterrupt as e:
        if debug:
            traceback.print_exc()
        _forget_unhandled_interrupt()
        terminated = isinstance(e, Terminated)
        print(f"{prog}: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
    except BrokenPipeError:
        # `armor ... | head`: the reader has what it wanted. Point stdout at /dev/null so the
        # interpreter's final flush does not raise again, and exit as a SIGPIPE'd tool would.
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return EXIT_PIPE
    except UnicodeDecodeError as e:
        return fail(describe_decode_error(e), EXIT_INPUT)
    except OSError as e:
        return fail(*describe_os_error(e))
    except MemoryError:
        return fail("out of memory; close other programs or make the job smaller", EXIT_FAILED)
    return EXIT_OK if rc is None else int(rc)


def _forget_unhandled_interrupt() -> None:
    """Let the exit code we return stand after a Ctrl-C that passed through string ``exec``/``eval``.

    CPython sets a process-wide flag when code run by ``exec``/``eval`` of a *string* ends in a
    KeyboardInterrupt, even though a caller catches it later (``namedtuple``, ``dataclass`` and
    string annotations do this during imports). Under ``python -m`` the interpreter checks that
    flag after our ``sys.exit(130)`` and kills itself with SIGINT, so the caller sees -2 instead of
    130 (reproduced in ``tests/operations/test_signals.py``). Every string evaluation resets the
    flag before it runs, so a last, empty one clears it."""
    exec("pass", {})  # noqa: S102 - a constant string: resets the flag, runs nothing


@contextlib.contextmanager
def _signals_raise():
    """Ctrl-C raises ``KeyboardInterrupt`` and SIGTERM :class:`Terminated` in the main thread, so
    Ctrl-C clean-up runs for both; each signal is left alone when someone (the service's own stop
    flag, a test harness) already handles it.

    Python runs a signal handler between any two bytecodes, also inside a finalizer (``__del__``,
    a weakref callback), where an exception is printed as "Exception ignored" and lost, or in
    Python code that C calls and that cannot take an exception (the import system, numba's
    unpickler: a SystemError traceback). A signal that lands there is raised again a moment later
    by ``_thread.interrupt_main`` (never a second OS signal, which could arrive after the default
    action is back and kill the process), or, if the command ends first, when the boundary
    closes: it is neither lost nor a traceback, and the exit code is the signal's."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    defaults = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
    mine = {sig for sig, default in defaults.items()
            if signal.getsignal(sig) is default or startup.is_guard(signal.getsignal(sig))}
    # what the signals go back to afterwards: the interpreter's defaults, not the start-up guard
    previous = {sig: defaults[sig] for sig in mine}

    deferred: set[int] = set()  # signals that landed where they could not raise, not yet raised
    lock = threading.Lock()
    closed = False

    def raise_for(signum):
        deferred.discard(signum)
        if signum == signal.SIGTERM:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one Terminated: let its clean-up finish
            raise Terminated()
        raise KeyboardInterrupt()

    def redeliver(signum):
        # Python-level only (no second OS signal): a re-sent OS signal could land after the
        # handlers are restored and kill the process with the default action.
        with lock:
            if not closed:
                _thread.interrupt_main(signum)

    def handler(signum, frame):
        if _unsafe_to_raise(frame):
            deferred.add(signum)
            timer = threading.Timer(0.02, redeliver, (signum,))
            timer.daemon = True
            timer.start()
            return
        raise_for(signum)

    for sig in mine:
        signal.signal(sig, handler)
    try:
        yield
    finally:
        try:
            with lock:
                closed = True
            _let_pending_handlers_run()
            if deferred:  # the command ended before a deferred signal could be raised
                raise_for(signal.SIGTERM if signal.SIGTERM in deferred else min(deferred))
        finally:
            for sig, h in previous.items():
                signal.signal(sig, h)


def _let_pending_handlers_run() -> None:
    """A Python-level call: CPython runs signal handlers that are due when a function starts."""


_UNSAFE_FILES = ("weakref.py", "_weakrefset.py")
_UNSAFE_PARTS = ("<frozen importlib", "/numba/")


def _unsafe_to_raise(frame) -> bool:
    for _ in range(3):
        if frame is None:
            return False
        code = frame.f_code
        name = code.co_filename
        if code.co_name == "__del__" or name.endswith(_UNSAFE_FILES) or any(p in name for p in _UNSAFE_PARTS):
            return True
        frame = frame.f_back
    return False


def main(argv: list[str] | None = None) -> int:
    startup.guard("armor")  # before the command modules (numpy, onnxruntime) load: core/startup.py
    return dispatch(build_parser(plugins=plugin_commands.GROUP), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
