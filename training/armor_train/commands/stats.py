"""``armor-train stats DATA``: what an expert dataset asks of the policy, per strategy, with a picture."""

from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser(
        "stats", help="statistics of an expert dataset (obstacles, clearances, straight-line collisions, modes)",
        description="Per strategy: obstacles per scene, clearance distribution, share of scenes whose straight "
                    "joint-space line from start to goal collides, share of scenes with more than one expert, "
                    "peak speed against the URDF velocity limits, how far hand paths bend, share from AMASS and "
                    "fallbacks. For avoidance rows, the share whose expert chunk (and straight line) the runtime's "
                    "own perception and ranker would execute from the row's stored images, and how far perceived "
                    "points lie off the true surfaces. Draws a few avoidance scenes (robot, obstacles, expert and "
                    "straight-line hand paths).",
        epilog="example:\n  armor-train stats build/data --png build/stats.png --json build/stats.json",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="+", help="dataset folder(s) or shard files")
    p.add_argument("--png", default="build/stats.png", help="picture of a few samples (default build/stats.png)")
    p.add_argument("--samples", type=int, default=4, help="scenes in the picture (default 4)")
    p.add_argument("--json", default=None, help="also write the numbers as JSON here")
    p.add_argument("--admission-rows", type=int, default=2000,
                   help="avoidance rows (evenly spaced) whose expert and straight line the runtime's perception and "
                        "ranker check from the stored images (default 2000; 0: skip)")
    p.add_argument("--ambiguity-rows", type=int, default=0,
                   help="avoidance observations (evenly spaced) for the bounds on what looking could win: the best "
                        "single z = 0 chunk for an observation's experts, and a library of detours ranked by the "
                        "runtime's clearance on the stored images (training/armor_train/ambiguity.py; default 0: "
                        "skip; 300 take 5-10 minutes on two cores)")
    p.set_defaults(func=main)


def main(args) -> int:
    import json
    from pathlib import Path

    from armor_runtime.core.errors import InputError

    from ..stats import dataset_stats, format_stats, plot_samples

    if not 1 <= args.samples <= 12:
        raise InputError(f"--samples must be 1-12, got {args.samples}")
    if args.admission_rows < 0:
        raise InputError(f"--admission-rows must be >= 0, got {args.admission_rows}")
    if args.ambiguity_rows < 0:
        raise InputError(f"--ambiguity-rows must be >= 0, got {args.ambiguity_rows}")
    data = [Path(d) for d in args.data]
    st = dataset_stats(data, admission_rows=args.admission_rows, ambiguity_rows=args.ambiguity_rows)
    print(format_stats(st))
    if args.json:
        try:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(st, indent=1))
        except OSError as e:
            raise InputError(f"{args.json}: cannot write ({e.strerror})") from None
    try:
        from ..sim.experts import CLEARANCE_MIN_M

        v5 = st["generator_version"] not in ("?", "3", "4")  # v5 experts keep CLEARANCE_MIN_M: draw its shell
        plot_samples(data, Path(args.png), args.samples, margin=CLEARANCE_MIN_M if v5 else None)
    except OSError as e:
        raise InputError(f"{args.png}: cannot write ({e.strerror})") from None
    print(f"picture: {args.png}")
    return 0
