"""The study's diagnosis measures on hand-made flags and records: flag episodes, the truth, the aggregate."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from experiments.diagnosis import aggregate_diagnosis, flag_episodes

T = np.arange(0.0, 10.0, 1e-3)


@pytest.mark.parametrize(
    ("spans", "longest"),
    [
        ([], 0.0),
        ([(1.0, 1.2)], 0.2),
        ([(1.0, 1.2), (1.6, 1.7)], 0.7),  # 0.4 s apart: one episode, 1.0 to 1.7
        ([(1.0, 1.2), (1.8, 1.9)], 0.2),  # 0.6 s apart: two
        ([(1.0, 1.1), (3.0, 3.5)], 0.5),
    ],
)
def test_flag_episodes_join_flags_less_than_the_gap_apart(spans: list[tuple[float, float]], longest: float) -> None:
    flags = np.zeros(T.size, dtype=bool)
    for a, b in spans:
        flags[(T >= a) & (T <= b)] = True
    assert flag_episodes(T, flags) == pytest.approx(longest, abs=2e-3)


def record(
    kind: str, diagnosed: str, onset_error: float, size_error: float, neighbour: dict[str, Any] | None, **kw: Any
) -> dict[str, Any]:
    own = {"detected": 20.1, "kind": diagnosed, "onset_error": onset_error, "size_error": size_error}
    diag = {"1": {**own, "consequential_of": None}}
    if neighbour is not None:
        diag["2"] = neighbour
    return {
        "robot": "r",
        "role": "fault",
        "diverged": None,
        "fault": {"module": 1, "kind": kind, "onset": 20.0, "end": kw.get("end"), "size": 1.0},
        "effect": kw.get("effect", 0.1),
        "payload_events": kw.get("payload", 0),
        "detectors": {"d": {"min_step": {"1": 0.05, "2": 0.05}, "diagnosis": diag}},
    }


def test_the_aggregate_counts_kinds_errors_and_roles_by_group() -> None:
    records = [
        record("bias", "bias", 0.002, 0.01, None),
        record("bias", "ramp", 0.010, 0.30, {"detected": 20.2, "consequential_of": 1}, payload=2),
        record("ramp", "ramp", 0.500, 0.05, {"detected": 25.6, "consequential_of": None}, end=25.5),
        record("free_swing", "free_swing", 0.004, 0.02, None, effect=0.01),  # below the smallest step
        record("bias", "bias", 0.0, 0.0, None, effect=0.0),  # no effect on the actuator: left out
    ]
    d = aggregate_diagnosis(records)["r"]["d"]
    assert d["diagnosed"] == 4 and d["kind_accuracy"] == 0.75
    assert (d["above_min_step"], d["kind_accuracy_above_min_step"]) == (3, pytest.approx(2 / 3))
    assert d["confusion"] == {"free_swing": {"free_swing": 1}, "ramp": {"ramp": 1}, "bias": {"bias": 1, "ramp": 1}}
    # step-like: bias and free-swinging; the ramp's 0.5 s counts only under its own kind
    assert d["onset_error_step_like"]["n"] == 3 and d["onset_error_step_like"]["p50"] == pytest.approx(0.004)
    assert d["onset_error"]["ramp"]["p50"] == pytest.approx(0.5)
    assert d["size_error"]["n"] == 4 and d["size_error_above_min_step"]["n"] == 3
    assert d["onset_error_step_like_above_min_step"]["n"] == 2  # the free swing was below the smallest step
    assert d["faulty"]["all"] == {"primary": 4, "consequential": 0}
    assert d["neighbours"]["all"] == {"primary": 1, "consequential": 1}
    assert d["neighbours"]["ended"] == {"primary": 1, "consequential": 0}  # flagged after the ramp's end
    assert d["neighbours"]["payload"] == {"primary": 0, "consequential": 1}


def _attributed(rid: str, second: int | None, roles: dict[str, int | None]) -> dict[str, Any]:
    """A fault on module 1 (and one on ``second``); ``roles``: each flagged module's ``consequential_of``."""
    diagnosis: dict[str, Any] = {
        m: {"detected": 10.1, "kind": "bias", "consequential_of": of} for m, of in roles.items()
    }
    rec: dict[str, Any] = {
        "id": rid, "robot": "arm", "diverged": None, "effect": 0.1,
        "fault": {"module": 1, "kind": "bias", "onset": 10.0, "end": None, "size": 0.3},
        "detectors": {"d": {"diagnosis": diagnosis}},
    }  # fmt: skip
    if second is not None:
        rec["second"] = {"module": second, "kind": "ramp", "onset": 11.0, "end": None, "size": 0.3}
    return rec


def test_the_attribution_is_scored_against_the_true_faults_single_and_two_apart() -> None:
    from experiments.diagnosis import aggregate_attribution

    records = [
        # one fault: module 1 primary, its neighbour 2 consequential of it: both right
        _attributed("s0", None, {"1": None, "2": 1}),
        # one fault: the neighbour reported primary: wrong (a healthy module blamed)
        _attributed("s1", None, {"1": None, "2": None}),
        # two faults (1 and 3): 3 reported consequential of 1, today's rule's mistake; 2 consequential, right
        _attributed("t0", 3, {"1": None, "2": 1, "3": 1}),
        # two faults, both primary
        _attributed("t1", 3, {"1": None, "3": None}),
        # a module latched by a false alarm before the onset: not attributed, not counted
        {**_attributed("t2", 3, {"1": None, "3": None}), "diverged": None},
    ]
    records[-1]["detectors"]["d"]["diagnosis"]["2"] = {"latched_before": True}
    got = aggregate_attribution(records)["arm"]["d"]
    single, two = got["single"], got["two_faults"]
    assert (single["runs"], single["faulty_flagged"], single["faulty_primary"]) == (2, 2, 2)
    assert (single["consequential"], single["consequential_right"], single["runs_all_right"]) == (1, 1, 1)
    assert single["primary_recall"] == 1.0 and single["consequential_precision"] == 1.0
    assert (two["runs"], two["faulty_flagged"], two["faulty_primary"]) == (3, 6, 5)
    # of the two modules reported consequential, one (3) was faulty
    assert (two["consequential"], two["consequential_right"]) == (2, 1)
    assert two["primary_recall"] == pytest.approx(5 / 6) and two["consequential_precision"] == pytest.approx(0.5)
    assert two["runs_all_right"] == 2
