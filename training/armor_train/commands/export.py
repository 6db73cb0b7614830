"""``armor-train export``: a checkpoint to the runtime's ONNX model, with metadata and parity."""

from __future__ import annotations

import argparse

from armor_runtime.commands.common import (
    add_constellation_arg,
    add_robot_args,
    example,
    load_robot_and_constellation,
)
from armor_runtime.core.errors import naming
from armor_runtime.sensors.fingerprint import content_hash


def register(sub) -> None:
    p = sub.add_parser(
        "export", help="export a trained policy checkpoint to ONNX",
        description="Export a checkpoint to ONNX (dynamo exporter, opset 18; --legacy: TorchScript, opset 17) "
                    "with a dynamic candidate axis N, check ONNX Runtime against PyTorch for N = 1, 8, 32 "
                    "(max error 1e-4) and refuse a model whose training data were made for another robot or "
                    "constellation than --urdf/--constellation.",
        epilog=example("armor-train export build/policy/best.pt --out host/armor_runtime/models/armor_small.onnx"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("checkpoint", help="best.pt or last.pt from 'armor-train train'")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument("--legacy", action="store_true", help="TorchScript exporter at opset 17")
    p.add_argument("--weights", choices=("fp32", "fp16"), default="fp32",
                   help="fp16: store weights rounded to float16 (half the file, float32 compute)")
    p.add_argument("--no-check-hash", action="store_true", help="do not compare with --urdf/--constellation")
    p.add_argument("--checkpoint-out", default=None, metavar="PT",
                   help="also write the training checkpoint to ship beside the model: fp16 weights with the "
                        "normalisation and kinematics buffers, config, statistics and history, no optimiser "
                        "(what 'armor-train train --init' warm-starts from)")
    p.add_argument("--trained-geometry", nargs=2, metavar=("URDF", "SPHERES"),
                   help="the robot files the training data were made with, when only their collision geometry "
                        "differs from --urdf/--spheres: checked, then the model is stamped for the target robot "
                        "(armor.trained_hash keeps the data's hash)")
    add_robot_args(p)
    add_constellation_arg(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from armor_runtime.robot.model import RobotModel

    from ..policy.export import export, retarget_hash
    from ..policy.train import load_checkpoint

    expected = stamp = None
    if not args.no_check_hash or args.trained_geometry:
        robot, constellation = load_robot_and_constellation(args)
        expected = content_hash(robot, constellation)
        if args.trained_geometry:
            trained = RobotModel.load(*args.trained_geometry)
            stamp = retarget_hash(load_checkpoint(args.checkpoint)[1]["hash"], trained, robot, constellation)
    with naming(args.out):
        r = export(args.checkpoint, args.out, legacy=args.legacy, expected_hash=expected, weights=args.weights,
                   stamp_hash=stamp)
    errs = ", ".join(f"N={n}: {e:.1e}" for n, e in r["parity"].items())
    print(f"wrote {r['path']} ({r['bytes'] / 1e6:.1f} MB); ONNX Runtime vs PyTorch max error {errs}")
    if args.checkpoint_out:
        from ..policy.train import ship_checkpoint

        size = ship_checkpoint(args.checkpoint, args.checkpoint_out)
        print(f"wrote {args.checkpoint_out} ({size / 1e6:.1f} MB): the training checkpoint to warm-start from")
    return 0
