"""The durable event history: fsynced JSON lines, reloaded after a crash, a torn last line cut off."""

from __future__ import annotations

from pathlib import Path

from supervisor.history import EventHistory
from tests.supervisor.disk import FullDisk


def test_history_is_durable_and_reloaded(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path)
    h.record("joined", 1, 10.0)
    h.record("fault", 1, 11.0, "x", 29.03)
    h.close()
    with open(path, "a") as f:
        f.write('{"seq": 3, "kind": "jo')  # a line torn by a crash
    again = EventHistory(path)
    assert [(e.seq, e.kind, e.detection_time) for e in again.events] == [(1, "joined", None), (2, "fault", 29.03)]
    assert again.record("left", 1, 12.0).seq == 3
    again.close()


def test_a_torn_last_line_does_not_swallow_the_next_event(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path)
    h.record("joined", 1, 1.0)
    h.close()
    with open(path, "a") as f:
        f.write('{"seq": 2, "kin')
    h = EventHistory(path)
    h.record("left", 1, 2.0)
    h.close()
    assert [e.kind for e in EventHistory(path).events] == ["joined", "left"]


def test_a_fault_is_known_by_module_and_detection_time(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path)
    h.record("fault", 1, 1.0, "x", 29.03)
    h.close()
    again = EventHistory(path)
    assert again.has("fault", 1, 29.03) and not again.has("fault", 1, 30.0) and not again.has("fault", 2, 29.03)
    again.close()


def test_a_disk_that_refuses_writes_is_counted_and_the_event_kept(tmp_path: Path) -> None:
    h = EventHistory(tmp_path / "events.jsonl")
    h._file = FullDisk()  # type: ignore[assignment]
    msg = h.record("joined", 1, 1.0)
    assert h.write_errors == 1 and h.events == [msg]
