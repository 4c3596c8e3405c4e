"""What every command group shares: argument types that validate, the robot and query options, output.

Each validator is an argparse ``type``: a bad value is refused while parsing, with the option,
the value and what is allowed (``mrr detect: error: argument --out: 'out' is a folder; give a
file path``), and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
import sys
import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mrr_contract.errors import MrrError
from mrr_contract.zenoh_session import add_zenoh_arguments

if TYPE_CHECKING:  # the configuration layer (pydantic) loads when a command needs it, not to parse
    from mrr_contract.config import RobotConfig

__all__ = [
    "UsageError",
    "above_one",
    "additive_fault",
    "at_least_one",
    "count",
    "finite",
    "fraction",
    "jobs",
    "key_name",
    "load_robot",
    "module_id",
    "module_ids",
    "module_set",
    "nonnegative",
    "nonnegative_int",
    "out_dir",
    "out_file",
    "positive",
    "print_table",
    "progress",
    "query_args",
    "robot_args",
    "scale4",
    "spread",
    "warn_about",
]

Progress = Callable[[str], None]


class UsageError(MrrError):
    """A command-line value that cannot be used (exit status 2)."""


# ---------------------------------------------------------------- numbers
def _number(text: str, ok: Callable[[float], bool], allowed: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not ok(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: must be {allowed}")
    return v


def finite(text: str) -> float:
    return _number(text, math.isfinite, "a finite number")


def positive(text: str) -> float:
    return _number(text, lambda v: 0.0 < v < math.inf, "a positive finite number")


def nonnegative(text: str) -> float:
    return _number(text, lambda v: 0.0 <= v < math.inf, "a finite number >= 0")


def above_one(text: str) -> float:
    return _number(text, lambda v: 1.0 < v < math.inf, "a finite number > 1")


def at_least_one(text: str) -> float:
    return _number(text, lambda v: 1.0 <= v < math.inf, "a finite number >= 1")


def fraction(text: str) -> float:
    return _number(text, lambda v: 0.0 < v < 1.0, "between 0 and 1 (exclusive)")


def spread(text: str) -> float:
    return _number(text, lambda v: 0.0 <= v < 1.0, "at least 0 and below 1")


def _integer(text: str, least: int, allowed: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < least:
        raise argparse.ArgumentTypeError(f"{v} is not allowed: must be {allowed}")
    return v


def jobs(text: str) -> int:
    return _integer(text, 0, ">= 1, or 0 for automatic")


def nonnegative_int(text: str) -> int:
    return _integer(text, 0, "an integer >= 0")


def module_id(text: str) -> int:
    return _integer(text, 1, "a module id >= 1")


def count(text: str) -> int:
    return _integer(text, 1, "an integer >= 1")


def scale4(text: str) -> list[float]:
    """``B,FC,FS,FTAU``: four factors of the robot file's friction."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not 4 comma-separated numbers") from None
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"{text!r} has {len(values)} numbers, expected 4")
    return values


def module_ids(text: str) -> list[int]:
    """``1,2,3`` or ``1-7`` -> module ids, each once, in increasing order, as :func:`module_set` reads them
    (``--module`` and ``--expect`` take the same forms); ``""``: none."""
    return module_set(text) if text.strip() else []


def module_set(text: str) -> list[int]:
    """``1-32``, ``1,3,5-7``, ``4``: module ids and ranges of them, each once, in increasing order."""
    ids: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        m = re.fullmatch(r"([0-9]+)(?:-([0-9]+))?", part)
        if m is None or int(m.group(1)) < 1 or (m.group(2) is not None and int(m.group(2)) < int(m.group(1))):
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected module ids >= 1 and ranges of them, e.g. 1, 1-32 or 1,3,5-7 ({part!r} is not one)"
            )
        first, last = int(m.group(1)), int(m.group(2) or m.group(1))
        if last - first >= 100_000:
            raise argparse.ArgumentTypeError(f"{text!r}: {part} is more than 100000 modules")
        ids.extend(range(first, last + 1))
    repeated = sorted({i for i in ids if ids.count(i) > 1}) if len(ids) < 5000 else []
    if repeated:
        raise argparse.ArgumentTypeError(f"{text!r}: module(s) {repeated} given twice")
    return sorted(set(ids))


