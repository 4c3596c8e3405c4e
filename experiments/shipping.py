"""Which detector ships per robot: the rule of issue 21, item 3, on a study's run records.

A per-module detector (one an agent can run) ships only if, at its calibrated threshold (the factor 1 of the
study's grid: the threshold the shipped file holds; choosing another factor on the report's runs would tune on
the test data):

- the 95 % upper bound on its false alarms per hour (:func:`~experiments.intervals.poisson_upper`) is at most
  :data:`POOLED_LIMIT` over all conditions together and at most :data:`CONDITION_LIMIT` in each condition;
- it missed no fault whose effect was at least the smallest step its threshold lets through, in any condition;
- its diagnosis meets issue 11's targets (:data:`DIAGNOSIS_TARGETS`, on the faults above that step): the kind
  right in at least 95 %, the step-like onsets' p95 error at most 20 ms, the size's p95 error at most 20 %,
  every faulty module primary and every other module's flag consequential.

Detectors are ranked: those that meet every criterion first, then by how many criteria they miss, then by their
detection over all conditions at the matched rate :data:`POOLED_LIMIT` (:mod:`experiments.matched`), then by
their pooled false alarms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from .diagnosis import aggregate_diagnosis
from .intervals import poisson_upper
from .matched import POOLED, condition_of
from .metrics import aggregate

__all__ = ["CONDITION_LIMIT", "DIAGNOSIS_TARGETS", "POOLED_LIMIT", "ship_decision"]

POOLED_LIMIT = 0.5  # [false alarms / h] the 95 % upper bound over all conditions
CONDITION_LIMIT = 1.5  # [false alarms / h] the 95 % upper bound in each condition
DIAGNOSIS_TARGETS = {"kind_right": 0.95, "onset_p95": 0.020, "size_p95": 0.20}


def ship_decision(
    records: Sequence[dict[str, Any]],
    margins: Sequence[float],
    ids: dict[str, list[int]],
    per_module: Sequence[str],
    matched: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Per robot: each per-module detector's checks and the ranking (see the module's docstring).

    Args:
        records: the study's run records.
        margins: the study's threshold factors (1 among them).
        ids: each robot's module ids.
        per_module: the candidates an agent can run alone (others get no row).
        matched: :func:`~experiments.matched.matched_rates`' output, for the ranking's detection at the pooled
            limit (none: that key is left out).

    Returns:
        ``{robot: {"detectors": {name: {"checks": {...}, "misses": [...], "meets": bool}}, "ranking": [...],
        "ships": name or None}}``: ``ships`` the first of the ranking if it meets every criterion.
    """
    robots = sorted({r["robot"] for r in records})
    out: dict[str, Any] = {}
    for robot in robots:
        mine = [r for r in records if r["robot"] == robot]
        conditions = sorted({condition_of(r) for r in mine})
        pooled = aggregate(mine, margins, ids)[robot]
        by_condition = {
            c: aggregate([r for r in mine if condition_of(r) == c], margins, ids)[robot] for c in conditions
        }
        diagnosis = aggregate_diagnosis(mine).get(robot, {})
        rows: dict[str, Any] = {}
        for name in sorted(n for n in pooled if n in per_module):
            checks = _checks(name, pooled, by_condition, diagnosis.get(name))
            misses = [k for k, c in checks.items() if not c["met"]]
            row: dict[str, Any] = {"checks": checks, "misses": misses, "meets": not misses}
            point = _matched_point(matched, robot, name, len(conditions))
            if point is not None:
                row["detection_at_pooled_limit"] = point
            rows[name] = row
        ranking = sorted(
            rows,
            key=lambda n: (
                len(rows[n]["misses"]),
                -((rows[n].get("detection_at_pooled_limit") or {}).get("detection_rate") or 0.0),
                rows[n]["checks"]["false_alarms_pooled"]["upper"],
                n,
            ),
        )
        best = ranking[0] if ranking else None
        out[robot] = {
            "conditions": conditions,
            "detectors": rows,
            "ranking": ranking,
            "ships": best if best is not None and rows[best]["meets"] else None,
        }
    return out


def _checks(
    name: str, pooled: dict[str, Any], by_condition: dict[str, dict[str, Any]], diagnosis: dict[str, Any] | None
) -> dict[str, dict[str, Any]]:
    p = pooled[name]
    checks: dict[str, dict[str, Any]] = {}
    upper = poisson_upper(p["false_alarms"], max(p["monitored_hours"], 1e-12))
    checks["false_alarms_pooled"] = {
        "false_alarms": p["false_alarms"],
        "hours": p["monitored_hours"],
        "upper": upper,
        "limit": POOLED_LIMIT,
        "met": upper <= POOLED_LIMIT,
    }
    worst: tuple[float, str] = (-math.inf, "")
    missed: dict[str, int] = {}
    for c, figs in by_condition.items():
        f = figs.get(name)
        if f is None:
            continue
        u = poisson_upper(f["false_alarms"], max(f["monitored_hours"], 1e-12))
        worst = max(worst, (u, c))
        if f["above_min_step"]["missed"]:
            missed[c] = f["above_min_step"]["missed"]
    checks["false_alarms_each_condition"] = {
        "upper": worst[0],
        "worst": worst[1],
        "limit": CONDITION_LIMIT,
        "met": worst[0] <= CONDITION_LIMIT,
    }
    checks["no_miss_above_min_step"] = {"missed": missed, "met": not missed}
    d = diagnosis or {}
    kind = d.get("kind_accuracy_above_min_step")
    onset = (d.get("onset_error_step_like_above_min_step") or {}).get("p95")
    size = (d.get("size_error_above_min_step") or {}).get("p95")
    faulty = (d.get("faulty") or {}).get("all", {})
    neighbours = (d.get("neighbours") or {}).get("all", {})
    t = DIAGNOSIS_TARGETS
    # a figure with no fault behind it (none above the step) is no evidence: the target is not met
    checks["kind_right"] = {
        "value": kind,
        "limit": t["kind_right"],
        "met": kind is not None and kind >= t["kind_right"],
    }
    checks["onset_p95"] = {
        "value": onset,
        "limit": t["onset_p95"],
        "met": onset is not None and onset <= t["onset_p95"],
    }
    checks["size_p95"] = {"value": size, "limit": t["size_p95"], "met": size is not None and size <= t["size_p95"]}
    checks["faulty_primary"] = {
        "primary": faulty.get("primary", 0),
        "consequential": faulty.get("consequential", 0),
        "met": faulty.get("consequential", 0) == 0,
    }
    checks["neighbours_consequential"] = {
        "primary": neighbours.get("primary", 0),
        "consequential": neighbours.get("consequential", 0),
        "met": neighbours.get("primary", 0) == 0,
    }
    return checks


def _matched_point(matched: dict[str, Any] | None, robot: str, name: str, conditions: int) -> dict[str, Any] | None:
    """The detector's matched point at the pooled limit, over all conditions (the one condition where there is one)."""
    if not matched or robot not in matched:
        return None
    cells = matched[robot]
    cell = cells.get(POOLED) if conditions > 1 else next(iter(cells.values()), None)
    if cell is None:
        return None
    for point in cell["points"]:
        if point["target"] == POOLED_LIMIT:
            got: dict[str, Any] | None = point["detectors"].get(name)
            return got
    return None
