"""``armor-train datagen``: simulated expert data for the three strategies (HDF5 shards)."""

from __future__ import annotations

import argparse

from armor_runtime.core.errors import InputError


def _mix(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--mix {text!r}: expected three numbers like 0.6,0.2,0.2") from None
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--mix {text!r}: expected three numbers (avoidance,estop,free)")
    return parts


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard {text!r}: expected i/n, e.g. 3/16") from None
    return i, n


def register(sub) -> None:
    p = sub.add_parser(
        "datagen", help="generate simulated expert data (HDF5 shards)",
        description="Generate expert samples (collision avoidance, emergency stop, free motion) in MuJoCo with "
                    "simulated ToF (and optionally D435) images. Parallel on all cores, resumable: run the same "
                    "command again to continue an interrupted shard.",
        epilog="example:\n  armor-train datagen --count 2000 --seed 0 --out build/data\n"
               "  armor-train datagen --count 312000 --shard 3/16 --seed 0 --out /data/armor  # one array task\n"
               "  armor-train datagen --add-exo build/data  # the D435 images, after the ToF data",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--count", type=int, default=None, help="samples in the whole run (all shards)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--out", default=None, help="output directory for shard-IIIII-of-NNNNN.h5")
    p.add_argument("--shard", type=_shard, default=(0, 1), help="this shard i/n of the run (default 0/1)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--mix", type=_mix, default=(0.6, 0.2, 0.2),
                   help="shares of avoidance,estop,free (default 0.6,0.2,0.2)")
    p.add_argument("--exo", action="store_true", help="also store the four-D435 rig's 80x45 depth images")
    p.add_argument("--add-exo", metavar="DATA", default=None,
                   help="render the D435 images into an existing dataset (folder or shard) instead of generating "
                        "(resumable; ego training need not wait for it)")
    p.add_argument("--amass", nargs="*", default=(), help="AMASS .npz files or folders for human motions")
    p.add_argument("--amass-share", type=float, default=None,
                   help="share of samples from AMASS (default 0.5 with --amass, else 0)")
    p.add_argument("--avoidance-path", choices=("motion", "line"), default="motion",
                   help="what an avoidance expert bends round the blocker: the human motion's window (default, "
                        "the paper's experts) or the straight joint-space line between its ends, so that only "
                        "the scene sets how the expert leaves the line (docs/policy.md, gate A)")
    p.add_argument("--avoidance-choice", choices=("random", "least"), default="random",
                   help="which clear path an avoidance expert takes: the random candidate the blocker was placed "
                        "for (default), or the clear detour of a fixed library that moves least once the scene is "
                        "built, an expert that is a function of the scene (docs/policy.md, gate A)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args) -> int:
    from ..datagen import DatagenConfig, add_exo, run

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be positive, got {args.workers}")
    if args.add_exo is not None:
        for path in add_exo(args.add_exo, args.workers, progress=not args.no_progress):
            print(path)
        return 0
    if args.count is None or args.out is None:
        raise InputError("datagen needs --count and --out (or --add-exo DATA)")
    share = args.amass_share if args.amass_share is not None else (0.5 if args.amass else 0.0)
    from ..sim.experts import ExpertConfig

    config = DatagenConfig(mix=args.mix, exo=args.exo, amass=tuple(args.amass), amass_share=share,
                           expert=ExpertConfig(avoidance_path=args.avoidance_path,
                                               avoidance_choice=args.avoidance_choice))
    path = run(args.out, args.count, args.seed, config, args.shard, args.workers, progress=not args.no_progress)
    print(path)
    return 0
