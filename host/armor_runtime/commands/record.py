"""``armor record``: write the raw bytes of every board's port to an MCAP file."""

from __future__ import annotations

import argparse
import os
import sys
import time

from armor_runtime.commands.common import (
    add_constellation_arg,
    add_robot_args,
    example,
    load_robot_and_constellation,
)
from armor_runtime.commands.ingest_options import add_ingest_args, assembler_config, usb_ids
from armor_runtime.core.errors import InputError
from armor_runtime.ingest.aggregator import Ingest
from armor_runtime.ingest.discovery import list_board_ports
from armor_runtime.ingest.recording import RecordingWriter
from armor_runtime.sensors.fingerprint import content_hash


def register(sub) -> None:
    p = sub.add_parser(
        "record", help="record every board's serial stream to an MCAP file",
        description="Record the raw bytes of every board's port, with host receive times, to an MCAP "
                    "file that 'armor replay' and Foxglove open. Stops after --duration (exit 0) or on Ctrl-C / "
                    "SIGTERM (the file is finished, exit 130 / 143); a killed recorder leaves a file readable up "
                    "to its last complete chunk. A --ports device that is not there, or no --ports and no board "
                    "attached, fails at once (exit 2) without creating the file.",
        epilog=example("armor record arms.mcap --duration 60"), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("output", help="new .mcap file (never overwritten)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    add_ingest_args(p)
    add_constellation_arg(p)
    add_robot_args(p)
    p.set_defaults(func=cmd_record)


def cmd_record(args) -> int:
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be positive (seconds), got {args.duration:g}")
    robot, const = load_robot_and_constellation(args)
    config = assembler_config(args)
    ids = usb_ids(args)
    missing = [p for p in args.ports if "://" not in p and not os.path.exists(p)]
    if missing:  # before creating the file: a recording of no port is not a recording
        raise InputError(f"--ports {missing[0]}: no such serial port; plug the board in or check the name "
                         "(armor doctor lists the boards it finds)")
    if not args.ports and not list_board_ports(ids):  # before creating the file: nothing to record
        raise InputError("no board found: no serial port with USB id " + ", ".join(f"{v:04x}:{p:04x}" for v, p in ids)
                         + "; plug the boards in (armor doctor shows them), or name the ports with --ports")
    meta = {"constellation_name": const.name, "constellation_hash": content_hash(robot, const),
            "constellation_path": str(const.path), "ports": " ".join(args.ports) or "discovered",
            "board_map": repr(dict(config.board_map)) if config.board_map else ""}
    ing = Ingest.for_ports(const, args.ports, usb_ids=ids, config=config)  # a bad --ports fails before the file
    writer = RecordingWriter(args.output, meta)
    ing.tap = writer.write
    progress = Progress(sys.stderr)
    t0 = time.monotonic()
    interrupted = None
    ing.start()
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.5 if args.duration is None else min(0.5, max(0.0, args.duration - (time.monotonic() - t0))))
            with ing.lock:
                placed = sorted(p.board for p in ing.assembler.ports.values() if p.board is not None)
            if ing.tap_error:
                break
            progress.show(f"recording {args.output}: {time.monotonic() - t0:6.1f} s, {writer.messages} messages, "
                          f"{writer.bytes / 1e3:.0f} kB, boards {placed}")
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: finish the file, then exit 130 / 143
        interrupted = e
    finally:
        problems = ing.problems()  # while the ports are still open: stopping closes them all
        ing.stop()
        error = ing.tap_error
        if not error:
            try:
                writer.close()
            except OSError as e:
                error = f"{type(e).__name__}: {e}"
    progress.end()
    if error:
        print(f"armor: error: recording {args.output} stopped after {writer.messages} messages: {error} "
              "(the file replays up to its last complete chunk)", file=sys.stderr)
        return 1
    for m in problems:
        print(f"warning: {m}", file=sys.stderr)
    if writer.dropped:
        print(f"warning: the disk fell behind: {writer.dropped} chunks were not recorded", file=sys.stderr)
    print(f"wrote {args.output}: {writer.messages} messages, {writer.bytes} bytes "
          f"from {len(ing.assembler.ports)} ports")
    if interrupted is not None:
        raise interrupted
    return 0


class Progress:
    """One status line: redrawn in place on a terminal, a plain line every ``every_s`` into a pipe or log."""

    def __init__(self, stream, every_s: float = 10.0) -> None:
        self.stream, self.every_s = stream, every_s
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.shown = float("-inf")
        self.drawn = False

    def show(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r" + text)
            self.drawn = True
        elif time.monotonic() - self.shown >= self.every_s:
            self.stream.write(text + "\n")
            self.shown = time.monotonic()
        self.stream.flush()

    def end(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
