"""The ``armor-train`` command line (workstation jobs: datagen, train, export, eval, ...).

Same conventions as ``armor``: each subcommand is a module under ``armor_train.commands``
listed in :data:`COMMAND_MODULES`; exit codes 0 ok, 1 failed, 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import sys

from armor_runtime import cli
from armor_runtime.core import startup

from . import __version__

COMMAND_MODULES: tuple[str, ...] = (
    "armor_train.commands.eval",
    "armor_train.commands.train",
    "armor_train.commands.export",
    "armor_train.commands.measure",
    "armor_train.commands.card",
    "armor_train.commands.datagen",
    "armor_train.commands.coverage",
    "armor_train.commands.stats",
    "armor_train.commands.view",
)


def build_parser():
    return cli.build_parser("armor-train", "ARMOR workstation jobs: simulated data, policy training, export, "
                            "evaluation.", __version__, COMMAND_MODULES)


def main(argv: list[str] | None = None) -> int:
    startup.guard("armor-train")  # before torch, mujoco and the rest load (armor_runtime.core.startup)
    return cli.dispatch(build_parser(), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
