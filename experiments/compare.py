"""Two studies side by side: the in-class study beside the one outside the model's class (docs/evaluation.md).

Per robot, one row per condition: the in-class study's (its plant computes friction with the model's own law),
then each of the outside study's and their pool; per detector, at its calibrated threshold, the false alarms per
hour with their 95 % upper bound (:func:`~experiments.intervals.poisson_upper`) and the share of fault runs
detected. A detector one study lacks is a dash. Only the studies' ``results.json`` are read::

    python -m experiments.compare docs/evaluation/results.json.gz docs/evaluation/outside/results.json.gz
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .intervals import poisson_upper
from .matched import POOLED

__all__ = ["main", "read_results", "side_by_side"]

# the calibrated threshold among the ROC's factors
_CALIBRATED = 1.0


def read_results(path: str | Path) -> dict[str, Any]:
    """A study's ``results.json``, gzipped or not."""
    p = Path(path)
    raw = gzip.decompress(p.read_bytes()) if p.suffix == ".gz" else p.read_bytes()
    out: dict[str, Any] = json.loads(raw)
    return out


def _cell(false_alarms: int, hours: float, detection: float | None) -> str:
    if hours <= 0.0:
        return "-"
    rate = false_alarms / hours
    found = "-" if detection is None else f"{100 * detection:.1f} %"
    return f"{rate:.2f} / h (< {poisson_upper(false_alarms, hours):.2f}); {found}"


def _in_class(figures: dict[str, Any]) -> str:
    return _cell(int(figures["false_alarms"]), float(figures["monitored_hours"]), figures.get("detection_rate"))


def _outside(matched: dict[str, Any], name: str) -> str:
    hours = float(matched["hours"].get(name, 0.0))
    point = next((p for p in matched["roc"].get(name, []) if p["margin"] == _CALIBRATED), None)
    if point is None:
        return "-"
    # the ROC keeps rates: back to a count over the hours it was counted on
    return _cell(round(point["false_alarms_per_hour"] * hours), hours, point["detection_rate"])


def side_by_side(in_class: dict[str, Any], outside: dict[str, Any]) -> str:
    """The Markdown tables, one per robot the outside study has."""
    lines: list[str] = []
    for robot, by_condition in outside["matched"].items():
        names = list(outside["study"]["candidates"])
        names += [n for n in (in_class.get("figures", {}).get(robot) or {}) if n not in names]
        lines += [
            f"**{robot}**: false alarms per hour (95 % upper bound); share of fault runs detected, at each detector's "
            "calibrated threshold",
            "",
            "| condition | " + " | ".join(names) + " |",
            "|---|" + "---|" * len(names),
        ]
        own = (in_class.get("figures") or {}).get(robot)
        if own:
            cells = [_in_class(own[n]) if n in own else "-" for n in names]
            lines.append("| in class (default study) | " + " | ".join(cells) + " |")
        ordered = [c for c in by_condition if c != POOLED] + ([POOLED] if POOLED in by_condition else [])
        for condition in ordered:
            m = by_condition[condition]
            lines.append(f"| {condition} | " + " | ".join(_outside(m, n) for n in names) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.compare", description=__doc__.split("\n")[0])
    p.add_argument("in_class", help="the in-class study's results.json (or .json.gz)")
    p.add_argument("outside", help="the outside study's results.json (or .json.gz)")
    args = p.parse_args(argv)
    try:
        text = side_by_side(read_results(args.in_class), read_results(args.outside))
    except (OSError, ValueError, KeyError) as exc:
        print(f"compare: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
