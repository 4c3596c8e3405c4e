"""When a latched fault's diagnosis is due, and the samples it is computed from.

One job of :class:`~module_agent.monitor.ModuleMonitor`: the diagnosis
(:func:`module_agent.core.diagnose_flag`) runs off the sample path, on samples kept here. Before a flag the last
:data:`RING` samples' ``(t, e, tau_cmd, qd, tau_s)`` go round a ring; at the flag that latches, the ring's rows
start the rows after the flag, and every sample is added for ``end_watch`` seconds more. :meth:`job` hands out a
copy when a look is due (``fit_span`` after the flag, then every ``recheck`` seconds of sample time, to see
whether the fault ended); the caller runs it where it likes (the service: its process's diagnosis queue) and
:meth:`apply` takes the result back. The latch never depends on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mrr_contract.wire import DiagnosisMsg

from ..core import DetectorParams, Diagnosis, ModuleModel, diagnose_flag

__all__ = [
    "DiagnosisJob",
    "DiagnosisSchedule",
    "END_WATCH",
    "FIRST_FIT_SPAN",
    "RING",
    "diagnosis_message",
]

F64 = NDArray[np.float64]
Row = tuple[float, float, float, float, float]

# samples kept before a flag for its diagnosis: 6 s (the onset window and the baseline before it) at up to
# 1.3 kHz; past that rate, or when the flag comes sooner after the start, the window shrinks to what the ring holds
RING = 8192
# by default: how long after a flag the samples are kept to see the fault end, and the sample time after it
# before the first look (its first fit's span) [s]
END_WATCH = 10.0
FIRST_FIT_SPAN = 0.3


def diagnosis_message(d: Diagnosis) -> DiagnosisMsg:
    """The wire form of the core's :class:`~module_agent.core.Diagnosis` (an unbounded interval is none)."""
    return DiagnosisMsg(
        kind=d.kind,  # type: ignore[arg-type]  # one of DIAGNOSED_KINDS (a test holds the two lists equal)
        onset=d.onset,
        zeta=d.zeta,
        zeta_ci=d.zeta_ci if math.isfinite(d.zeta_ci) else None,
        parameter=d.parameter,
        explained=min(max(d.explained, 0.0), 1.0),
        ended=d.ended,
        end=d.end,
        # -inf (not bounded from below by the samples) as none, the wire's numbers being finite
        onset_earliest=d.onset_earliest if math.isfinite(d.onset_earliest) else None,
        onset_latest=d.onset_latest if math.isfinite(d.onset_latest) else None,
    )


@dataclass(frozen=True)
class DiagnosisJob:
    """What :func:`~module_agent.core.diagnose_flag` needs for one latched fault, copied out of the monitor."""

    detection_time: float
    t: F64
    e: F64
    tau_cmd: F64
    qd: F64
    tau_s: F64
    model: ModuleModel
    params: DetectorParams
    fit_span: float
    first: bool = False  # the module's first look at this fault (a later one: whether it has ended)

    def run(self) -> Diagnosis | str:
        """The diagnosis, or why there is none (too few samples before the flag: the window and the baseline
        shrink to what the samples cover, down to 0.6 s)."""
        try:
            return diagnose_flag(
                self.t,
                self.e,
                self.qd,
                self.tau_s,
                self.tau_cmd,
                self.model,
                self.params,
                self.detection_time,
                first_fit=self.fit_span,
            )
        except ValueError as exc:
            return str(exc)
        except Exception as exc:  # a defect must not leave the fault "pending" in silence: it is said instead
            return f"the diagnosis failed ({type(exc).__name__}: {exc})"


def _ring_of_tuples() -> list[Row]:
    return [(0.0, 0.0, 0.0, 0.0, 0.0)] * RING


