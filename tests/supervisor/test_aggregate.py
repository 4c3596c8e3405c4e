"""The supervisor's logic with the clock passed in: worst child wins, expected and removed modules, events."""

from __future__ import annotations

from pathlib import Path

from mrr_contract.wire import HealthMsg, Level
from supervisor.aggregate import Aggregator, PendingEvent
from supervisor.history import EventHistory


def health(
    module: int, level: int = 0, state: str = "monitoring", latched: bool = False, t_det=None, samples: int = 10
):
    return HealthMsg(
        module=module,
        level=level,
        state=state,
        message=state,
        stamp=0.0,
        fault_latched=latched,
        detection_time=t_det,
        samples=samples,
    )


def kinds(events: list[PendingEvent]) -> list[tuple[str, int]]:
    return [(e.kind, e.module) for e in events]


def test_worst_child_wins_and_missing_expected_is_an_error() -> None:
    agg = Aggregator("r", expected=[1, 2], stale_timeout=1.0)
    assert agg.snapshot(0.0, 0.0).level == Level.ERROR  # both expected, none present
    assert kinds(agg.joined(1, 0.0)) == [("joined", 1)]
    agg.health(health(1), 0.1)
    snap = agg.snapshot(0.2, 0.0)
    assert snap.level == Level.ERROR and "module 2: expected module missing" in snap.message
    agg.joined(2, 0.2)
    agg.health(health(2), 0.3)
    assert agg.snapshot(0.4, 0.0).level == Level.OK
    ev = agg.health(health(1, level=2, state="fault", latched=True, t_det=29.03), 0.5)
    assert [(e.kind, e.module, e.detection_time) for e in ev] == [("fault", 1, 29.03)]
    assert agg.health(health(1, level=2, state="fault", latched=True, t_det=29.03), 0.6) == []  # no repeat
    assert agg.snapshot(0.6, 0.0).level == Level.ERROR


def test_left_removed_and_stale() -> None:
    agg = Aggregator("r", expected=[1, 2, 3], stale_timeout=1.0)
    for m in (1, 2, 3):
        agg.joined(m, 0.0)
        agg.health(health(m), 0.0)
    assert kinds(agg.left(3, 0.5)) == [("left", 3)]
    agg.removed(3)  # unplugged on purpose: its absence is no error
    assert agg.view(3, 0.5).level == Level.OK
    agg.health(health(1), 1.2)
    assert kinds(agg.tick(1.5)) == [("stale", 2)]  # no health from 2 for 1.5 s
    assert agg.snapshot(1.5, 0.0).level == Level.STALE
    assert kinds(agg.health(health(2), 1.6)) == [("recovered", 2)]
    assert agg.snapshot(1.6, 0.0).level == Level.OK


def test_history_is_durable_and_reloaded(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path)
    h.record(PendingEvent("joined", 1), 10.0)
    h.record(PendingEvent("fault", 1, "x", 29.03), 11.0)
    h.close()
    with open(path, "a") as f:
        f.write('{"seq": 3, "kind": "jo')  # a line torn by a crash
    again = EventHistory(path)
    assert [(e.seq, e.kind, e.detection_time) for e in again.events] == [(1, "joined", None), (2, "fault", 29.03)]
    assert again.record(PendingEvent("left", 1), 12.0).seq == 3
    again.close()


def test_health_after_left_does_not_resurrect_and_a_restart_starts_afresh() -> None:
    agg = Aggregator("r", expected=[1], stale_timeout=1.0)
    agg.joined(1, 0.0)
    agg.health(health(1, level=2, state="fault", latched=True, t_det=5.0), 0.1)
    assert kinds(agg.left(1, 0.2)) == [("left", 1)]
    # a heartbeat handled after the token's DELETE (callbacks run on other threads)
    assert agg.health(health(1), 0.25) == []
    assert not agg.view(1, 0.3).present and agg.view(1, 0.3).level == Level.ERROR
    # the restarted agent reports no latched fault: no false "reset"
    agg.joined(1, 1.0)
    assert kinds(agg.health(health(1), 1.1)) == []


def test_a_torn_last_line_does_not_swallow_the_next_event(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path)
    h.record(PendingEvent("joined", 1), 1.0)
    h.close()
    with open(path, "a") as f:
        f.write('{"seq": 2, "kin')
    h = EventHistory(path)
    h.record(PendingEvent("left", 1), 2.0)
    h.close()
    assert [e.kind for e in EventHistory(path).events] == ["joined", "left"]


def test_a_bad_level_is_refused_at_decoding() -> None:
    import pytest

    from mrr_contract.wire import WireError, decode, encode

    good = health(1)
    raw = encode(good).replace(b"\xa5level\x00", b"\xa5level\x07")
    with pytest.raises(WireError):
        decode(HealthMsg, raw)


def test_a_fault_is_recorded_once_across_restarts(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path)
    h.record(PendingEvent("fault", 1, "x", 29.03), 1.0)
    h.close()
    again = EventHistory(path)
    assert again.has_fault(1, 29.03) and not again.has_fault(1, 30.0) and not again.has_fault(2, 29.03)
    again.close()
