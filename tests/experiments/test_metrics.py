"""The study's scores on hand-made residuals, where every count and time is known."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.metrics import REARM, aggregate, score_lanes

H = 1e-3
T = np.arange(0, 10.0 + H / 2, H)  # 10 s at 1 kHz
MARGINS = [0.5, 1.0, 2.0]


def pulses(spans: list[tuple[float, float, float]]) -> np.ndarray:
    """|e| = height on each [start, stop), 0 elsewhere."""
    e = np.zeros_like(T)
    for start, stop, height in spans:
        e[(T >= start) & (T < stop)] = height
    return e


def score(e: np.ndarray, *, onset: float = math.inf, end: float = math.inf, t_c: float = 1.0, bound=None):
    return score_lanes(
        T,
        e[:, None],
        None if bound is None else bound[:, None],
        np.array([0.01]),
        np.array([t_c]),
        np.array([onset]),
        np.array([end]),
        MARGINS,
    )


def test_false_alarms_are_rising_edges_after_t_c_at_each_factor() -> None:
    # before t_c nothing counts; then a pulse at 1.5 rho_c and one at 3 rho_c
    e = pulses([(0.2, 0.5, 0.05), (2.0, 2.5, 0.015), (4.0, 4.1, 0.03)])
    s = score(e)
    assert s.fa[0].tolist() == [2, 2, 1]  # 0.5 and 1 rho_c see both, 2 rho_c only the 3 rho_c one
    assert np.isnan(s.first[0]).all() and s.after[0].tolist() == [0, 0, 0]
    assert s.peak[0] == pytest.approx(3.0)
    assert s.monitored[0] == pytest.approx(9.0, abs=2 * H)  # 10 s less t_c


def test_flags_that_come_back_within_the_rearm_time_are_one_alarm() -> None:
    # a residual hovering at its threshold: five crossings 0.2 s apart, then one 2 s later
    e = pulses([(2.0 + 0.2 * k, 2.1 + 0.2 * k, 0.015) for k in range(5)] + [(5.0, 5.1, 0.015)])
    assert score(e).fa[0].tolist() == [2, 2, 0]


def test_detection_is_the_first_flag_raised_in_the_window() -> None:
    # a false alarm before the onset at 5 s, a flag still up across it, the detection at 6 s
    e = pulses([(2.0, 2.2, 0.02), (4.9, 5.1, 0.02), (6.0, 9.0, 0.05)])
    s = score(e, onset=5.0)
    assert s.fa[0].tolist() == [2, 2, 0]
    assert s.first[0].tolist() == pytest.approx([6.0, 6.0, 6.0])
    assert s.monitored[0] == pytest.approx(4.0, abs=2 * H)  # from t_c to the onset
    assert s.peak[0] == pytest.approx(2.0)  # before the onset only


def test_flags_after_a_fault_ends_are_counted_apart() -> None:
    # fault window [5, 7): detected at 5.2; a jolt at 8 s after it ended
    e = pulses([(5.2, 6.0, 0.05), (8.0, 8.1, 0.015)])
    s = score(e, onset=5.0, end=7.0)
    assert s.first[0].tolist() == pytest.approx([5.2, 5.2, 5.2])
    assert s.after[0].tolist() == [1, 1, 0]


def test_a_computed_bound_raises_the_threshold() -> None:
    e = pulses([(2.0, 3.0, 0.03)])
    bound = np.full_like(T, 0.025)
    s = score(e, bound=bound)
    # |e| - b = 0.005 = 0.5 rho_c: only the 0.5 factor flags... and only above it, so none
    assert s.fa[0].tolist() == [0, 0, 0]
    assert s.peak[0] == pytest.approx(0.5)
    assert score(e, bound=np.full_like(T, 0.015)).fa[0].tolist() == [1, 1, 0]


def test_lanes_are_scored_independently() -> None:
    e = np.column_stack([pulses([(2.0, 2.1, 0.02)]), pulses([(6.0, 7.0, 0.02)])])
    s = score_lanes(
        T, e, None, np.array([0.01, 0.01]), np.array([1.0, 1.0]), np.array([math.inf, 5.0]), np.full(2, math.inf), [1.0]
    )
    assert s.fa[:, 0].tolist() == [1, 0]
    assert math.isnan(s.first[0, 0]) and s.first[1, 0] == pytest.approx(6.0)


def _record(
    robot: str,
    fault: dict[str, Any] | None,
    firsts: dict[str, list[float | None]],
    fa: dict[str, list[int]],
    effect: float | None,
) -> dict[str, Any]:
    mods = {m: {"fa": fa[m], "first": firsts[m], "after": [0, 0, 0], "peak": 0.5, "monitored": 3600.0} for m in fa}
    return {
        "id": "x",
        "robot": robot,
        "role": "fault" if fault else "fault_free",
        "diverged": None,
        "fault": fault,
        "effect": effect,
        "detectors": {"d": {"modules": mods, "min_step": {m: 0.1 for m in fa}}},
    }


def test_aggregate_counts_rates_delays_and_the_confusion_matrix() -> None:
    none: list[float | None] = [None, None, None]
    fault1 = {"kind": "bias", "size": 0.3, "module": 1, "onset": 10.0, "end": None}
    fault2 = {"kind": "bias", "size": -0.3, "module": 2, "onset": 10.0, "end": 12.0}
    records = [
        # an hour fault-free with one false alarm on module 2 at the calibrated threshold
        _record("r", None, {"1": none, "2": none}, {"1": [1, 0, 0], "2": [2, 1, 0]}, None),
        # module 1's fault seen after 0.2 s (and module 2 flags too); module 2's fault missed at 1 and 2 rho_c
        _record("r", fault1, {"1": [10.1, 10.2, None], "2": [10.5, 10.6, None]}, {"1": [0] * 3, "2": [0] * 3}, 0.3),
        _record("r", fault2, {"1": none, "2": [10.3, None, None]}, {"1": [0] * 3, "2": [0] * 3}, 0.05),
        # a fault with no effect: counted apart
        _record("r", fault1, {"1": none, "2": none}, {"1": [0] * 3, "2": [0] * 3}, 0.0),
        # a fault before its module's t_c (not watched from its onset): counted apart too, seen or not
        _record("r", fault1, {"1": [10.1, 10.2, 10.3], "2": none}, {"1": [0] * 3, "2": [0] * 3}, 0.3),
    ]
    records[-1]["detectors"]["d"]["onset_before_t_c"] = True
    out = aggregate(records, MARGINS, {"r": [1, 2]})["r"]["d"]
    assert out["fault_runs_onset_before_t_c"] == 1
    assert out["false_alarms"] == 1 and out["monitored_hours"] == pytest.approx(5.0)
    assert out["false_alarms_per_hour"] == pytest.approx(0.2)
    assert out["fault_free_runs"] == 1 and out["fault_free_runs_alarmed"] == 1
    assert out["fault_runs"] == 2 and out["fault_runs_without_effect"] == 1
    assert out["detection_rate"] == pytest.approx(0.5) and out["missed"] == 1
    assert out["delay_p50"] == pytest.approx(0.2)
    assert [p["detection_rate"] for p in out["roc"]] == [1.0, 0.5, 0.0]
    assert out["confusion"] == {"1": {"1": 1, "2": 1, "runs": 1}, "2": {"none": 1, "runs": 1}}
    assert out["neighbour_flag_rate"] == pytest.approx(0.5)
    # sizes against the 0.1 min step: module 1's 3x seen, module 2's 0.5x not
    assert out["above_min_step"] == {"runs": 1, "missed": 0}
    assert out["below_min_step"] == {"runs": 1, "detected": 0}
    assert out["smallest_detected_ratio"] == pytest.approx(3.0)
    assert {(c["kind"], c["size"], c["runs"], c["missed"]) for c in out["by_kind_and_size"]} == {("bias", 0.3, 2, 1)}


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), onset=st.floats(0.5, 12.0))
def test_alarm_counting_matches_a_plain_loop(seed: int, onset: float) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 10.0, 0.01)
    e = np.abs(rng.standard_normal((t.size, 3))).cumsum(axis=0) % 0.03  # a sawtooth crossing often
    rho_c, t_c = np.full(3, 0.01), np.array([0.0, 1.0, 2.5])
    s = score_lanes(t, e, None, rho_c, t_c, np.full(3, onset), np.full(3, math.inf), [1.0])
    for lane in range(3):
        count, last = 0, -math.inf
        for k, tk in enumerate(t):
            flag = tk - t[0] > t_c[lane] and e[k, lane] > rho_c[lane]
            if flag:
                prev = k > 0 and t[k - 1] - t[0] > t_c[lane] and e[k - 1, lane] > rho_c[lane]
                if not prev and tk - last > REARM and tk < onset:
                    count += 1
                last = tk
        assert s.fa[lane, 0] == count
