"""Matched false-alarm rates on small hand-made records whose answers are worked out here."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import pytest

from experiments.matched import IN_CLASS, POOLED, matched_rates, operating_point

MARGINS = [0.5, 1.0, 2.0]


def _mod(fa: list[int], first: Sequence[float | None], monitored: float = 3600.0) -> dict[str, Any]:
    return {"fa": fa, "first": first, "monitored": monitored, "peak": 0.0, "after": [0, 0, 0]}


def _free(rid: str, a_fa: list[int], b_fa: list[int], condition: str | None = None) -> dict[str, Any]:
    """A fault-free hour: detector a's and b's false alarms at each factor (module 1; module 2 quiet)."""
    none = [None, None, None]
    rec: dict[str, Any] = {
        "id": rid, "robot": "arm", "diverged": None, "fault": None, "effect": None,
        "detectors": {
            "a": {"modules": {"1": _mod(a_fa, none), "2": _mod([0, 0, 0], none)}},
            "b": {"modules": {"1": _mod(b_fa, none), "2": _mod([0, 0, 0], none)}},
        },
    }  # fmt: skip
    if condition is not None:
        rec["condition"] = condition
    return rec


def _fault(
    rid: str, a_first: Sequence[float | None], b_first: Sequence[float | None], effect: float = 0.1
) -> dict[str, Any]:
    """A fault on module 2 at 10 s (monitored 10 s before it: no hours to speak of)."""
    none = [None, None, None]
    return {
        "id": rid, "robot": "arm", "diverged": None, "effect": effect,
        "fault": {"module": 2, "onset": 10.0, "kind": "step", "size": 0.1},
        "detectors": {
            "a": {"modules": {"1": _mod([0, 0, 0], none, 0.0), "2": _mod([0, 0, 0], a_first, 0.0)}},
            "b": {"modules": {"1": _mod([0, 0, 0], none, 0.0), "2": _mod([0, 0, 0], b_first, 0.0)}},
        },
    }  # fmt: skip


HIT: list[float | None] = [10.1, 10.2, 10.5]
MISS: list[float | None] = [None, None, None]
LOW_ONLY: list[float | None] = [10.1, None, None]  # seen only at the lowest factor
RECORDS = [
    # 2 h fault-free: a raises 5 / 2 / 0 at factors 0.5 / 1 / 2, b 3 / 0 / 0
    _free("f0", [4, 2, 0], [2, 0, 0]),
    _free("f1", [1, 0, 0], [1, 0, 0]),
    # 5 fault runs; b only reaches 0 false alarms at 1.0, a at 2.0
    _fault("r0", HIT, HIT),
    _fault("r1", HIT, LOW_ONLY),
    _fault("r2", LOW_ONLY, HIT),
    _fault("r3", LOW_ONLY, HIT),
    _fault("r4", MISS, MISS),
    _fault("ineffective", HIT, HIT, effect=0.0),  # never bit: not a fault run
    {**_fault("gone", HIT, HIT), "diverged": "the plant diverged"},
]


@pytest.mark.parametrize(
    ("fa", "hours", "target", "expected"),
    [
        ([5, 2, 0], 2.0, 0.0, 2),
        ([5, 2, 0], 2.0, 1.0, 1),  # 2 in 2 h is 1 per hour: met
        ([5, 2, 0], 2.0, 2.5, 0),
        ([5, 2, 1], 2.0, 0.0, None),  # even the largest factor alarms
    ],
)
def test_operating_point_is_the_smallest_factor_meeting_the_rate(
    fa: list[int], hours: float, target: float, expected: int | None
) -> None:
    assert operating_point(fa, hours, target) == expected


def test_detectors_are_compared_at_the_same_rate_on_the_same_runs() -> None:
    out = matched_rates(RECORDS, MARGINS, [0.0, 1.0])
    cell = out["arm"][IN_CLASS]
    assert cell["hours"] == {"a": pytest.approx(2.0), "b": pytest.approx(2.0)}
    zero, one = cell["points"]
    # at 0 per hour: a at factor 2 sees r0, r1 (2 of 5); b at factor 1 sees r0, r2, r3 (3 of 5)
    a, b = zero["detectors"]["a"], zero["detectors"]["b"]
    assert (a["margin"], a["false_alarms"], a["detected"], a["fault_runs"]) == (2.0, 0, 2, 5)
    assert (b["margin"], b["false_alarms"], b["detected"], b["fault_runs"]) == (1.0, 0, 3, 5)
    # 0 in 2 h: the rate is below -ln(0.05) / 2 per hour at 95 %
    assert a["false_alarms_per_hour_upper"] == pytest.approx(-math.log(0.05) / 2.0, rel=1e-6)
    lo, hi = b["detection_interval"]
    assert lo < 0.6 < hi
    # discordant: a alone on r1, b alone on r2 and r3 -> p = 2 P(X <= 1 | 3, 1/2) = 1
    (pair,) = zero["pairs"]
    assert (pair["a"], pair["b"], pair["runs"], pair["a_only"], pair["b_only"]) == ("a", "b", 5, 1, 2)
    assert pair["p"] == pytest.approx(1.0)
    # at 1 per hour: a at factor 1 (2 in 2 h) sees r0, r1; b at 0.5 (3 in 2 h is 1.5: no) stays at 1.0
    assert one["detectors"]["a"]["margin"] == 1.0
    assert one["detectors"]["b"]["margin"] == 1.0


def test_a_detector_that_never_meets_the_rate_has_no_point_and_no_pair() -> None:
    records = [_free("f0", [1, 1, 1], [0, 0, 0]), _fault("r0", HIT, HIT)]
    (point,) = matched_rates(records, MARGINS, [0.0])["arm"][IN_CLASS]["points"]
    assert point["detectors"]["a"] is None
    assert point["detectors"]["b"]["detected"] == 1
    assert point["pairs"] == []


def test_conditions_are_kept_apart() -> None:
    records = [_free("f0", [0, 0, 0], [0, 0, 0], "lugre"), _free("f1", [3, 3, 3], [0, 0, 0])]
    out = matched_rates(records, MARGINS, [0.0])["arm"]
    assert set(out) == {"lugre", IN_CLASS, POOLED}
    assert out["lugre"]["points"][0]["detectors"]["a"]["margin"] == 0.5
    assert out[IN_CLASS]["points"][0]["detectors"]["a"] is None


def test_conditions_are_pooled_too_where_there_are_several() -> None:
    # a: 1 false alarm in each of two conditions' hours; b: 2 in lugre's only
    records = [_free("f0", [1, 1, 0], [2, 2, 0], "lugre"), _free("f1", [1, 1, 0], [0, 0, 0], "thermal")]
    out = matched_rates(records, MARGINS, [1.0])["arm"]
    pooled = out[POOLED]
    assert pooled["hours"] == {"a": pytest.approx(2.0), "b": pytest.approx(2.0)}
    (point,) = pooled["points"]
    # pooled, 2 in 2 h meets 1 per hour at factor 0.5 for both; lugre alone, b's 2 in 1 h does not until 2.0
    assert point["detectors"]["a"]["margin"] == 0.5 and point["detectors"]["b"]["margin"] == 0.5
    assert out["lugre"]["points"][0]["detectors"]["b"]["margin"] == 2.0
    # one condition: no pooled cell repeating it
    assert set(matched_rates(RECORDS, MARGINS, [0.0])["arm"]) == {IN_CLASS}


def test_a_fault_before_the_detectors_t_c_is_not_its_fault_run() -> None:
    early = _fault("early", HIT, HIT)
    early["detectors"]["a"]["onset_before_t_c"] = True  # a still converging at the onset; b watching
    cell = matched_rates([*RECORDS, early], MARGINS, [0.0])["arm"][IN_CLASS]
    a, b = cell["points"][0]["detectors"]["a"], cell["points"][0]["detectors"]["b"]
    assert (a["fault_runs"], b["fault_runs"]) == (5, 6)
    # and the pair is tested on the runs both watched
    assert cell["points"][0]["pairs"][0]["runs"] == 5


def test_each_condition_has_its_roc() -> None:
    cell = matched_rates(RECORDS, MARGINS, [0.0])["arm"][IN_CLASS]
    # a: 5 / 2 / 0 false alarms in 2 h; r0 at every factor, r1 up to 2, r2 and r3 at 0.5 only, r4 never
    a = cell["roc"]["a"]
    assert [p["margin"] for p in a] == list(MARGINS)
    assert [p["false_alarms_per_hour"] for p in a] == pytest.approx([2.5, 1.0, 0.0])
    assert [p["detection_rate"] for p in a] == pytest.approx([0.8, 0.4, 0.4])
