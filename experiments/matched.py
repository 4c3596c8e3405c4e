"""Detectors compared at the same false-alarm rate, not each at its own calibrated threshold.

Each detector's threshold is scaled by the study's factors ``m`` (:mod:`experiments.metrics`); at a target
rate ``r`` [false alarms per hour] a detector's operating point is the smallest factor whose false alarms
over the monitored hours are at most ``r``. At that point: its false alarms with their 95 % upper bound
(:func:`~experiments.intervals.poisson_upper`), its detection over the fault runs with the exact interval
(:func:`~experiments.intervals.clopper_pearson`), and for every pair of detectors McNemar's exact test on
the same fault runs (:func:`~experiments.intervals.mcnemar_exact`): which runs one saw and the other missed.

Records are grouped by robot and, where a record names one, its realism condition; a robot with more than
one condition gets them pooled too (:data:`POOLED`: their hours and fault runs together).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from mrr_contract.study import POOLED_CONDITION

from .intervals import clopper_pearson, mcnemar_exact, poisson_upper

__all__ = ["IN_CLASS", "POOLED", "condition_of", "matched_rates", "operating_point"]

IN_CLASS = "in class"  # the condition of a record that names none
POOLED = POOLED_CONDITION  # a robot's conditions together (when it has more than one)
_EFFECT = 1e-6  # [Nm] a fault whose effect is below this never bit (metrics.aggregate counts it apart)


def condition_of(rec: dict[str, Any]) -> str:
    """A run record's realism condition (:data:`IN_CLASS` for a record that names none)."""
    return str(rec.get("condition") or IN_CLASS)


def operating_point(false_alarms: Sequence[int], hours: float, target: float) -> int | None:
    """The smallest factor index whose rate ``false_alarms[g] / hours`` is at most ``target`` [1/h].

    Args:
        false_alarms: false alarms at each factor, the factors increasing.
        hours: the monitored hours they were counted over (> 0).
        target: the rate to match [false alarms per hour].

    Returns:
        The index, or ``None`` when even the largest factor raises more.
    """
    for g, fa in enumerate(false_alarms):
        if fa <= target * hours:
            return g
    return None


@dataclass
class _Lane:
    """One detector on one robot and condition, over its runs."""

    margins: int
    hours: float = 0.0
    fa: list[int] = field(init=False)
    hits: dict[str, list[bool]] = field(default_factory=dict)  # fault run id -> detected at each factor

    def __post_init__(self) -> None:
        self.fa = [0] * self.margins


def _lanes(records: Sequence[dict[str, Any]], G: int) -> dict[tuple[str, str], dict[str, _Lane]]:
    out: dict[tuple[str, str], dict[str, _Lane]] = {}
    for rec in records:
        if rec.get("diverged") or rec.get("second") is not None:
            continue  # two-fault runs: as metrics.aggregate
        keys = [(rec["robot"], condition_of(rec)), (rec["robot"], POOLED)]
        fault = rec.get("fault")
        bites = fault is not None and rec.get("effect") is not None and rec["effect"] > _EFFECT
        for key, (name, det) in itertools.product(keys, rec["detectors"].items()):
            lane = out.setdefault(key, {}).setdefault(name, _Lane(G))
            mods = det["modules"]
            for m in mods.values():
                for g in range(G):
                    lane.fa[g] += int(m["fa"][g])
            # the robot's monitored hours: the span every module was watched (as metrics.aggregate)
            lane.hours += min(m["monitored"] for m in mods.values()) / 3600.0
            # as metrics.aggregate: a fault before its module's t_c is counted apart
            if bites and fault is not None and not det.get("onset_before_t_c"):
                first = mods[str(fault["module"])]["first"]
                lane.hits[str(rec["id"])] = [first[g] is not None for g in range(G)]
    return out


def matched_rates(
    records: Sequence[dict[str, Any]],
    margins: Sequence[float],
    targets: Sequence[float],
    confidence: float = 0.95,
) -> dict[str, dict[str, Any]]:
    """Per robot and condition, each detector's operating point at each target rate, and paired tests.

    Args:
        records: the study's run records (:mod:`experiments.study`), optionally with a ``condition``.
        margins: the factors the records were scored at, increasing.
        targets: false-alarm rates to match [1/h], e.g. ``[0, 0.5, 1.5]``.
        confidence: of the bounds and intervals.

    Returns:
        ``{robot: {condition: {"hours": {detector: h}, "points": [...], "roc": {detector: [...]}}}}`` (with
        :data:`POOLED` for a robot of several conditions; ``roc``: every factor's rate and detection), one point
        per target: per
        detector the factor, false alarms, rate and its upper bound, detections over fault runs and their
        interval (``None`` where no factor meets the target), and ``pairs``: McNemar's test of each two
        detectors that both have a point, on their common fault runs.
    """
    G = len(margins)
    out: dict[str, dict[str, Any]] = {}
    grouped = _lanes(records, G)
    named: dict[str, int] = {}
    for robot, condition in grouped:
        named[robot] = named.get(robot, 0) + (condition != POOLED)
    for (robot, condition), lanes in sorted(grouped.items()):
        if condition == POOLED and named[robot] < 2:
            continue  # one condition: the pooled cell would repeat it
        points = []
        for target in targets:
            at: dict[str, Any] = {}
            chosen: dict[str, int] = {}
            for name, lane in sorted(lanes.items()):
                hours = max(lane.hours, 1e-12)
                g = operating_point(lane.fa, hours, target)
                if g is None:
                    at[name] = None
                    continue
                chosen[name] = g
                runs = len(lane.hits)
                seen = sum(hits[g] for hits in lane.hits.values())
                at[name] = {
                    "margin": margins[g],
                    "false_alarms": lane.fa[g],
                    "false_alarms_per_hour": lane.fa[g] / hours,
                    "false_alarms_per_hour_upper": poisson_upper(lane.fa[g], hours, confidence),
                    "fault_runs": runs,
                    "detected": seen,
                    "detection_rate": seen / runs if runs else None,
                    "detection_interval": list(clopper_pearson(seen, runs, confidence)) if runs else None,
                }
            pairs = []
            for a, b in itertools.combinations(sorted(chosen), 2):
                ha, hb = lanes[a].hits, lanes[b].hits
                common = sorted(set(ha) & set(hb))
                only_a = sum(ha[r][chosen[a]] and not hb[r][chosen[b]] for r in common)
                only_b = sum(hb[r][chosen[b]] and not ha[r][chosen[a]] for r in common)
                pairs.append(
                    {"a": a, "b": b, "runs": len(common), "a_only": only_a, "b_only": only_b,
                     "p": mcnemar_exact(only_a, only_b)}
                )  # fmt: skip
            points.append({"target": target, "detectors": at, "pairs": pairs})
        out.setdefault(robot, {})[condition] = {
            "hours": {name: lane.hours for name, lane in sorted(lanes.items())},
            "points": points,
            # the ROC of this condition: every factor's false alarms per hour and detection, per detector
            "roc": {
                name: [
                    {
                        "margin": margins[g],
                        "false_alarms_per_hour": lane.fa[g] / max(lane.hours, 1e-12),
                        "detection_rate": sum(h[g] for h in lane.hits.values()) / len(lane.hits) if lane.hits else None,
                    }
                    for g in range(G)
                ]
                for name, lane in sorted(lanes.items())
            },
        }
    return out
