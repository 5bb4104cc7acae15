"""The ``xionet-sim`` command: a thin parser that composes the subcommands.

Each subcommand lives in ``xionet_sim/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``. Errors that
users can cause are :class:`~xionet_sim.errors.XIONetSimError`: printed on one line, exit 2.
Signals follow :mod:`xionet_sim.lifecycle`: Ctrl-C exits 130, SIGTERM/SIGHUP 128 + signal,
after clean-up; a second one during clean-up exits at once.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__, lifecycle
from .errors import XIONetSimError

COMMAND_MODULES = (
    "data",
    "generate",
    "realism",
    "models",
    "train",
    "bench",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="xionet-sim",
        description="Simulate and read IMU datasets, train X-IONet and baselines, run EKF benchmarks.",
    )
    parser.add_argument("--version", action="version", version=f"xionet-sim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"{__package__}.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__package__}.commands.{name}":
                continue  # a command whose module is not written yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with lifecycle.supervised():
            return int(args.func(args) or 0)
    except XIONetSimError as exc:
        print(f"xionet-sim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"xionet-sim {args.command}: interrupted", file=sys.stderr)
        return 130
    except lifecycle.Terminated as exc:
        print(f"xionet-sim {args.command}: {exc}", file=sys.stderr)
        return 128 + exc.signum


if __name__ == "__main__":
    sys.exit(main())
