"""The supervisor's event history, persisted as JSON lines, each written and fsynced before it counts.

Memory stays bounded: the last :data:`RECENT_KEPT` events are kept for ``since`` queries, older ones are read back
from the file (from a byte offset kept every :data:`INDEX_EVERY` events), and the faults the supervisor asks about
(:meth:`EventHistory.has`, :meth:`EventHistory.role_of`) are indexed by module and detection time, the last
:data:`FAULTS_KEPT` of them.

Two ways to write. By default :meth:`EventHistory.record` writes and fsyncs the event before it returns. With
``group_commit`` it only queues the event, and one writer thread (:class:`HistoryWriter`) writes every event queued
since its last pass with one fsync and hands them on to be published: the fsync is off the supervisor's lock, and a
burst of events costs one fsync, not one each. Either way an event is published, and answered to a ``since`` query,
only once it is on disk.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Collection, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mrr_contract.wire import DiagnosisMsg, EventKind, EventMsg

__all__ = ["EventHistory", "FAULTS_KEPT", "HistoryWriter", "INDEX_EVERY", "RECENT_KEPT"]

# the events that say a fault's role (primary or consequential of another module)
ROLE_KINDS = ("fault", "primary", "consequential")
RECENT_KEPT = 10_000  # events kept in memory for `since` queries (without a file: all the history keeps)
FAULTS_KEPT = 4_096  # faults (module, detection time) whose events are indexed; a supervisor asks about current ones
INDEX_EVERY = 256  # a byte offset into the file kept per this many events: where a query for older events starts


@dataclass
class _Fault:
    """What the history holds about one fault (or one module's events without a detection time)."""

    kinds: set[tuple[str, bool | None]] = field(default_factory=set)  # (kind, its diagnosis's `ended` or None)
    role: tuple[int | None] | None = None  # (consequential_of,) of its last role event


class EventHistory:
    """Append-only event log; reloads what an earlier run wrote (a torn line is skipped, a torn last line cut off).

    Args:
        path: the JSON-lines file (``None``: in memory only, the last ``recent`` events).
        recent: events kept in memory.
        faults: faults indexed for :meth:`has` and :meth:`role_of`.
        group_commit: queue events for :meth:`commit` (a :class:`HistoryWriter`) instead of writing each at once.
    """

    def __init__(
        self,
        path: str | Path | None,
        recent: int = RECENT_KEPT,
        faults: int = FAULTS_KEPT,
        group_commit: bool = False,
    ) -> None:
        self.path = Path(path) if path is not None else None
        self.write_errors = 0
        self.group_commit = group_commit
        self._lock = threading.Lock()
        self._queued = threading.Condition(self._lock)
        self._committing = threading.Lock()
        self._recent: deque[EventMsg] = deque(maxlen=max(1, recent))
        self._faults: OrderedDict[tuple[int, float | None], _Fault] = OrderedDict()
        self._faults_kept = max(1, faults)
        self._marks: list[tuple[int, int]] = []  # (seq, byte offset of its line), every INDEX_EVERY events
        self._pending: list[EventMsg] = []
        self._last_seq = 0  # the last event recorded
        self._durable_seq = 0  # the last event on disk (or, without a file, recorded)
        self._loaded_seq = 0  # the last event the file held when opened
        self._size = 0  # the file's length [bytes]: where the next line starts
        self._file: IO[str] | None = None
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            self._load()
        self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - kept open for appends

    def _load(self) -> None:
        assert self.path is not None
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            # a line torn by a crash: cut it off, so the next event starts on a line of its own
            data = data[: data.rfind(b"\n") + 1]
            with open(self.path, "r+b") as f:
                f.truncate(len(data))
        # every line indexed from its JSON alone; only the newest, which stay in memory, made messages (a pydantic
        # model each: the cost of opening a long history)
        newest: deque[bytes] = deque(maxlen=self._recent.maxlen)
        at = 0
        for line in data.splitlines(keepends=True):
            fields = _index_fields(line)
            if fields is not None:
                self._index(*fields, at)
                newest.append(line)
            at += len(line)
        for line in newest:
            with contextlib.suppress(ValueError, TypeError):
                self._recent.append(EventMsg.model_validate(json.loads(line)))
        self._durable_seq = self._loaded_seq = self._last_seq
        self._size = len(data)

    def _keep(self, msg: EventMsg) -> None:
        """A new ``msg`` in the recent events and the fault index (its line's offset is known once written)."""
        ended = msg.diagnosis.ended if msg.diagnosis is not None else None
        self._index(msg.seq, msg.kind, msg.module, msg.detection_time, ended, msg.consequential_of, None)
        self._recent.append(msg)

    def _mark(self, seq: int, offset: int) -> None:
        """Keep the file offset of event ``seq``'s line, if ``INDEX_EVERY`` events have passed since the last."""
        if not self._marks or seq - self._marks[-1][0] >= INDEX_EVERY:
            self._marks.append((seq, offset))

    def _index(
        self,
        seq: int,
        kind: str,
        module: int,
        detection_time: float | None,
        ended: bool | None,
        consequential_of: int | None,
        offset: int | None,
    ) -> None:
        """One event in the fault index and (with its line's ``offset``) the file's marks."""
        if offset is not None:
            self._mark(seq, offset)
        self._last_seq = seq
        key = (module, detection_time)
        fault = self._faults.get(key)
        if fault is None:
            fault = self._faults[key] = _Fault()
            if len(self._faults) > self._faults_kept:
                self._faults.popitem(last=False)
        else:
            self._faults.move_to_end(key)
        fault.kinds.add((kind, None))
        if ended is not None:
            fault.kinds.add((kind, ended))
        if kind in ROLE_KINDS:
            fault.role = (consequential_of,)

    # ------------------------------------------------------------------ what the supervisor asks
    def has(self, kind: EventKind, module: int, detection_time: float | None, ended: bool | None = None) -> bool:
        """Whether an event of ``kind`` about this fault is in the history (for a diagnosis: of that ``ended``)."""
        with self._lock:
            fault = self._faults.get((module, detection_time))
            return fault is not None and (kind, ended) in fault.kinds

    def role_of(self, module: int, detection_time: float) -> tuple[int | None] | None:
        """The role last recorded for this fault, as ``(consequential_of,)``; ``None`` if it was never recorded."""
        with self._lock:
            fault = self._faults.get((module, detection_time))
            return None if fault is None else fault.role

    def loaded(self, kinds: Collection[str] | None = None) -> Iterator[EventMsg]:
        """The events the file held when this history was opened (of ``kinds`` only, if given), read from it again
        (memory stays bounded)."""
        if self.path is None or self._loaded_seq == 0:
            return iter(())
        return (msg for msg in self._read_from(0, kinds) if msg.seq <= self._loaded_seq)

    def since(self, seq: int) -> list[EventMsg]:
        """The events on disk after ``seq``, in order (older than the recent ones: read from the file)."""
        with self._lock:
            durable = self._durable_seq
            # from the newest back to seq: a poll for what is new costs what is new, not the whole history
            newer = []
            for e in reversed(self._recent):
                if e.seq <= seq:
                    break
                if e.seq <= durable:
                    newer.append(e)
            oldest = self._recent[0].seq if self._recent else durable + 1
            marks = [m for m in self._marks if m[0] <= seq + 1] if seq + 1 < oldest else []
        newer.reverse()
        if seq + 1 >= oldest or self.path is None:
            return newer
        first = newer[0].seq if newer else durable + 1
        start = marks[-1][1] if marks else 0
        older = []
        for msg in self._read_from(start):
            if msg.seq >= first:
                break
            if msg.seq > seq:
                older.append(msg)
        return older + newer

    @property
    def events(self) -> list[EventMsg]:
        """Every event on disk (without a file: those kept), in order."""
        return self.since(0)

    def _read_from(self, offset: int, kinds: Collection[str] | None = None) -> Iterator[EventMsg]:
        """The file's events (of ``kinds``, if given) from byte ``offset`` on, a line at a time."""
        assert self.path is not None
        with open(self.path, "rb") as f:
            f.seek(offset)
            yield from _parse(f, kinds)

    # ------------------------------------------------------------------ writing
    def record(
        self,
        kind: EventKind,
        module: int,
        stamp: float,
        detail: str = "",
        detection_time: float | None = None,
        diagnosis: DiagnosisMsg | None = None,
        consequential_of: int | None = None,
        t: float | None = None,
    ) -> EventMsg:
        """Append one event (``stamp``: wall clock [s]; ``t``: the robot's sample time [s]): on disk when this
        returns, or with ``group_commit`` queued for the next :meth:`commit`."""
        with self._lock:
            msg = EventMsg(
                seq=self._last_seq + 1,
                stamp=stamp,
                kind=kind,
                module=module,
                detail=detail,
                detection_time=detection_time,
                diagnosis=diagnosis,
                consequential_of=consequential_of,
                t=t,
            )
            self._keep(msg)
            self._pending.append(msg)
            self._queued.notify()
        if not self.group_commit:
            self.commit()
        return msg

    def wait_queued(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for an event to be queued; whether one is."""
        with self._lock:
            return bool(self._pending) or self._queued.wait_for(lambda: bool(self._pending), timeout)

    def commit(self) -> list[EventMsg]:
        """Write every queued event with one fsync; return them, durable now (on a disk that refused them: counted
        in ``write_errors``, kept in memory)."""
        with self._committing:  # one batch at a time, in order
            return self._commit()

    def _commit(self) -> list[EventMsg]:
        with self._lock:
            batch, self._pending = self._pending, []
        if not batch:
            return []
        lines = [json.dumps(m.model_dump()) + "\n" for m in batch]
        offsets = []
        if self._file is not None:
            try:
                self._file.write("".join(lines))
                self._file.flush()
                os.fsync(self._file.fileno())
                for line in lines:
                    offsets.append(self._size)
                    self._size += len(line.encode("utf-8"))
            except OSError:
                # a full or lost disk: keep the events in memory, count them, go on
                self.write_errors += len(batch)
        with self._lock:
            for msg, offset in zip(batch, offsets, strict=False):
                self._mark(msg.seq, offset)
            self._durable_seq = batch[-1].seq
        return batch

    def close(self) -> None:
        self.commit()
        if self._file is not None:
            self._file.close()
            self._file = None


def _index_fields(line: bytes) -> tuple[int, str, int, float | None, bool | None, int | None] | None:
    """(seq, kind, module, detection time, its diagnosis's ``ended``, consequential_of) of a JSON line, without
    making it a message; ``None`` for a line that is not an event (torn by a crash, or of the wrong shape)."""
    try:
        d = json.loads(line)
        seq, kind, module, dt = d["seq"], d["kind"], d["module"], d.get("detection_time")
        diagnosis, of = d.get("diagnosis"), d.get("consequential_of")
    except (ValueError, TypeError, KeyError):
        return None
    ended = diagnosis.get("ended") if isinstance(diagnosis, dict) else None
    if (
        type(seq) is not int
        or not isinstance(kind, str)
        or type(module) is not int
        or not (dt is None or type(dt) in (int, float))
        or not (ended is None or type(ended) is bool)
        or not (of is None or type(of) is int)
    ):
        return None
    return seq, kind, module, None if dt is None else float(dt), ended, of


def _parse(lines: Iterable[bytes], kinds: Collection[str] | None = None) -> Iterator[EventMsg]:
    """Each event of the JSON ``lines`` (of ``kinds`` only, if given); a torn line skipped."""
    for line in lines:
        try:
            d = json.loads(line)
            wanted = kinds is None or (isinstance(d, dict) and d.get("kind") in kinds)
            msg: EventMsg | None = EventMsg.model_validate(d) if wanted else None
        except (ValueError, TypeError):
            msg = None  # a line cut short by a crash
        if msg is not None:
            yield msg


class HistoryWriter:
    """The thread that commits a group-commit history's events and hands each durable batch to ``publish``.

    Args:
        history: an :class:`EventHistory` with ``group_commit``.
        publish: called with each batch once it is on disk (on the writer's thread).
        idle: how long it waits for an event before looking at ``stop`` again [s].
    """

    def __init__(self, history: EventHistory, publish: Callable[[list[EventMsg]], None], idle: float = 0.1) -> None:
        if not history.group_commit:
            raise ValueError("HistoryWriter needs an EventHistory(..., group_commit=True)")
        self.history, self.publish, self.idle = history, publish, idle
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="history-writer", daemon=True)

    def start(self) -> HistoryWriter:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.history.wait_queued(self.idle):
                self.publish(self.history.commit())

    def stop(self) -> None:
        """Commit and publish what is queued, then end the thread."""
        self._stop.set()
        self._thread.join()
        self.publish(self.history.commit())
