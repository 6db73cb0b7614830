"""``armor-train train``: train the policy on a generated dataset (CPU, one GPU, or torchrun)."""

from __future__ import annotations

import argparse
import json
import os

from armor_runtime.commands.common import example
from armor_runtime.core.errors import InputError

from ..policy.configuration_act import PRESETS


def register(sub) -> None:
    p = sub.add_parser(
        "train", help="train the ACT-style policy on a dataset",
        description="Train the policy (L1 + beta*KL, AdamW). Writes OUT/last.pt, OUT/best.pt (lowest validation "
                    "L1 with z = 0), OUT/log.csv (losses, KL, blind-ablation gap, candidate spread per validation), "
                    "OUT/curves.png and OUT/config.json. SIGTERM or Ctrl-C saves OUT/last.pt; --resume continues. "
                    "Several GPUs: launch the same command with "
                    "'torchrun --nproc-per-node G -m armor_train.cli train ...'.",
        epilog=example("armor-train train build/data --out build/policy --config small --max-minutes 25"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("data", help="dataset directory (shard-*.h5 from 'armor-train datagen')")
    p.add_argument("--out", required=True, help="output directory for checkpoints and the log")
    p.add_argument("--config", default="small", choices=sorted(PRESETS), help="model preset (default small)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, VALUE as JSON (e.g. --set layout='\"shared\"' --set kl_weight=1)")
    p.add_argument("--sensor", choices=("tof", "exo"), default="tof", help="egocentric ToF or exocentric images")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many optimiser steps")
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this much wall time")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-every", type=int, default=None, metavar="STEPS",
                   help="validate and log every STEPS steps and at the end, instead of at each epoch's end "
                        "(last.pt is saved at each epoch's end either way)")
    p.add_argument("--measure-obs", type=int, default=32, metavar="N",
                   help="validation observations for the candidate-diversity measure (default 32)")
    p.add_argument("--val-samples", type=int, default=512, metavar="N",
                   help="validate on the first N rows of the val split (default 512; 0: all)")
    p.add_argument("--train-samples", type=int, default=None, metavar="N",
                   help="train on the first N samples of the train split only (small-data and overfit checks)")
    p.add_argument("--constellation", default=None, metavar="TOML",
                   help="constellation the data were made with (default: the shipped ToF or exo one)")
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu, cuda, cuda:1, ...")
    p.add_argument("--threads", type=int, default=None,
                   help="CPU threads for torch (default: torch's choice; 1 avoids oversubscription on busy CPUs)")
    p.add_argument("--no-amp", action="store_true", help="disable bfloat16 autocast on GPU")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--init", default=None, metavar="CHECKPOINT",
                   help="warm start from a training checkpoint (e.g. a shipped one, "
                        "training/armor_train/models/*.ckpt.pt) on this run's data; its history continues")
    p.add_argument("--follow", action="store_true",
                   help="DATA is being written by a datagen: start on its finished shards and take up each "
                        "new one as it completes (at epoch ends; validation stays on the first shards)")
    p.add_argument("--gate-rows", type=int, default=128, metavar="N",
                   help="validation avoidance rows for the gate figures at each validation (MuJoCo collisions, "
                        "runtime admission, progress; docs/policy.md); 0: off (default 128)")
    p.add_argument("--pretrained-backbone", default=None, metavar="PT",
                   help="torchvision ResNet-18 state_dict (.pth); first conv averaged from RGB")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def parse_overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value  # a bare word is a string: --set layout=shared
    return out


def run(args) -> int:
    import torch

    from ..policy.train import Stopped, TrainOptions, train

    if args.gate_rows < 0:
        raise InputError(f"--gate-rows {args.gate_rows}: must be >= 0")
    if args.threads is not None:
        if args.threads < 1:
            raise InputError(f"--threads {args.threads}: must be at least 1")
        torch.set_num_threads(args.threads)
    opts = TrainOptions(
        data=args.data, out=args.out, config=args.config, overrides=parse_overrides(args.set), sensor=args.sensor,
        epochs=args.epochs, max_steps=args.max_steps, max_minutes=args.max_minutes, val_every=args.val_every,
        measure_obs=args.measure_obs, train_samples=args.train_samples,
        val_samples=args.val_samples or None, seed=args.seed,
        constellation=args.constellation, device=args.device, amp=not args.no_amp, resume=args.resume,
        init=args.init, gate_rows=args.gate_rows, follow=args.follow,
        pretrained_backbone=args.pretrained_backbone, progress=not args.quiet,
    )
    try:
        result = train(opts)
    except Stopped as e:
        print(e)
        return 143  # 128 + SIGTERM, after a clean save
    if os.environ.get("RANK", "0") != "0":  # under torchrun only rank 0 reports
        return 0
    print(f"trained: {result.get('step', 0)} steps; best {result['best']}, last {result['last']}, log {result['log']}")
    return 0
