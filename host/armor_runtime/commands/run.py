"""``armor run``: the runtime service (live), or a deterministic replay of a recording."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from pathlib import Path

import numpy as np

from armor_runtime.commands.common import example
from armor_runtime.core.errors import InputError, naming
from armor_runtime.robot.model import ARM_JOINTS, N_ARM_JOINTS
from armor_runtime.service.config import RuntimeConfig, config_from_dict, load_config
from armor_runtime.view.options import add_view_args, open_view

DEFAULT_CONFIG = "/etc/armor/armor.toml"
# armor demo's start pose (armor_train.demo.course.start_pose): forearms forward, inside the training data
DEMO_Q0 = "-0.4,0.2,0,-0.9,0,0,0,-0.4,-0.2,0,-0.9,0,0,0"
DEMO_GOAL = "-1,0.25,0,-0.9,0,0,0,-1,-0.25,0,-0.9,0,0,0"


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run the perception-planning loop (the service), or replay a recording through it",
        description="Run ARMOR's control loop: snapshots from the boards, N candidates from the policy, "
                    "ranking by sum of 1/SDF, safety, trajectories to the controller over UDP JSON "
                    "(docs/runtime.md). Under systemd it notifies READY/WATCHDOG/STATUS; SIGTERM stops after "
                    "a final hold. With --replay it runs a recording offline and prints a digest of the "
                    "commands, which is the same on every run.",
        epilog=example("armor run --config /etc/armor/armor.toml\n  "
                       "armor run --check --config /etc/armor/armor.toml\n  "
                       f"armor run --replay build/demo/run.mcap --q0={DEMO_Q0} --goal={DEMO_GOAL} "
                       "--commands-out cmds.jsonl"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, metavar="TOML",
                   help=f"runtime configuration (default {DEFAULT_CONFIG} if it exists, else built-in defaults)")
    p.add_argument("--check", action="store_true",
                   help="validate what a live start needs (configuration, model, board map, endpoint hosts, "
                        "sensor mounting), then exit")
    p.add_argument("--sim-robot", action="store_true",
                   help="also run a simulated controller on the [interface] controller address (demos)")
    p.add_argument("--ticks", type=int, default=None, metavar="N", help="stop after N ticks (live)")
    p.add_argument("--replay", metavar="MCAP", help="run a recording (armor record) instead of live ports")
    p.add_argument("--goal", default=None, metavar="Q",
                   help=f"replay: goal, {N_ARM_JOINTS} comma-separated joint values in ARM_JOINTS order (rad)")
    p.add_argument("--q0", default=None, metavar="Q",
                   help=f"replay: start pose, {N_ARM_JOINTS} values (default all zeros, the URDF zero: arms hanging "
                        "beside the thighs, where every candidate of the shipped policy collides; give the pose the "
                        "recording started from, e.g. the demo's " + DEMO_Q0 + ")")
    p.add_argument("--commands-out", metavar="JSONL", help="replay: write every command as one JSON line")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    add_view_args(p)
    g = p.add_argument_group("robot link", "how commands reach the robot (docs/robot.md, bring-up)")
    g.add_argument("--robot", choices=("udp", "grx"), default="udp",
                   help="udp: JSON datagrams to [interface] controller (default); grx: a Fourier GR1 through "
                        "fourier-grx-client (the [grx] extra)")
    g.add_argument("--server", default=None, metavar="HOST", help="grx: the GRX server's address (port 7447)")
    g.add_argument("--namespace", default="gr", help="grx: the server's Zenoh namespace (default gr)")
    g.add_argument("--enable", action="store_true",
                   help="grx: enable the motors after the first command (the measured pose); without it the "
                        "motors stay as the operator left them")
    g.add_argument("--gains", default=None, metavar="TOML",
                   help="grx: send kp, kd (and control_mode), 32 values each, before enabling; default: "
                        "leave the robot's gains untouched")
    g.add_argument("--grx-rate", type=float, default=400.0, metavar="HZ",
                   help="grx: rate at which positions are streamed to the server (default 400, the client's)")
    g.add_argument("--grx-stale", type=float, default=0.05, metavar="S",
                   help="grx: hold when the newest joint state is older than this (default 0.05 s)")
    p.set_defaults(func=cmd_run)


def _joints(text: str | None, what: str, joint_names: tuple[str, ...] = ARM_JOINTS) -> np.ndarray:
    n = len(joint_names)
    if text is None:
        return np.zeros(n)
    try:
        q = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise InputError(f"--{what} {text!r}: expected {n} comma-separated numbers") from None
    if q.shape != (n,) or not np.isfinite(q).all():
        raise InputError(f"--{what}: expected {n} finite values ({', '.join(joint_names[:2])}, ...), got {q.size}")
    return q


def _config(args) -> RuntimeConfig:
    if args.config:
        return load_config(args.config)
    if Path(DEFAULT_CONFIG).is_file():
        return load_config(DEFAULT_CONFIG)
    return config_from_dict({}, "<built-in defaults>")


def _check(cfg: RuntimeConfig, rt) -> int:
    """Everything a live start needs (armor_runtime.service.preflight), short of opening the ports."""
    from armor_runtime.links.udp import link_settings
    from armor_runtime.sensors.constellation import mounting_problems
    from armor_runtime.service.preflight import check_endpoints, check_ingest

    warnings = check_endpoints(cfg) + check_ingest(cfg)
    link_settings(cfg.interface)  # the live start's own check of [interface]: the key file's mode and length
    problems = mounting_problems(rt.perception.constellation, rt.robot)
    for w in warnings:
        print(f"armor: warning: {w}", file=sys.stderr)
    for p in problems:
        print(f"armor: {p}", file=sys.stderr)
    if problems:
        print(f"config {cfg.path}: FAILED: {len(problems)} sensors are not on the robot's surface facing out")
        return 1
    print(f"config {cfg.path} ok; model {rt.planner.policy.path.name} on {rt.planner.policy.providers[0]}, "
          f"{rt.planner.candidates} candidates, ranker {rt.ranker.kind}; board map "
          f"{cfg.ingest.board_map or '-'}; listen {cfg.interface.listen}, controller {cfg.interface.controller}"
          + (f"; {len(warnings)} warnings" if warnings else ""))
    return 0


def cmd_run(args) -> int:
    if args.ticks is not None and args.ticks < 1:
        raise InputError(f"--ticks must be at least 1, got {args.ticks}")
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    cfg = _config(args)
    from armor_runtime.planning.tick import Runtime
    from armor_runtime.service.runner import StopFlag, command_digest, replay_commands, run_live

    if args.check:
        return _check(cfg, Runtime.from_config(cfg))
    if args.replay:
        from armor_runtime.ingest.assembler import AssemblerConfig
        from armor_runtime.ingest.recording import open_recording
        from armor_runtime.ingest.replay import replay_snapshots

        goal, q0 = _joints(args.goal, "goal"), _joints(args.q0, "q0")
        rt = Runtime.from_config(cfg, check_deadline=False)
        rec = open_recording(args.replay)
        asm = AssemblerConfig.from_config(cfg.ingest)
        snaps = replay_snapshots(rec, rt.perception.constellation, cfg.loop.rate_hz, asm)
        with contextlib.ExitStack() as stack:
            view = open_view(args, "armor run --replay")
            observer = None
            if view is not None:
                stack.enter_context(view)
                observer = view.observer(rt.robot, rt.perception.constellation, max_hz=0, block=True)
            out = None
            if args.commands_out:
                stack.enter_context(naming(args.commands_out))  # a full disk names the file
                out = stack.enter_context(open(args.commands_out, "w"))
            digest, n = command_digest(replay_commands(rt, snaps, q0, goal, observer), out, rt.robot.joint_names)
            print(f"replayed {n} ticks: {n - rt.holds} moving, {rt.holds} holds; commands {digest}")
            if rec.stopped:
                print(f"recording {rec.stopped}", file=sys.stderr)
            if view is not None:
                view.linger()
        return 3 if rec.damaged else 0  # as armor replay: a damaged recording (docs/ingest.md)
    stop = StopFlag()
    stop.install()
    factory = None
    if args.robot == "grx":
        if args.sim_robot:
            raise InputError("--sim-robot simulates a UDP controller; with --robot grx run the GRX emulator instead")
        if not args.server:
            raise InputError("--robot grx needs --server HOST (the GRX server's address)")
        factory = _grx_factory(args)
    view = open_view(args, "armor run")
    try:
        return run_live(cfg, stop, sim_robot=args.sim_robot, max_ticks=args.ticks, view=view, link_factory=factory)
    except ConnectionError as e:
        print(f"armor: error: {e}", file=sys.stderr)
        return 1
    finally:
        if view is not None:
            view.close()


def _grx_factory(args):
    """The GR1 link, built after the policy loaded (connecting is the last step before ticking)."""
    gains = _load_gains(args.gains) if args.gains else None

    def make(cfg, goals):
        from armor_runtime.links.grx import GrxLink, make_client

        try:
            client = make_client(args.server, args.namespace)
        except BaseException:
            goals.close()
            raise
        link = GrxLink(client, goals, rate_hz=args.grx_rate, stale_s=args.grx_stale)
        try:
            return link.start(enable=args.enable, gains=gains)
        except BaseException:
            link.close()
            raise

    return make


def _load_gains(path: str) -> dict:
    from armor_runtime.core.tomlio import load_toml

    doc = load_toml(path)
    out = {}
    for key in ("kp", "kd", "control_mode"):
        v = doc.get(key)
        if v is None and key == "control_mode":
            continue
        if not isinstance(v, list) or len(v) != 32 or not all(isinstance(x, (int, float)) for x in v):
            raise InputError(f"{path}: '{key}' must be a list of 32 numbers (Fourier's joint order)")
        out[key] = v
    return out
