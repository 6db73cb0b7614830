"""``armor-train coverage``: where the 40-ToF constellation and the four-D435 rig are blind."""

from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser(
        "coverage", help="share of the space around the arms that each sensor rig sees",
        description="For arm poses drawn from the motion sources, sample a shell around every arm link and "
                    "count the points at least one sensor sees (inside its field of view and range, line of "
                    "sight not blocked by the robot). Compares the 40-ToF constellation with the four-D435 rig "
                    "and draws a picture.",
        epilog="example:\n  armor-train coverage --poses 50 --shell 0.05,0.20 --png build/coverage.png\n"
               "  armor-train coverage --limb-motions 300 --limb-png docs/results/exo_limb_coverage.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--poses", type=int, default=50, help="arm poses to average over (default 50)")
    p.add_argument("--points", type=int, default=200, help="shell points per link and pose (default 200)")
    p.add_argument("--shell", default="0.05,0.20", help="shell distances from the link surface, m (default 0.05,0.20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--amass", nargs="*", default=(), help="AMASS .npz files or folders to draw poses from too")
    p.add_argument("--png", default="build/coverage.png", help="picture to write (default build/coverage.png)")
    p.add_argument("--json", default=None, help="also write the numbers as JSON here")
    p.add_argument("--limb-motions", type=int, default=100,
                   help="data-generator motions (4 s each, every 15 Hz frame) for the hand/elbow-in-frustum "
                        "figure of the exocentric rig (default 100)")
    p.add_argument("--limb-png", default=None,
                   help="picture of the hand/elbow positions in and out of the cameras' frustums (default: "
                        "beside --png, named NAME_limbs.png)")
    p.set_defaults(func=main)


def main(args) -> int:
    import json
    from pathlib import Path

    from armor_runtime.core.errors import InputError, naming

    from ..coverage import coverage_report, limb_frustum_coverage, plot_coverage, plot_limb_coverage

    try:
        lo, hi = (float(x) for x in args.shell.split(","))
    except ValueError:
        raise InputError(f"--shell {args.shell!r}: expected two distances like 0.05,0.20") from None
    if not 0 < lo < hi:
        raise InputError(f"--shell {args.shell!r}: need 0 < near < far")
    if args.poses < 1 or args.points < 1 or args.limb_motions < 1:
        raise InputError("--poses, --points and --limb-motions must be positive")
    # every output goes where the user pointed: the limb picture follows --png unless named itself
    limb_png = Path(args.limb_png) if args.limb_png else Path(args.png).with_name(Path(args.png).stem + "_limbs.png")
    from ..sim.simulator import Simulator

    sim = Simulator(exo=True)
    report = coverage_report(args.poses, args.points, (lo, hi), args.seed, tuple(args.amass), sim=sim)
    limbs = limb_frustum_coverage(sim, args.limb_motions, seed=args.seed)
    report["limb_frustum"] = limbs
    for rig, r in report["rigs"].items():
        print(f"{rig:12s} seen {100 * r['total']:5.1f} % of the shell "
              f"({lo * 100:.0f}-{hi * 100:.0f} cm around the arm links)")
        for link, v in r["per_link"].items():
            print(f"  {link:32s} {100 * v:5.1f} %")
    print(f"d435x4 frustum: hands {100 * limbs['hand']:5.1f} %, elbows {100 * limbs['elbow']:5.1f} %, "
          f"together {100 * limbs['total']:5.1f} % of {limbs['poses']} data-generator poses "
          f"(per camera {', '.join(f'{100 * v:.0f} %' for v in limbs['per_camera'])})")
    for path, plot, what in ((Path(args.png), plot_coverage, report), (limb_png, plot_limb_coverage, limbs)):
        with naming(path):
            path.parent.mkdir(parents=True, exist_ok=True)
            plot(what, path)
    print(f"pictures: {args.png}, {limb_png}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with naming(args.json):
            Path(args.json).write_text(json.dumps(report, indent=1))
    return 0
