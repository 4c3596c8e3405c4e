"""The ``mrr`` command: one entry point, a subcommand per job, ``--help`` on each.

The commands live in their groups (:mod:`.offline`, :mod:`.commissioning`, :mod:`.simulation`, :mod:`.services`,
:mod:`.views`, :mod:`.ros2`, :mod:`.recordings`, :mod:`.queries`, :mod:`.deployment`), each
registering its own subparsers; this module keeps the registry and the mapping from errors to exit
statuses:

- 0: success;
- 1: a failure of the run (a service that did not answer, an unreachable router, a diverged
  plant, a file system error);
- 2: bad arguments, configuration or input (the message names the value and where it is);
- 130: interrupted.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mrr_contract.errors import MrrError, NoAnswerError, PlantDivergedError
from mrr_contract.zenoh_session import RouterUnreachableError

from . import commissioning, deployment, offline, queries, recordings, ros2, services, simulation, views

__all__ = ["build_parser", "main"]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

# each group adds its commands, in the order `mrr --help` lists them
GROUPS = (offline, commissioning, simulation, services, views, ros2, recordings, queries, deployment)
# errors of the run, not of what the user gave
FAILURES = (NoAnswerError, RouterUnreachableError, PlantDivergedError, OSError)


def build_parser() -> argparse.ArgumentParser:
    """The ``mrr`` argument parser (exposed for tests and docs)."""
    parser = argparse.ArgumentParser(
        prog="mrr",
        description="Model-based fault detection for modular and reconfigurable robots with joint torque sensing.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``mrr``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        status: int = args.func(args)
        return status
    except FAILURES as exc:
        print(f"mrr {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except MrrError as exc:
        # configuration, log, argument and refused-request errors: the message names the value and where
        print(f"mrr {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"mrr {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
