"""What the dashboard holds between the bus and the browsers: decimated residual traces, the supervisor's view, events.

Pure (no Zenoh, no sockets, no clock read): the service feeds it decoded messages and the time,
and each browser's stream asks it for what is new since its :class:`Cursor`.

A module's agent puts one residual per sample (1 kHz); a browser draws a few hundred points per
trace. :class:`Trace` keeps, per bucket of ``bucket`` seconds of sample time, the sample of the
largest ``|e|`` (so a flag or a spike shorter than a bucket is never decimated away), and only the
last ``window`` seconds.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Cursor", "DashboardState", "EVENTS_KEPT", "Trace", "TracePoint"]

# events the dashboard keeps for its browsers (the supervisor keeps the whole history)
EVENTS_KEPT = 500

# (serial, t [s], e [Nm], threshold [Nm], tau_f [Nm], tau_f_hat [Nm], fault flag in the bucket)
TracePoint = tuple[int, float, float, float, float, float, bool]


class Trace:
    """One module's residual trace, decimated by sample time.

    Args:
        bucket: width of a bucket of sample time [s]; its point is the sample of largest ``|e|``.
        window: how much sample time is kept, back from the newest sample [s].
    """

    def __init__(self, bucket: float = 0.02, window: float = 10.0) -> None:
        if not (bucket > 0 and window > bucket):
            raise ValueError(f"bucket {bucket!r} s and window {window!r} s: need 0 < bucket < window")
        self.bucket = bucket
        self.window = window
        self.points: deque[TracePoint] = deque()
        self.epoch = 0  # +1 each time the trace starts over (time went back: a new run or a restarted agent)
        self.samples = 0
        self._serial = 0
        self._open: list[Any] | None = None  # [bucket id, t, e, thr, tau_f, tau_f_hat, fault]

    def add(self, t: float, e: float, threshold: float, tau_f: float, tau_f_hat: float, fault: bool) -> None:
        """One residual (sample time ``t`` [s]; torques [Nm])."""
        b = math.floor(t / self.bucket)
        cur = self._open
        if cur is not None and t < cur[1]:
            # time went back: a new run, not this one's continuation
            self.points.clear()
            self._open = cur = None
            self.epoch += 1
        self.samples += 1
        if cur is not None and b == cur[0]:
            cur[6] = cur[6] or fault
            if abs(e) > abs(cur[2]):
                cur[1:6] = [t, e, threshold, tau_f, tau_f_hat]
            return
        if cur is not None:
            self._close(cur)
        self._open = [b, t, e, threshold, tau_f, tau_f_hat, fault]

    def _close(self, cur: list[Any]) -> None:
        self._serial += 1
        self.points.append((self._serial, cur[1], cur[2], cur[3], cur[4], cur[5], bool(cur[6])))
        oldest = cur[1] - self.window
        while self.points and self.points[0][1] < oldest:
            self.points.popleft()

    @property
    def serial(self) -> int:
        """Serial of the newest closed point (0: none yet)."""
        return self._serial

    def since(self, serial: int) -> list[TracePoint]:
        """The closed points with a serial above ``serial``, oldest first."""
        if not self.points or self.points[-1][0] <= serial:
            return []
        return [p for p in self.points if p[0] > serial]


@dataclass
class Cursor:
    """What one browser has been sent: events up to an arrival count, per module a trace's epoch and serial."""

    events_arrival: int = 0
    events_epoch: int = 0
    traces: dict[int, tuple[int, int]] = field(default_factory=dict)
    health_stamp: float | None = None
    sim_stamp: float | None = None


