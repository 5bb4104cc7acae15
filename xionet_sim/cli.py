"""The ``xionet-sim`` command: a thin parser that composes the subcommands.

Each subcommand lives in ``xionet_sim/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``func(args) -> int``.

The error boundary (:func:`main`): what a user can cause is printed on one line naming the
file (and field) and exits 2: :class:`~xionet_sim.errors.XIONetSimError`, ``OSError``
(a read-only ``--out``, a full disk), ``UnicodeDecodeError`` (a file that is not UTF-8).
``--debug`` prints the traceback as well. Anything else is a bug and keeps its traceback.
Signals follow :mod:`xionet_sim.lifecycle`: Ctrl-C exits 130, SIGTERM/SIGHUP 128 + signal,
after clean-up; a second one during clean-up exits at once.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from . import __version__, lifecycle
from .errors import XIONetSimError

COMMAND_MODULES = (
    "data",
    "generate",
    "realism",
    "models",
    "train",
    "bench",
    "online",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="xionet-sim",
        description="Simulate and read IMU datasets, train X-IONet and baselines, run EKF benchmarks.",
    )
    parser.add_argument("--version", action="version", version=f"xionet-sim {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (before its one-line message)")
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
    except (XIONetSimError, OSError, UnicodeDecodeError) as exc:
        if args.debug:
            traceback.print_exc()
        print(f"xionet-sim {args.command}: error: {describe_error(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.debug:
            traceback.print_exc()
        print(f"xionet-sim {args.command}: interrupted", file=sys.stderr)
        return 130
    except lifecycle.Terminated as exc:
        if args.debug:
            traceback.print_exc()
        print(f"xionet-sim {args.command}: {exc}", file=sys.stderr)
        return 128 + exc.signum


def describe_error(exc: BaseException) -> str:
    """One line for an error the user caused: the file first where the exception knows it."""
    if isinstance(exc, XIONetSimError):
        text = str(exc)
    elif isinstance(exc, UnicodeDecodeError):
        text = f"a file is not {exc.encoding} text (byte {exc.start}: {exc.reason}); pass a text file in UTF-8"
    elif isinstance(exc, OSError):
        names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
        reason = exc.strerror or str(exc) or type(exc).__name__
        text = f"{' -> '.join(names)}: {reason}" if names else reason
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())  # one line, whatever the message held


if __name__ == "__main__":
    sys.exit(main())
