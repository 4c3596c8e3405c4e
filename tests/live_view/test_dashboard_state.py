"""The dashboard's state: decimation that keeps every flag and spike, the window, events and each browser's cursor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from live_view.dashboard_state import Cursor, DashboardState, Trace


def event(seq: int, kind: str = "joined", module: int = 1) -> dict[str, object]:
    return {"seq": seq, "stamp": 1.0, "kind": kind, "module": module, "detail": ""}


def feed(trace: Trace, t: np.ndarray, e: np.ndarray, fault: np.ndarray | None = None) -> None:
    for k in range(t.size):
        trace.add(float(t[k]), float(e[k]), 0.01, 0.1 * k, 0.1 * k, bool(fault[k]) if fault is not None else False)


def test_a_bucket_keeps_its_sample_of_largest_magnitude_and_any_flag_in_it() -> None:
    trace = Trace(bucket=0.02, window=10.0)
    t = np.arange(1, 1001) * 1e-3  # 1 s at 1 kHz: 50 buckets of 20 samples, and t = 1.000 opening the 51st
    e = np.zeros_like(t)
    e[503] = -0.5  # a one-sample spike, negative: |e| decides
    fault = np.zeros(t.size, dtype=bool)
    fault[777] = True  # one flagged sample
    feed(trace, t, e, fault)
    points = trace.since(0)
    assert len(points) == 50  # the last bucket is still open
    spike = [p for p in points if p[2] != 0.0]
    assert len(spike) == 1 and spike[0][1] == pytest.approx(0.504) and spike[0][2] == -0.5
    flagged = [p for p in points if p[6]]
    assert len(flagged) == 1 and 0.76 <= flagged[0][1] < 0.78  # the bucket [0.76, 0.78) holds t = 0.778
    assert [p[0] for p in points] == list(range(1, 51))  # serials, one per closed bucket


def test_only_the_window_is_kept_and_a_cursor_gets_only_what_is_new() -> None:
    trace = Trace(bucket=0.01, window=2.0)
    t = np.arange(1, 5001) * 1e-3  # 5 s
    feed(trace, t, np.sin(t))
    points = trace.since(0)
    assert points[0][1] >= points[-1][1] - 2.0 and len(points) <= 201
    serial = trace.serial
    assert trace.since(serial) == []
    trace.add(5.02, 0.0, 0.01, 0.0, 0.0, False)  # closes the bucket of t = 5.0
    assert [p[0] for p in trace.since(serial)] == [serial + 1]


def test_time_going_back_starts_a_new_epoch() -> None:
    state = DashboardState(bucket=0.01, window=5.0)
    for k in range(1, 300):
        state.on_residual(1, k * 1e-3, 0.0, 0.01, 0.0, 0.0, False)
    cursor = Cursor()
    first = state.update(cursor)["traces"]["1"]
    assert first["reset"] and first["epoch"] == 0 and len(first["points"]) == 29
    # a new run: the agent restarted, its samples from t = 0 again
    for k in range(1, 100):
        state.on_residual(1, k * 1e-3, 0.0, 0.01, 0.0, 0.0, False)
    again = state.update(cursor)["traces"]["1"]
    assert again["reset"] and again["epoch"] == 1 and len(again["points"]) == 9
    assert state.update(cursor)["traces"] == {}  # nothing new since


def test_events_are_held_once_in_seq_order_and_a_gap_asks_for_the_history() -> None:
    state = DashboardState(events_kept=5)
    asked = state.needs_history()  # at start
    assert asked is not None
    state.on_history([event(1), event(2)], asked)
    assert state.needs_history() is None
    state.on_events([event(3)])
    state.on_events([event(3)])  # the same event twice (live and from the history): once
    assert [e["seq"] for e in state.events] == [1, 2, 3] and state.needs_history() is None
    state.on_events([event(6)])  # 4 and 5 missed on the live stream
    asked = state.needs_history()
    assert asked is not None
    cursor = Cursor()
    assert [e["seq"] for e in state.update(cursor)["events"]] == [1, 2, 3, 6]
    state.on_history([event(k) for k in range(1, 7)], asked)
    assert state.needs_history() is None
    assert [e["seq"] for e in state.events] == [2, 3, 4, 5, 6]  # the last 5 kept
    # the browser gets the two that filled the gap, though their seq is below the newest it had
    u = state.update(cursor)
    assert [e["seq"] for e in u["events"]] == [4, 5] and "events_reset" not in u


def test_a_gap_seen_while_the_history_is_asked_is_asked_again() -> None:
    state = DashboardState()
    first = state.needs_history()
    assert first is not None
    state.on_events([event(1)])
    state.on_events([event(4)])  # a gap while the first ask is on its way
    state.on_history([event(1)], first)  # the first ask's answer: from before the gap
    second = state.needs_history()
    assert second is not None and second != first
    state.on_history([event(k) for k in range(1, 5)], second)
    assert state.needs_history() is None and [e["seq"] for e in state.events] == [1, 2, 3, 4]


def test_a_supervisor_that_restarts_without_its_history_replaces_the_events_held() -> None:
    # no --events-file: the restarted supervisor numbers from 1 again; the dashboard must not skip its events
    state = DashboardState()
    state.on_history([event(k) for k in range(1, 8)], state.needs_history() or 0)
    cursor = Cursor()
    assert len(state.update(cursor)["events"]) == 7
    restarted = [event(1, "joined", 2), event(2, "fault", 2)]
    state.on_events([restarted[0]])  # seq 1 again, another event: the history is asked
    asked = state.needs_history()
    assert asked is not None
    state.on_history(restarted, asked)
    assert state.events == restarted
    u = state.update(cursor)
    assert u["events_reset"] is True and u["events"] == restarted
    assert "events_reset" not in state.update(cursor)


def test_health_and_sim_are_sent_when_they_change_and_a_silent_supervisor_is_said() -> None:
    state = DashboardState()
    cursor = Cursor()
    assert "health" not in state.update(cursor)
    state.on_health({"level": 0}, now=1.0)
    assert state.update(cursor)["health"] == {"level": 0}
    assert "health" not in state.update(cursor)
    state.on_supervisor_silent("no supervisor answered", now=2.0)
    u = state.update(cursor)
    assert u["supervisor_error"] == "no supervisor answered" and "health" not in u
    state.on_sim(None, now=3.0)
    assert state.update(cursor)["sim"] is None and "sim" not in state.update(cursor)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=2, max_size=400),
    st.sampled_from([0.005, 0.02, 0.1]),
)
def test_decimation_never_loses_the_largest_magnitude(values: list[float], bucket: float) -> None:
    # whatever the signal, the largest |e| of the closed buckets is among the points sent
    trace = Trace(bucket=bucket, window=1e6)
    t = np.arange(1, len(values) + 1) * 1e-3
    for k, v in enumerate(values):
        trace.add(float(t[k]), v, 0.01, 0.0, 0.0, False)
    trace.add(float(t[-1]) + 2 * bucket, 0.0, 0.01, 0.0, 0.0, False)  # closes every bucket of the signal
    sent = [p[2] for p in trace.since(0)]
    assert max(abs(v) for v in sent) == max(abs(v) for v in values)


def test_a_trace_refuses_a_bucket_it_cannot_use() -> None:
    with pytest.raises(ValueError, match="need 0 < bucket < window"):
        Trace(bucket=0.0)


def test_a_window_no_wider_than_a_bucket_is_refused_at_once() -> None:
    with pytest.raises(ValueError, match="need 0 < bucket < window"):
        DashboardState(window=0.01)