class DashboardState:
    """The supervisor's view, the event history and one :class:`Trace` per module that sends residuals.

    Not thread-safe: the service holds one lock around every call.
    """

    def __init__(self, bucket: float = 0.02, window: float = 10.0, events_kept: int = EVENTS_KEPT) -> None:
        Trace(bucket, window)  # refuses a window it cannot use now, not at the first residual
        self.bucket = bucket
        self.window = window
        self.traces: dict[int, Trace] = {}
        self.health: dict[str, Any] | None = None
        self.health_stamp: float | None = None  # the dashboard's clock when it came [s]
        self.supervisor_error: str | None = None
        self.sim: dict[str, Any] | None = None
        self.sim_stamp: float | None = None
        self.events_kept = events_kept
        self._events: list[tuple[int, dict[str, Any], int]] = []  # (seq, event, arrival), by seq
        self._seqs: set[int] = set()
        self._arrival = 0
        self.rejected: dict[str, int] = {}
        self._events_gap = True  # the history must be asked (at start, and after a gap in the live stream)
        self._history_asks = 0  # asks so far: an answer clears the gap only if no ask came after its own
        self._events_epoch = 0  # +1 when the held events were replaced by a history that disagreed

    # ---------------------------------------------------------------- the bus
    def on_residual(self, module: int, t: float, e: float, threshold: float, tau_f: float, tau_f_hat: float,
                    fault: bool) -> None:  # fmt: skip
        trace = self.traces.get(module)
        if trace is None:
            trace = self.traces[module] = Trace(self.bucket, self.window)
        trace.add(t, e, threshold, tau_f, tau_f_hat, fault)

    def on_health(self, health: dict[str, Any], now: float) -> None:
        """The supervisor's aggregated health (``SupervisorHealth`` as JSON) at ``now`` [s]."""
        self.health = health
        self.health_stamp = now
        self.supervisor_error = None

    def on_supervisor_silent(self, why: str, now: float) -> None:
        """The supervisor did not answer at ``now`` [s]: its last view stays, marked as old by ``why``."""
        self.supervisor_error = why

    def on_sim(self, state: dict[str, Any] | None, now: float) -> None:
        """The simulated bus's state (``SimState`` as JSON), or ``None`` when no simulator answers."""
        self.sim = state
        self.sim_stamp = now

    def on_events(self, events: list[dict[str, Any]]) -> None:
        """Events (``EventMsg`` as JSON) from the live stream, in any order.

        One the dashboard holds already is skipped. One past a gap in ``seq`` (the dashboard missed some),
        or one whose ``seq`` the dashboard holds with another content (a supervisor that restarted without
        its history file counts from 1 again), asks for the history (:meth:`needs_history`).
        """
        for ev in sorted(events, key=lambda x: int(x["seq"])):
            seq = int(ev["seq"])
            held = self._held(seq)
            if held is not None:
                if held != ev:
                    self._ask_history()
                continue
            newest = self.last_event_seq
            if newest > 0 and seq > newest + 1:
                self._ask_history()
            self._insert(ev)

    def on_history(self, events: list[dict[str, Any]], asked: int) -> None:
        """The supervisor's answer (its history, oldest first) to the ask numbered ``asked`` (:meth:`needs_history`).

        A history that disagrees with what is held (a restarted supervisor's, numbered anew) replaces it, and
        the browsers start their event lists over; otherwise the events missing are added.
        """
        answer = {int(ev["seq"]): ev for ev in events}
        disagrees = any(answer.get(seq, ev) != ev for seq, ev, _ in self._events) or (
            bool(answer) and max(answer) < self.last_event_seq
        )
        if disagrees:
            self._events.clear()
            self._seqs.clear()
            self._events_epoch += 1
        for seq in sorted(answer):
            if seq not in self._seqs and not (len(self._events) == self.events_kept and seq < self._events[0][0]):
                self._insert(answer[seq])
        if asked == self._history_asks:
            self._events_gap = False  # no other ask came while this one was on its way

    def _held(self, seq: int) -> dict[str, Any] | None:
        if seq not in self._seqs:
            return None
        k = bisect.bisect_left(self._events, seq, key=lambda x: x[0])
        return self._events[k][1]

    def _insert(self, ev: dict[str, Any]) -> None:
        seq = int(ev["seq"])
        if len(self._events) == self.events_kept and seq < self._events[0][0]:
            return  # older than all the dashboard keeps
        self._arrival += 1
        bisect.insort(self._events, (seq, ev, self._arrival), key=lambda x: x[0])
        self._seqs.add(seq)
        if len(self._events) > self.events_kept:
            self._seqs.discard(self._events.pop(0)[0])

    def _ask_history(self) -> None:
        self._events_gap = True
        self._history_asks += 1

    @property
    def events(self) -> list[dict[str, Any]]:
        """The events held, oldest first."""
        return [ev for _, ev, _ in self._events]

    def count_rejected(self, what: str) -> None:
        self.rejected[what] = self.rejected.get(what, 0) + 1

    @property
    def last_event_seq(self) -> int:
        return self._events[-1][0] if self._events else 0

    def needs_history(self) -> int | None:
        """The number of the ask when the event history should be asked (at start, after a gap or a disagreement
        in the live stream), to give back to :meth:`on_history`; ``None`` when it need not be."""
        return self._history_asks if self._events_gap else None

    # ---------------------------------------------------------------- the browsers
    def update(self, cursor: Cursor) -> dict[str, Any]:
        """What is new for the browser at ``cursor`` (which it advances); everything for a fresh cursor.

        Keys: ``health`` and ``sim`` (when they changed), ``supervisor_error``, ``events`` (those that came
        since the cursor, by seq: the browser sorts them in), ``events_reset`` (the browser drops its events
        first: these replace them), ``traces`` (per module id: ``epoch``, ``reset`` when the browser must start
        over, and ``points`` as ``[t, e, threshold, tau_f, tau_f_hat, fault]``), ``samples`` per module and
        ``rejected``.
        """
        out: dict[str, Any] = {"supervisor_error": self.supervisor_error, "rejected": dict(self.rejected)}
        if self.health is not None and cursor.health_stamp != self.health_stamp:
            out["health"] = self.health
            cursor.health_stamp = self.health_stamp
        if cursor.sim_stamp != self.sim_stamp:
            out["sim"] = self.sim
            cursor.sim_stamp = self.sim_stamp
        if cursor.events_epoch != self._events_epoch:
            out["events_reset"] = True  # the browser drops the events it holds: these replace them
            cursor.events_epoch, cursor.events_arrival = self._events_epoch, 0
        events = [ev for _, ev, arrival in self._events if arrival > cursor.events_arrival]
        if events:
            out["events"] = events
            cursor.events_arrival = self._arrival
        traces: dict[str, Any] = {}
        for module, trace in sorted(self.traces.items()):
            epoch, serial = cursor.traces.get(module, (-1, 0))
            reset = epoch != trace.epoch
            points = trace.since(0 if reset else serial)
            if reset or points:
                traces[str(module)] = {
                    "epoch": trace.epoch,
                    "reset": reset,
                    "points": [list(p[1:]) for p in points],
                }
            cursor.traces[module] = (trace.epoch, trace.serial)
        out["traces"] = traces
        out["samples"] = {str(m): tr.samples for m, tr in sorted(self.traces.items())}
        return out
