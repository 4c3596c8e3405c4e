"""The soak's accounting: which events count as lost, which as extra, and how memory growth is measured."""

from __future__ import annotations

from typing import Any

import pytest

from benchmarks.soak import Expected, fault_roles, match_events, memory_summary


def ev(kind: str, module: int, stamp: float, detection_time: float | None = None) -> dict[str, Any]:
    return {"kind": kind, "module": module, "stamp": stamp, "detection_time": detection_time}


def test_each_history_event_answers_one_expected_event_and_the_rest_is_extra() -> None:
    expected = [
        Expected("joined", 3, after=100.0, cycle=1),
        Expected("fault", 1, after=0.0, cycle=1, detection_time=35.919),
        Expected("joined", 3, after=140.0, cycle=2),
        Expected("fault", 2, after=0.0, cycle=2, detection_time=75.5),
    ]
    history = [
        ev("joined", 3, 101.0),
        ev("fault", 1, 106.0, 35.919),
        ev("fault", 2, 106.3, 36.253),  # the neighbour, flagged when the fault ended: extra
        ev("joined", 3, 109.0),  # again, after a supervisor restart: extra, not the next cycle's
        ev("joined", 3, 141.0),
    ]
    extra = match_events(expected, history)
    assert [e.found for e in expected] == [True, True, True, False]  # module 2's fault never recorded: lost
    assert extra == [history[2], history[3]]


@pytest.mark.parametrize(
    ("stamp", "found"),
    [(99.96, True), (99.9, False)],  # 50 ms of rounding allowed; an event from before the cause is no answer
)
def test_an_event_stamped_before_its_cause_does_not_count(stamp: float, found: bool) -> None:
    expected = [Expected("left", 3, after=100.0, cycle=1)]
    match_events(expected, [ev("left", 3, stamp)])
    assert expected[0].found is found


def test_a_fault_counts_only_with_its_agents_detection_time() -> None:
    expected = [Expected("fault", 1, after=0.0, cycle=1, detection_time=35.919)]
    match_events(expected, [ev("fault", 1, 106.0, 35.920)])
    assert not expected[0].found


def test_memory_growth_is_measured_over_the_longest_lifetime_after_its_warm_up() -> None:
    rows = []
    for k in range(61):  # 10 min, every 10 s; the supervisor restarted at 400 s (and starts afresh)
        w = 10.0 * k
        life, age = (1, w) if w < 400 else (2, w - 400)
        rows.append({"wall": w, "agent1": 60_000 + k * 10, "supervisor": 40_000 + age * 10, "supervisor@": life})
    mem = {m["process"]: m for m in memory_summary(rows, warmup=60.0)}
    a = mem["agent1"]
    assert a["lifetimes"] == 1 and a["measured_min"] == pytest.approx(9.0)
    assert a["growth_mb_per_h"] == pytest.approx(540 / 1024 / 0.15)  # 540 kB over the 9 min after the warm-up
    s = mem["supervisor"]
    assert s["lifetimes"] == 2 and s["measured_min"] == pytest.approx(5.5)  # lifetime 1: 0-390 s, from 60 s
    assert s["growth_mb_per_h"] == pytest.approx(3300 / 1024 / (5.5 / 60))
    assert s["peak_mb"] == pytest.approx(43_900 / 1024)


def test_a_one_off_step_is_told_from_steady_growth() -> None:
    rows = [{"wall": 10.0 * k, "sim": 100_000 + (20_000 if k >= 30 else 0)} for k in range(61)]
    m = memory_summary(rows, warmup=0.0)[0]
    assert m["largest_step_mb"] == pytest.approx(20_000 / 1024) and m["largest_step_at_min"] == pytest.approx(5.0)
    assert m["last_half_growth_mb_per_h"] == 0.0 and m["growth_mb_per_h"] > 100


def test_fault_roles_take_the_supervisors_last_word_on_each_fault() -> None:
    expected = [Expected("fault", 1, 0.0, 0, detection_time=29.1), Expected("fault", 2, 0.0, 1, detection_time=40.0)]
    history = [
        {"kind": "fault", "module": 1, "detection_time": 29.1, "consequential_of": None},
        {"kind": "fault", "module": 2, "detection_time": 29.105, "consequential_of": None},  # seen before 1's health
        {"kind": "consequential", "module": 2, "detection_time": 29.105, "consequential_of": 1},
        {"kind": "diagnosis", "module": 1, "detection_time": 29.1},
        {"kind": "fault", "module": 2, "detection_time": 40.0, "consequential_of": None},
    ]
    roles = fault_roles(expected, history)
    assert roles["injected"] == {"primary": 2} and roles["other"] == {"consequential": 1}