@dataclass
class DiagnosisSchedule:
    """The kept samples, the looks due and the diagnosis had.

    Args:
        fit_span: sample time after the flag before the first look (its first fit's span; a later look fits up
            to 1 s after the flag, or to the fault's end) [s].
        recheck: sample time between two looks at whether the fault ended [s].
        end_watch: how long after the flag the samples are kept to see the fault end [s].
    """

    fit_span: float = FIRST_FIT_SPAN
    recheck: float = 1.0
    end_watch: float = END_WATCH
    diagnosis: DiagnosisMsg | None = None
    note: str = ""  # why there is no diagnosis
    # where its pending diagnosis waits (its process's queue: "queued behind 3 other module(s)"), said with it
    wait: str = ""
    # the last RING samples before a flag, ring_n written so far: a list of tuples (storing a tuple costs a fifth
    # of writing a numpy row), or the compiled lane's (RING, 5) array, which it writes too
    ring: list[Row] | F64 = field(default_factory=_ring_of_tuples, repr=False, compare=False)
    ring_n: int = 0
    # after the flag: the ring's rows then every sample's up to watch_until, since_n of them written
    since: F64 = field(default_factory=lambda: np.zeros((0, 5)), repr=False, compare=False)
    since_n: int = 0
    next_look: float = math.inf  # the sample time of the next look due [s]
    watch_until: float = -math.inf  # samples after a flag are kept up to this sample time [s]

    def keep(self, row: Row, latched: bool) -> None:
        """One accepted sample's row: into the ring, or once latched into the rows after the flag."""
        if not latched:
            self.ring[self.ring_n % RING] = row
            self.ring_n += 1
        elif row[0] <= self.watch_until:
            if self.since_n == len(self.since):
                self.since = np.concatenate([self.since, np.empty((max(len(self.since), 1024), 5))])
            self.since[self.since_n] = row
            self.since_n += 1

    def latched(self, t: float) -> None:
        """The flag at ``t`` [s] latched: the ring, oldest first, up to the flagged sample (its last row), starts
        the rows after it, with room for ``end_watch`` of samples at up to 2 kHz (more: :meth:`keep` makes it)."""
        self.diagnosis, self.note, self.wait = None, "", ""
        self.next_look, self.watch_until = t + self.fit_span, t + self.end_watch
        n = min(self.ring_n, RING)
        start = self.ring_n - n
        since = np.empty((n + int(self.end_watch * 2000.0) + 1, 5))
        ring = self.ring
        if isinstance(ring, np.ndarray):
            since[:n] = ring[np.arange(start, self.ring_n) % RING]
        elif n:
            since[:n] = [ring[k % RING] for k in range(start, self.ring_n)]
        self.since, self.since_n = since, n
        self.ring_n = 0

    @property
    def pending(self) -> bool:
        """Whether a look is still to come."""
        return self.next_look < math.inf

    def job(
        self, last_t: float | None, detection_time: float, model: ModuleModel, params: DetectorParams
    ) -> DiagnosisJob | None:
        """A copy of what the diagnosis needs when a look is due at the last sample's time ``last_t`` [s] (else
        ``None``); the next look ``recheck`` later, none once the samples are no longer kept."""
        if last_t is None or last_t < self.next_look:
            return None
        self.next_look = last_t + self.recheck
        if last_t - detection_time > self.end_watch + self.recheck:
            self.next_look = math.inf  # nothing kept since the last look
        rows = self.since[: self.since_n].copy()
        first = self.diagnosis is None and not self.note
        return DiagnosisJob(
            detection_time,
            rows[:, 0],
            rows[:, 1],
            rows[:, 2],
            rows[:, 3],
            rows[:, 4],
            model,
            params,
            self.fit_span,
            first,
        )

    def apply(self, job: DiagnosisJob, result: Diagnosis | str) -> bool:
        """A look's result; ``True`` when the diagnosis changed. Once the fault is seen to have ended, or no
        diagnosis can be had, no more looks are due."""
        self.wait = ""
        if isinstance(result, str):
            changed = self.note != result or self.diagnosis is not None
            self.diagnosis, self.note = None, result
            self.next_look = math.inf  # more samples after the flag do not bring back those before it
            return changed
        try:
            msg = diagnosis_message(result)
        except ValueError as exc:  # a non-finite estimate: said, not published
            return self.apply(job, f"the diagnosis is not finite ({exc})")
        changed = msg != self.diagnosis
        self.diagnosis, self.note = msg, ""
        if msg.ended:
            self.next_look = math.inf
        return changed

    def reset(self) -> None:
        """The fault cleared: its diagnosis and rows gone, no look due; the ring starts again."""
        self.diagnosis, self.note, self.wait = None, "", ""
        self.since, self.since_n = np.zeros((0, 5)), 0
        self.next_look, self.watch_until = math.inf, -math.inf
