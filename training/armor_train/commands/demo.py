"""``armor demo``: the whole system in closed loop on a laptop, with no hardware (docs/demo.md).

A subcommand of the runtime's ``armor``, but it lives here, in the workstation package: the
simulator and the firmware encoder it drives are ``armor_train.demo`` (mujoco, matplotlib), and
the Jetson's install must not carry them. armor-train's pyproject registers :func:`register` in
the entry-point group ``armor.commands`` (``armor_runtime.commands.plugins``); the runtime it
drives is armor-runtime, unchanged. The simulator is imported only when the demo runs, so
registering the command costs ``armor``'s other commands nothing.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from armor_runtime.commands.common import example
from armor_runtime.core.errors import InputError, naming
from armor_runtime.planning.policy import DEFAULT_MODEL
from armor_runtime.view.options import add_view_args, check_view_args, open_view


def register(sub) -> None:
    p = sub.add_parser(
        "demo", help="closed-loop demo: simulated GR1 and boards, the real runtime, pictures and a recording",
        description="Run ARMOR in closed loop with no hardware: a simulated GR1T2 in a cluttered scene, its 40 "
                    "ToF sensors encoded by the firmware's packet encoder onto ten pseudo-terminals, the runtime "
                    "ingesting them, planning with the policy model and ranking, and its trajectories moving the "
                    "simulated robot over the UDP interface. Prints a live status line and a summary; writes "
                    "run.mcap (armor replay, Foxglove), commands.jsonl, frames/*.png, timeline.png and "
                    "summary.json into --out. Exit 0 when the loop ran and the robot reached every goal without "
                    "touching an obstacle, 1 when any part of the loop failed, a goal was missed or the robot "
                    "touched something, 2 on bad input (e.g. a missing model).",
        epilog=example("armor demo --out build/demo\n  armor demo --goals 2 --goal-timeout 4 --candidates 8"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="build/demo", help="output folder (default build/demo)")
    p.add_argument("--model", default=str(DEFAULT_MODEL), help="policy ONNX (default: the shipped armor_small.onnx)")
    p.add_argument("--candidates", type=int, default=8, help="N candidate trajectories per tick (default 8)")
    p.add_argument("--rate-hz", type=float, default=15.0, help="sensor and control rate (default 15)")
    p.add_argument("--deadline-ms", type=float, default=250.0,
                   help="a tick slower than this holds (default 250; the robot uses one period)")
    p.add_argument("--goals", type=int, default=None, metavar="N", help="run only the first N goals (default all)")
    p.add_argument("--goal-timeout", type=float, default=10.0, metavar="S",
                   help="seconds before giving up on a goal (default 10)")
    p.add_argument("--reach", type=float, default=0.10, metavar="M",
                   help="goal reached when both hands are this close (default 0.10 m)")
    p.add_argument("--frames", type=int, default=6, help="pictures to render (default 6; 0 none)")
    p.add_argument("--threads", type=int, default=1, help="ONNX Runtime intra-op threads (default 1)")
    p.add_argument("--seed", type=int, default=0, help="sensor noise and latent sampling seed")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--verbose", action="store_true", help="also log every change of hold reason")
    add_view_args(p)
    p.set_defaults(func=cmd_demo)


def _check(args) -> None:
    if args.candidates < 1:
        raise InputError(f"--candidates must be at least 1, got {args.candidates}")
    if not 1 <= args.rate_hz <= 100:
        raise InputError(f"--rate-hz must be in 1..100, got {args.rate_hz:g}")
    for name, v in (("--deadline-ms", args.deadline_ms), ("--goal-timeout", args.goal_timeout),
                    ("--reach", args.reach)):
        if not v > 0:
            raise InputError(f"{name} must be positive, got {v:g}")
    if args.goals is not None and args.goals < 1:
        raise InputError(f"--goals must be at least 1 (leave it out for all goals), got {args.goals}")
    if args.frames < 0 or args.threads < 0:
        raise InputError("--frames and --threads must not be negative")
    if not Path(args.model).is_file():
        raise InputError(f"{args.model}: no such policy model; the demo plans with the shipped model "
                         "(armor-train export ... --out host/armor_runtime/models/armor_small.onnx) or --model FILE")


def cmd_demo(args) -> int:
    _check(args)
    # The status line counts holds; each new hold reason (a deadline miss names its ms) is a log line.
    logging.getLogger("armor.control").setLevel(logging.WARNING if args.verbose else logging.ERROR)
    check_view_args(args)
    view = open_view(args, "armor demo")
    try:
        res = _run(args, view)
    finally:
        if view is not None:
            view.close()
    return res


def _run(args, view) -> int:
    from armor_train.demo.loop import DemoConfig, run_demo  # MuJoCo and the simulator: only when run

    cfg = DemoConfig(out=Path(args.out), model=args.model, candidates=args.candidates, rate_hz=args.rate_hz,
                     deadline_s=args.deadline_ms / 1e3, goal_timeout_s=args.goal_timeout, reach_m=args.reach,
                     goals=args.goals or 0, frames=args.frames, seed=args.seed, threads=args.threads,
                     status=not args.quiet, view=view)
    with naming(args.out):
        res = run_demo(cfg)
    s = res.summary
    print(f"armor demo: {s['ticks']} ticks at {s['rate_hz']:.1f} Hz (target {s['rate_hz_target']:g}), "
          f"tick p50 {s['tick_p50_ms']:.1f} ms / p99 {s['tick_p99_ms']:.1f} ms, sensor-to-command latency "
          f"{s['latency_ms_median']:.1f} ms, {s['holds']} holds, set-up {s['setup_s']:.1f} s")
    if s["last_hold_reason"]:
        print(f"  last hold: {s['last_hold_reason']}")
    print(f"  model {s['model']} ({s['candidates']} candidates); "
          f"{s['sensor_frames_applied']}/{s['sensor_frames_sent']} sensor frames ingested")
    print(f"  goals reached {s['goals_reached']}/{s['goals_total']} ({s['goals_reached_by_moving']} by moving): "
          + ", ".join(_goal_line(g) for g in s["goals"]))
    print(f"  collisions: {s['contact_events']} contacts over {s['collision_frames']} of {s['world_frames']} frames"
          f" (deepest {s['max_penetration_m'] * 1e3:.0f} mm); min clearance {s['min_clearance_m']:.3f} m")
    if s["hold_share"] is not None:
        print(f"  held in {s['hold_share']:.0%} of the ticks (target <= {s['hold_share_target']:.0%}); executor "
              f"{s['executor']}; recovery moved the robot in {sum(s['recovery']['ticks_by_strategy'].values())} ticks")
    print("  files: " + ", ".join(res.files))
    for p in res.problems:
        print(f"armor demo: FAILED: {p}", file=sys.stderr)
    if res.interrupted is not None:  # the summary above covers what ran; exit 130 / 143
        raise res.interrupted
    if view is not None:
        view.linger()
    return 0 if res.ok else 1


def _goal_line(g: dict) -> str:
    if g["already_there"]:  # say so: a goal the hands were already at is no evidence the robot can reach it
        return f"{g['name']} yes, already within reach when sent (hand {g['start_hand_error_m']:.2f} m)"
    return f"{g['name']} {'yes' if g['reached'] else 'no'} ({g['time_s']:.1f} s, hand {g['final_hand_error_m']:.2f} m)"
