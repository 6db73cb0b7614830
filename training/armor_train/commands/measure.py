"""``armor-train measure``: a checkpoint's blind-ablation gap, candidate diversity and (optionally)
obstacle clearance on a dataset split, as JSON for the model card (docs/policy.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from armor_runtime.commands.common import example
from armor_runtime.core.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "measure", help="measure a policy checkpoint's perception dependence and latent diversity",
        description="Blind ablation (z = 0 chunk seeing vs with every depth image invalid: L1 against the expert, "
                    "final-hand shift), candidate diversity (median spread of the final hand positions of N "
                    "candidates at the runtime's latent scale) and, with --clearance K, the collision share and "
                    "smallest obstacle distance of the seeing, blind and expert chunks on K avoidance samples "
                    "(their stored scenes, MuJoCo); with --gates K the v2 gate figures and verdicts (docs/policy.md). "
                    "Prints one JSON object; --json writes it too.",
        epilog=example("armor-train measure build/policy/best.pt build/data --split train --limit 512 "
                       "--clearance 200 --json build/policy/measure-train.json"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("checkpoint", help="best.pt or last.pt from 'armor-train train'")
    p.add_argument("data", help="dataset directory")
    p.add_argument("--split", choices=("train", "val", "test"), default="val")
    p.add_argument("--limit", type=int, default=512, help="observations measured (default 512; 0: all)")
    p.add_argument("--diversity-obs", type=int, default=128, help="observations for the diversity measure")
    p.add_argument("--candidates", type=int, default=None, help="N (default: the runtime's planner.candidates)")
    p.add_argument("--latent-scale", type=float, default=None,
                   help="z scale (default: the runtime's planner.latent_scale)")
    p.add_argument("--clearance", type=int, default=0, metavar="K",
                   help="also follow the chunks of K avoidance samples in MuJoCo (default 0: off)")
    p.add_argument("--gates", type=int, default=0, metavar="K",
                   help="also the v2 gate figures on K avoidance rows (MuJoCo collisions, runtime admission, "
                        "progress; the policy, blinded, the straight line and, for a policy with path "
                        "clearance, the line pushed by fixed gains) and gate A and B verdicts "
                        "(docs/policy.md; default 0: off)")
    p.add_argument("--oracle", action="store_true",
                   help="also the displacement oracle on the measured rows (policy/oracle.py; a policy with path "
                        "clearance): the path clearance's displacement scaled as well as the expert allows")
    p.add_argument("--probe", type=int, default=0, metavar="N",
                   help="also fit the linear probe (policy/oracle.py) on N random rows of the train split "
                        "(--seed) and score it "
                        "on the measured rows: how well a least-squares map from the joints, and from the joints "
                        "plus the path clearance's geometry, predicts the expert's deviation from the straight "
                        "line (default 0: off)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the result here")
    p.set_defaults(func=run)


def run(args) -> int:
    import torch

    from armor_runtime.robot.model import RobotModel

    from ..policy.data import PolicyDataset
    from ..policy.measure import RUNTIME_CANDIDATES, RUNTIME_LATENT_SCALE, measure, obstacle_clearance
    from ..policy.train import load_checkpoint
    from ..strategies import STRATEGIES

    for name in ("limit", "diversity_obs", "clearance", "gates", "probe"):
        if getattr(args, name) < 0:
            raise InputError(f"--{name.replace('_', '-')} {getattr(args, name)}: must be >= 0")
    if args.probe and args.split == "train":
        raise InputError("--probe fits on the train split: measure another split (--split val)")
    if args.threads is not None:
        if args.threads < 1:
            raise InputError(f"--threads {args.threads}: must be at least 1")
        torch.set_num_threads(args.threads)
    policy, ck = load_checkpoint(args.checkpoint)
    if args.oracle and policy.path is None:
        raise InputError(f"{args.checkpoint}: --oracle needs a policy with path clearance (path_clearance=true)")
    ds = PolicyDataset(args.data, args.split, ck.get("sensor", "tof"))
    if ds.attrs["hash"] != ck["hash"]:
        raise InputError(f"{args.data}: data made for {ds.attrs['hash']}, the checkpoint for {ck['hash']}")
    count = len(ds) if args.limit == 0 else min(args.limit, len(ds))
    robot = RobotModel.load()
    n = args.candidates or RUNTIME_CANDIDATES
    scale = RUNTIME_LATENT_SCALE if args.latent_scale is None else args.latent_scale
    batch = ds[torch.arange(count)]
    result = {"checkpoint": str(args.checkpoint), "data": str(args.data), "split": args.split, "step": ck.get("step"),
              **measure(policy, batch, robot, diversity_obs=args.diversity_obs, n=n, scale=scale,
                        seed=args.seed)}
    if args.clearance:
        avoid = (ds.strategy == STRATEGIES.index("avoidance")).nonzero().flatten()[: args.clearance]
        if len(avoid) == 0:
            raise InputError(f"{args.data}: no avoidance samples in split {args.split!r} for --clearance")
        result["clearance"] = obstacle_clearance(policy, ds, avoid.tolist())
    if args.gates:
        from ..policy.gates import baseline_gains, gate_measures, gate_verdict

        g = gate_measures(policy, ds, robot, ck.get("sensor", "tof"), args.gates, push_gains=baseline_gains(policy))
        if not g.get("rows"):
            raise InputError(f"{args.data}: no avoidance samples in split {args.split!r} for --gates")
        verdicts = {k: gate_verdict(g, k) for k in ("A", "B")}
        result["gates"] = {**g, "imitation_gap": result["blind_gap"],
                           **{f"gate_{k}": {name: {"value": v, "target": t, "met": bool(ok)}
                                            for name, (v, t, ok) in vk.items()} for k, vk in verdicts.items()}}
    if args.oracle:
        from ..policy.oracle import displacement_oracle

        result["oracle"] = displacement_oracle(policy, batch, robot)
    if args.probe:
        from ..policy.oracle import linear_probe

        fit = PolicyDataset(args.data, "train", ck.get("sensor", "tof"))
        rows = torch.randperm(len(fit), generator=torch.Generator().manual_seed(args.seed))[: args.probe]
        result["probe"] = linear_probe(policy, fit[rows.sort().values], batch)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0
