"""The durable event history: fsynced JSON lines, reloaded after a crash, a torn last line cut off."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

import supervisor.history as history_module
from mrr_contract.wire import DiagnosisMsg, EventMsg
from supervisor.history import EventHistory, HistoryWriter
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


def test_memory_keeps_the_recent_events_and_older_ones_come_from_the_file(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(history_module, "INDEX_EVERY", 4)  # a mark every 4 events: queries seek into the file
    path = tmp_path / "events.jsonl"
    h = EventHistory(path, recent=5)
    for i in range(23):
        h.record("joined", i % 3 + 1, float(i))
    assert len(h._recent) == 5  # bounded
    for since in (0, 1, 3, 4, 7, 17, 18, 22, 23, 30):
        assert [e.seq for e in h.since(since)] == list(range(since + 1, 24)), since
    h.close()
    again = EventHistory(path, recent=5)  # the same after a restart, the marks rebuilt from the file
    assert [e.seq for e in again.since(9)] == list(range(10, 24))
    assert [e.seq for e in again.loaded()] == list(range(1, 24))
    again.close()


def test_faults_are_indexed_by_module_and_detection_time_the_last_ones_kept(tmp_path: Path) -> None:
    h = EventHistory(None, faults=3)
    h.record("fault", 1, 1.0, "x", 10.0)
    h.record("consequential", 1, 1.0, "follows", 10.0, consequential_of=2)
    diag = DiagnosisMsg(kind="bias", onset=9.9, zeta=0.1, zeta_ci=0.01, parameter=0.1, explained=0.9, ended=True)
    h.record("diagnosis", 1, 1.0, "", 10.0, diagnosis=diag)
    assert h.role_of(1, 10.0) == (2,)
    assert h.has("diagnosis", 1, 10.0, ended=True) and not h.has("diagnosis", 1, 10.0, ended=False)
    assert h.has("diagnosis", 1, 10.0) and h.has("fault", 1, 10.0) and not h.has("fault", 2, 10.0)
    assert h.role_of(2, 10.0) is None
    for dt in (11.0, 12.0, 13.0):  # three faults later, the first is no longer indexed
        h.record("fault", 2, 2.0, "y", dt)
    assert not h.has("fault", 1, 10.0) and h.has("fault", 2, 11.0)


def test_group_commit_puts_a_burst_on_disk_with_one_fsync_before_it_counts(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path, group_commit=True)
    synced: list[int] = []
    real = os.fsync

    def counted(fd: int) -> None:
        synced.append(fd)
        real(fd)

    monkeypatch.setattr(os, "fsync", counted)
    for i in range(5):
        h.record("joined", i + 1, 1.0)
    assert h.since(0) == [] and path.read_text() == ""  # queued: neither answered nor on disk yet
    assert h.has("joined", 3, None)  # but known to the supervisor's rules at once
    batch = h.commit()
    assert [e.seq for e in batch] == [1, 2, 3, 4, 5] and len(synced) == 1
    assert len(path.read_text().splitlines()) == 5 and [e.seq for e in h.since(2)] == [3, 4, 5]
    assert h.commit() == []
    h.close()


def test_the_writer_publishes_each_event_once_it_is_on_disk(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path, group_commit=True)
    seen: list[tuple[int, int]] = []  # (seq, lines on disk when it was published)
    done = threading.Event()

    def publish(batch: list[EventMsg]) -> None:
        on_disk = len(path.read_text().splitlines())
        seen.extend((e.seq, on_disk) for e in batch)
        if seen and seen[-1][0] == 40:
            done.set()

    writer = HistoryWriter(h, publish, idle=0.01).start()
    for i in range(40):
        h.record("joined", 1, float(i))
    assert done.wait(5.0)
    writer.stop()
    h.close()
    assert [s for s, _ in seen] == list(range(1, 41))
    assert all(on_disk >= s for s, on_disk in seen)


def test_a_writer_needs_a_group_commit_history() -> None:
    with pytest.raises(ValueError, match="group_commit"):
        HistoryWriter(EventHistory(None), lambda batch: None)


def test_a_line_of_the_wrong_shape_is_skipped_and_a_restart_reads_back_only_what_it_asks(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    h = EventHistory(path)
    h.record("joined", 1, 1.0)
    h.record("fault", 1, 2.0, "x", 29.03)
    h.close()
    with open(path, "a") as f:
        f.write('{"seq": "three", "kind": "fault", "module": 1}\n')  # JSON, not an event
    h = EventHistory(path)
    h.record("reset", 1, 3.0, "", 29.03)
    h.close()
    again = EventHistory(path)
    assert [(e.seq, e.kind) for e in again.events] == [(1, "joined"), (2, "fault"), (3, "reset")]
    assert again.has("reset", 1, 29.03) and again.has("fault", 1, 29.03)
    assert [e.kind for e in again.loaded(("fault", "reset"))] == ["fault", "reset"]
    again.close()
