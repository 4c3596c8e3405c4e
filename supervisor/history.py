"""The supervisor's event history, persisted as JSON lines, each written and fsynced before it counts."""

from __future__ import annotations

import json
import os
from pathlib import Path

from mrr_contract.wire import DiagnosisMsg, EventKind, EventMsg

__all__ = ["EventHistory"]

# the events that say a fault's role (primary or consequential of another module)
ROLE_KINDS = ("fault", "primary", "consequential")


class EventHistory:
    """Append-only event log; reloads what an earlier run wrote (a torn last line is skipped)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path is not None else None
        self.events: list[EventMsg] = []
        if self.path is not None and self.path.exists():
            for line in self.path.read_text(encoding="utf-8").splitlines():
                try:
                    self.events.append(EventMsg.model_validate(json.loads(line)))
                except (ValueError, TypeError):
                    continue  # a line cut short by a crash
        self._file = None
        self.write_errors = 0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists():
                # a line torn by a crash: cut it off, so the next event starts on a line of its own
                data = self.path.read_bytes()
                if data and not data.endswith(b"\n"):
                    with open(self.path, "r+b") as f:
                        f.truncate(data.rfind(b"\n") + 1)
            self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - kept open for appends

    def has(self, kind: EventKind, module: int, detection_time: float | None, ended: bool | None = None) -> bool:
        """Whether an event of ``kind`` about this fault is in the history (for a diagnosis: of that ``ended``)."""
        return any(
            e.kind == kind
            and e.module == module
            and e.detection_time == detection_time
            and (ended is None or (e.diagnosis is not None and e.diagnosis.ended == ended))
            for e in self.events
        )

    def role_of(self, module: int, detection_time: float) -> tuple[int | None] | None:
        """The role last recorded for this fault, as ``(consequential_of,)``; ``None`` if it was never recorded."""
        for e in reversed(self.events):
            if e.module == module and e.detection_time == detection_time and e.kind in ROLE_KINDS:
                return (e.consequential_of,)
        return None

    def record(
        self,
        kind: EventKind,
        module: int,
        stamp: float,
        detail: str = "",
        detection_time: float | None = None,
        diagnosis: DiagnosisMsg | None = None,
        consequential_of: int | None = None,
    ) -> EventMsg:
        """Append one event (``stamp``: wall clock [s]), durable on disk when this returns."""
        msg = EventMsg(
            seq=(self.events[-1].seq + 1) if self.events else 1,
            stamp=stamp,
            kind=kind,
            module=module,
            detail=detail,
            detection_time=detection_time,
            diagnosis=diagnosis,
            consequential_of=consequential_of,
        )
        if self._file is not None:
            try:
                self._file.write(json.dumps(msg.model_dump()) + "\n")
                self._file.flush()
                os.fsync(self._file.fileno())
            except OSError:
                # a full or lost disk: keep the event in memory, count it, go on
                self.write_errors += 1
        self.events.append(msg)
        return msg

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
