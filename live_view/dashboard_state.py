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
    traces: dict[int, tuple[int, int]] = field(default_factory=dict)
    health_stamp: float | None = None
    sim_stamp: float | None = None


class DashboardState:
    """The supervisor's view, the event history and one :class:`Trace` per module that sends residuals.

    Not thread-safe: the service holds one lock around every call.
    """

    def __init__(self, bucket: float = 0.02, window: float = 10.0, events_kept: int = EVENTS_KEPT) -> None:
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
        """The supervisor did not answer: its last view stays, marked as old by ``why``."""
        self.supervisor_error = why
        self.health_stamp = self.health_stamp if self.health is not None else now

    def on_sim(self, state: dict[str, Any] | None, now: float) -> None:
        """The simulated bus's state (``SimState`` as JSON), or ``None`` when no simulator answers."""
        self.sim = state
        self.sim_stamp = now

    def on_events(self, events: list[dict[str, Any]], from_history: bool = False) -> None:
        """Events (``EventMsg`` as JSON) from the live stream or (``from_history``) the history, in any order.

        One the dashboard holds already is skipped. A live event past a gap in ``seq`` (one the dashboard
        missed) asks for the history (:meth:`needs_history`); an answer of the history clears that.
        """
        newest = self.last_event_seq
        for ev in sorted(events, key=lambda x: int(x["seq"])):
            seq = int(ev["seq"])
            if seq in self._seqs:
                continue
            if len(self._events) == self.events_kept and seq < int(self._events[0][1]["seq"]):
                continue  # older than all the dashboard keeps
            if not from_history and newest > 0 and seq > newest + 1:
                self._events_gap = True
            self._arrival += 1
            bisect.insort(self._events, (seq, ev, self._arrival), key=lambda x: x[0])
            self._seqs.add(seq)
            newest = max(newest, seq)
            if len(self._events) > self.events_kept:
                self._seqs.discard(self._events.pop(0)[0])
        if from_history:
            self._events_gap = False

    @property
    def events(self) -> list[dict[str, Any]]:
        """The events held, oldest first."""
        return [ev for _, ev, _ in self._events]

    def count_rejected(self, what: str) -> None:
        self.rejected[what] = self.rejected.get(what, 0) + 1

    @property
    def last_event_seq(self) -> int:
        return self._events[-1][0] if self._events else 0

    def needs_history(self) -> bool:
        """Whether the event history should be asked (at start, or after a gap in the live stream)."""
        return self._events_gap

    # ---------------------------------------------------------------- the browsers
    def update(self, cursor: Cursor) -> dict[str, Any]:
        """What is new for the browser at ``cursor`` (which it advances); everything for a fresh cursor.

        Keys: ``health`` and ``sim`` (when they changed), ``supervisor_error``, ``events`` (those that came
        since the cursor, by seq: the browser sorts them in), ``traces`` (per module id: ``epoch``, ``reset``
        when the browser must start over, and ``points`` as ``[t, e, threshold, tau_f, tau_f_hat, fault]``),
        ``samples`` per module and ``rejected``.
        """
        out: dict[str, Any] = {"supervisor_error": self.supervisor_error, "rejected": dict(self.rejected)}
        if self.health is not None and cursor.health_stamp != self.health_stamp:
            out["health"] = self.health
            cursor.health_stamp = self.health_stamp
        if cursor.sim_stamp != self.sim_stamp:
            out["sim"] = self.sim
            cursor.sim_stamp = self.sim_stamp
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
