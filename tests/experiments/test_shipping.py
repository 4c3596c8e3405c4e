"""The shipping rule of issue 21, item 3, on hand-made run records with known answers."""

from __future__ import annotations

from typing import Any

import pytest

from experiments.intervals import poisson_upper
from experiments.shipping import ship_decision

MARGINS = [0.5, 1.0, 2.0]
IDS = {"arm": [1, 2]}
NONE: list[float | None] = [None, None, None]


def _mods(fa: dict[str, list[int]], first: dict[str, list[float | None]], monitored: float) -> dict[str, Any]:
    return {
        m: {"fa": fa.get(m, [0, 0, 0]), "first": first.get(m, NONE), "after": [0, 0, 0], "peak": 0.5,
            "monitored": monitored}
        for m in ("1", "2")
    }  # fmt: skip


def free(rid: str, condition: str, fa: dict[str, dict[str, list[int]]]) -> dict[str, Any]:
    """An hour fault-free; ``fa``: per detector, per module, false alarms at each factor."""
    return {
        "id": rid, "robot": "arm", "role": "fault_free", "condition": condition, "diverged": None,
        "fault": None, "effect": None,
        "detectors": {name: {"modules": _mods(fa.get(name, {}), {}, 3600.0), "min_step": {"1": 0.1, "2": 0.1}}
                      for name in ("good", "noisy", "blind")},
    }  # fmt: skip


def fault(rid: str, condition: str, missed_by: tuple[str, ...] = ()) -> dict[str, Any]:
    """A bias on module 1 at 10 s, twice the smallest step; seen at 10.1 s and diagnosed right but by ``missed_by``."""
    f = {"kind": "bias", "size": 0.3, "module": 1, "onset": 10.0, "end": None}
    detectors = {}
    for name in ("good", "noisy", "blind"):
        seen = name not in missed_by
        first: dict[str, list[float | None]] = {"1": [10.1, 10.1, 10.2] if seen else NONE}
        det: dict[str, Any] = {"modules": _mods({}, first, 10.0), "min_step": {"1": 0.1, "2": 0.1}}
        if seen:
            det["diagnosis"] = {
                "1": {"detected": 10.1, "kind": "bias", "onset_error": 0.002, "size_error": 0.01,
                      "consequential_of": None}
            }  # fmt: skip
        detectors[name] = det
    return {
        "id": rid, "robot": "arm", "role": "fault", "condition": condition, "diverged": None, "fault": f,
        "effect": 0.2, "detectors": detectors,
    }  # fmt: skip


def study(noisy_in_b: int = 5) -> list[dict[str, Any]]:
    records = []
    for c in ("a", "b"):
        for k in range(10):
            fa = {"noisy": {"2": [noisy_in_b + 1, noisy_in_b, 0]}} if (c == "b" and k == 0) else {}
            records.append(free(f"{c}/free/{k}", c, fa))
        for k in range(4):
            records.append(fault(f"{c}/fault/{k}", c, missed_by=("blind",) if (c == "a" and k == 0) else ()))
    return records


def test_the_detector_that_meets_every_criterion_ships() -> None:
    out = ship_decision(study(), MARGINS, IDS, ["good", "noisy", "blind"])["arm"]
    assert out["conditions"] == ["a", "b"]
    good = out["detectors"]["good"]
    assert good["meets"] and good["misses"] == []
    # 0 false alarms in 20 h (and the fault runs' 80 s before their onsets): below -ln(0.05) / 20 = 0.15 per hour;
    # in each condition's 10 h, 0.30
    hours = 20.0 + 8 * 10.0 / 3600.0
    assert good["checks"]["false_alarms_pooled"]["upper"] == pytest.approx(poisson_upper(0, hours))
    assert good["checks"]["false_alarms_each_condition"]["upper"] == pytest.approx(poisson_upper(0, hours / 2))
    assert out["ships"] == "good" and out["ranking"][0] == "good"


def test_each_criterion_fails_alone() -> None:
    out = ship_decision(study(), MARGINS, IDS, ["good", "noisy", "blind"])["arm"]
    # 5 false alarms in b's 10 h: below 1.5 per hour there (1.05), above 0.5 over the 20 h (0.53)
    noisy = out["detectors"]["noisy"]
    assert noisy["misses"] == ["false_alarms_pooled"]
    assert noisy["checks"]["false_alarms_each_condition"]["worst"] == "b"
    assert noisy["checks"]["false_alarms_each_condition"]["upper"] == pytest.approx(poisson_upper(5, 10.0), rel=1e-2)
    # a fault twice the smallest step missed in condition a (and so its diagnosis has one run fewer, still right)
    blind = out["detectors"]["blind"]
    assert blind["misses"] == ["no_miss_above_min_step"]
    assert blind["checks"]["no_miss_above_min_step"]["missed"] == {"a": 1}
    # one miss each: then the pooled false alarms (no matched rates given)
    assert out["ranking"] == ["good", "blind", "noisy"]


def test_no_detector_ships_when_none_meets_them_all() -> None:
    out = ship_decision(study(noisy_in_b=10), MARGINS, IDS, ["noisy", "blind"])["arm"]
    # 10 in 10 h: 1.70 per hour at 95 % in b, over the condition's limit too
    assert out["detectors"]["noisy"]["misses"] == ["false_alarms_pooled", "false_alarms_each_condition"]
    assert out["ships"] is None and set(out["ranking"]) == {"noisy", "blind"}


def test_a_detector_an_agent_cannot_run_gets_no_row() -> None:
    out = ship_decision(study(), MARGINS, IDS, ["good"])["arm"]
    assert list(out["detectors"]) == ["good"]


def test_a_diagnosis_with_no_fault_above_the_step_is_no_evidence() -> None:
    records = [r for r in study() if r["fault"] is None]
    checks = ship_decision(records, MARGINS, IDS, ["good"])["arm"]["detectors"]["good"]["checks"]
    assert not checks["kind_right"]["met"] and checks["kind_right"]["value"] is None