def key_name(text: str) -> str:
    """A robot name or key prefix: one level of a Zenoh key, letters, digits, ``_`` and ``-``."""
    if not re.fullmatch(r"[A-Za-z0-9_-]+", text):
        raise argparse.ArgumentTypeError(f"{text!r}: use letters, digits, '_' and '-' only")
    return text


def out_file(text: str) -> str:
    """A file to write (not an existing folder)."""
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file path")
    return text


def out_dir(text: str) -> str:
    """A folder to write into (not an existing file)."""
    if Path(text).exists() and not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; give a folder to write into")
    return text


def additive_fault(text: str) -> Any:
    """``KIND:MODULE:ONSET:SIZE[:END]``: an additive fault of the prescribed-motion generator (eq 14)."""
    from sim_bus.prescribed import AdditiveFault

    parts = text.split(":")
    if len(parts) not in (4, 5) or parts[0] not in ("step", "ramp"):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected KIND:MODULE:ONSET:SIZE[:END] with KIND step or ramp (e.g. ramp:1:29:1.0)"
        )
    try:
        module = int(parts[1])
        onset, size = float(parts[2]), float(parts[3])
        end = float(parts[4]) if len(parts) == 5 else None
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: MODULE must be an integer, ONSET, SIZE, END numbers") from None
    return AdditiveFault(module=module, kind=parts[0], onset=onset, size=size, end=end)  # type: ignore[arg-type]


# ---------------------------------------------------------------- option groups
def robot_args(p: argparse.ArgumentParser, default: str = "the paper's two-link robot") -> None:
    """``--robot``, ``--robot-name``, ``--prefix``: which robot, and the keys it lives under."""
    p.add_argument("--robot", metavar="ROBOT.yaml", help=f"robot file (default: {default})")
    p.add_argument("--robot-name", type=key_name, help="robot name in the keys (default: the robot file's name)")
    p.add_argument("--prefix", type=key_name, default="mrr", help="key prefix (default mrr)")


def query_args(p: argparse.ArgumentParser) -> None:
    """The robot options, a query timeout and Zenoh's ``--mode/--connect/--listen/--config``."""
    robot_args(p)
    p.add_argument("--timeout", type=positive, default=3.0, help="query timeout [s]")
    add_zenoh_arguments(p)


def load_robot(args: argparse.Namespace, default: str | None = None) -> RobotConfig:
    """The robot file of ``--robot`` (or ``default``), named as ``--robot-name`` says (the name the keys use)."""
    from mrr_contract.config import default_config_path, load_robot_config

    robot = load_robot_config(args.robot or (default_config_path(default) if default else None))
    if not args.robot_name:
        return robot
    return robot.model_copy(update={"name": args.robot_name})


# ---------------------------------------------------------------- output
def print_table(
    headers: Sequence[str], rows: Sequence[Sequence[Any]], text_last: bool = False, width: int | None = None
) -> None:
    """Columns right-aligned to their widest cell; with ``text_last``, the last column (a message) left-aligned,
    unpadded, and wrapped under itself to ``width`` characters (default: the terminal's, when stdout is one)."""
    cells = [list(headers)] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[j]) for r in cells) for j in range(len(headers))]
    if not text_last:
        for r in cells:
            print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
        return
    if width is None and sys.stdout.isatty():
        width = shutil.get_terminal_size().columns
    indent = sum(widths[:-1]) + 2 * (len(widths) - 1)
    room = width - indent if width is not None else 0
    for r in cells:
        lead = "  ".join(c.rjust(w) for c, w in zip(r[:-1], widths[:-1], strict=True))
        # too narrow a terminal for the leading columns: the message on one line, as a pipe gets it
        lines = textwrap.wrap(r[-1], room) if room >= 20 and len(r[-1]) > room else [r[-1]]
        print(f"{lead}  {lines[0] if lines else ''}".rstrip())
        for more in lines[1:]:
            print(" " * indent + more)


def warn_about(command: str, logs: Sequence[Any]) -> None:
    """Each log's ``warnings`` (an unfinished recording read up to its cut, ...) on stderr, naming its file."""
    for log in logs:
        for warning in getattr(log, "warnings", ()):
            print(f"mrr {command}: warning: {log.path}: {warning}", file=sys.stderr, flush=True)


def progress(quiet: bool) -> Progress | None:
    """Progress lines on stderr, unless ``quiet``."""
    if quiet:
        return None
    return lambda msg: print(msg, file=sys.stderr, flush=True)
