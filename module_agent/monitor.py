"""A module agent's logic, without the transport: decode, validate, detect, latch, report health.

The service (:mod:`module_agent.service`) feeds it payloads and the wall clock; nothing
here reads a clock or touches Zenoh, so tests drive it directly. With numba installed the usual sample
takes the compiled lane (:func:`module_agent._kernels.lane_step`: the same rules, one call), a latched module's
included, any other the pure path below.

Health levels (ROS ``diagnostic_msgs``): ERROR while a fault is latched; STALE when no
sample arrived for ``stale_timeout``; WARN when samples were rejected since the last
report, or the agent does not keep up with them (:data:`LAG_WARN`, :data:`MISSED_WARN`);
OK otherwise. The detector's state is ``converging`` (before ``t_c``), ``monitoring`` or
``fault``. A flagged fault stays latched, with its detection time, until :meth:`ModuleMonitor.reset`.

The diagnosis of a latched fault (:func:`module_agent.core.diagnose_flag`) is computed off the
sample path: the monitor keeps the last samples' ``(t, e, tau_cmd, qd, tau_s)`` in a ring, and,
once a flag rose, every sample for ``end_watch`` seconds more; :meth:`ModuleMonitor.diagnosis_job`
hands out a copy when one is due (``fit_span`` after the flag, then every ``recheck`` seconds
of sample time to see whether the fault ended), the caller runs it where it likes (the
service: on a thread of its own), and :meth:`ModuleMonitor.apply_diagnosis` takes the
result back. The latch never depends on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrr_contract.errors import NonFiniteSampleError, SampleError, SampleOrderError
from mrr_contract.wire import (
    DetectorState,
    DiagnosisMsg,
    HealthMsg,
    Level,
    WireError,
    decode_sample_fields,
    describe_diagnosis,
    encode_residual,
)

from . import compiled
from .core import FLAG_GAP, Detector, DetectorParams, Diagnosis, FaultDetector, ModuleModel, diagnose_flag
from .kernel_layout import (
    C_LEN,
    L_CONST,
    L_STATE,
    LANE_CONVERGING,
    LANE_DUE,
    LANE_FORM,
    LANE_ROWS,
    MONITOR_RECORD,
    S_LEN,
    residual_view,
)

__all__ = [
    "DiagnosisJob",
    "FLAG_GAP",
    "LAG_WARN",
    "MISSED_WARN",
    "ModuleMonitor",
    "REJECT_KINDS",
    "RING",
    "diagnosis_message",
]

# WARN when a sample is handled more than this long after its publisher stamped it [s]: far above loopback's
# transport (~1 ms) and a busy moment's queue (tens of ms), half the default stale timeout
LAG_WARN = 0.5
# WARN when more than this share of the samples due since the last report never arrived (seq gaps): a few lost on
# a busy network are not an alarm, a steady loss is
MISSED_WARN = 0.01

# samples in a row not in the lane's form (each a trip to the lane and back) before it sits out LANE_PAUSE
LANE_MISSES = 3
LANE_PAUSE = 1000

# every kind of refused sample the agent counts
REJECT_KINDS = ("not_msgpack", "malformed", "non_finite", "out_of_range", "out_of_order", "duplicate")


F64 = NDArray[np.float64]

# samples kept before a flag for its diagnosis: 6 s (the onset window and the baseline before it) at up to
# 1.3 kHz; past that rate, or when the flag comes sooner after the start, the window shrinks to what the ring holds
RING = 8192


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


@dataclass
class ModuleMonitor:
    """One module's detector behind the wire.

    Args:
        module: module id.
        detector: the module's detector (any :class:`~module_agent.core.Detector`).
        stale_timeout: seconds without an accepted sample before STALE [s].
        fit_span: sample time after the flag before the first diagnosis (its first fit's span; a later look
            fits up to 1 s after the flag, or to the fault's end) [s].
        recheck: sample time between two looks at whether the fault ended [s].
        end_watch: how long after the flag the samples are kept to see the fault end [s].
        residual_every: publish one residual per this many accepted samples, the one of largest ``|e|`` among
            them, and at once a sample whose flag differs from the one before (1: every residual).
        compiled: take the usual sample on the compiled lane when it can run here (numba installed, a
            :class:`~module_agent.core.FaultDetector`): decoding, the checks, the detector, the ring and the
            residual window in one compiled call, the same numbers as the pure path (a test holds them equal);
            a latched module's samples too (the rows after its flag and its flag episodes), so that a host
            whose every module flags keeps up. Any other sample, the flag that latches, and every other method
            go the pure way; a method that reads the state first takes it back from the lane (:meth:`sync`).
            While the lane holds it, ``detector``'s own fields are those of its last :meth:`sync`.
    """

    module: int
    detector: Detector
    stale_timeout: float = 1.0
    fit_span: float = 0.3
    recheck: float = 1.0
    end_watch: float = 10.0
    residual_every: int = 1
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_KINDS, 0))
    samples: int = 0
    _missed: int = 0
    _last_seq: int | None = None
    last_rx: float | None = None
    _last_t: float | None = None
    fault_latched: bool = False
    detection_time: float | None = None
    _last_flag_t: float | None = None
    _longest_flag: float = 0.0
    diagnosis: DiagnosisMsg | None = None
    diagnosis_note: str = ""
    # where its pending diagnosis waits (its process's queue: "queued behind 3 other module(s)"), said with it
    diagnosis_wait: str = ""
    _rejected_since_report: int = 0
    last_reject: str = ""
    # since the last report: the largest lag behind the publisher's timestamps (None: no stamped sample), the
    # samples accepted and the seq numbers skipped
    _lag_max: float | None = None
    _accepted_since_report: int = 0
    _missed_since_report: int = 0
    # (t, e, tau_cmd, qd, tau_s) of the last RING samples, _ring_n written so far; after a flag, every sample. A
    # list of tuples (storing a tuple costs a fifth of writing a numpy row), or the lane's (RING, 5) array it shares
    _ring: list[tuple[float, float, float, float, float]] | F64 = field(
        default_factory=lambda: [(0.0, 0.0, 0.0, 0.0, 0.0)] * RING, repr=False, compare=False
    )
    _ring_n: int = 0
    # after a flag: its (t, e, tau_cmd, qd, tau_s) rows, the ring's before it then every sample's up to
    # _watch_until, _since_n of them written (the lane writes them too)
    _since: F64 = field(default_factory=lambda: np.zeros((0, 5)), repr=False, compare=False)
    _since_n: int = 0
    _next_look: float = math.inf  # sample time of the next diagnosis due
    _watch_until: float = -math.inf  # samples after a flag are kept up to this sample time
    _episode_start: float = 0.0  # first flagged sample of the current flag episode [s]
    # decimated residuals (residual_every > 1): the window's samples so far, its largest |e| and that residual
    _window_n: int = 0
    _window_peak: float = -1.0
    _window_best: tuple[Any, ...] | None = None
    _last_flag: bool = False
    compiled: bool = True
    # the compiled lane (None: off, or not taking samples now): its array (kernel_layout's L_* rows) and the record
    # of this monitor's fields it keeps meanwhile (MONITOR_RECORD), the kernel, whether the detector was converging
    # at its last sample; whether it can run at all (decided at construction)
    _lane: F64 | None = field(default=None, repr=False, compare=False)
    _lane_buf: F64 | None = field(default=None, repr=False, compare=False)
    _record: NDArray[np.void] | None = field(default=None, repr=False, compare=False)
    _residual: F64 = field(default_factory=lambda: np.zeros(11), repr=False, compare=False)  # its best_* fields
    _lane_step: Any = field(default=None, repr=False)
    _lane_converging: bool = False
    _lane_able: bool = False
    # samples in a row the lane found not in its form, and the samples it is to sit out
    _lane_misses: int = 0
    _lane_pause: int = 0

    def on_payload(self, payload: bytes, now: float, lag: float | None = None) -> bytes | None:
        """Process one payload received at time ``now``; the encoded residual to publish, or ``None``
        (refused, or with ``residual_every > 1`` none due).

        Args:
            lag: how long after its publisher stamped it the sample is handled [s], when it carries a
                timestamp (the service reads Zenoh's); the health reports the largest since the last report.
        """
        lane = self._lane
        if lane is None and self._lane_able:
            if self._lane_pause:
                self._lane_pause -= 1
            else:
                lane = self._enter_lane()
        if lane is not None:
            # a NaN lag counts as 0 on the pure path (the largest since the report becomes at least 0)
            code = self._lane_step(
                lane,
                self._record,
                self._ring,
                self._since,
                payload,
                math.nan if lag is None else (0.0 if math.isnan(lag) else lag),
            )
            if code >= 0:
                self.samples += 1
                self.last_rx = now
                self._lane_converging = bool(code & LANE_CONVERGING)
                self._lane_misses = 0
                if code & LANE_DUE:
                    t, seq, e, thr, tau_f, tau_f_hat, *theta, flag = self._residual.tolist()
                    return encode_residual(self.module, t, int(seq), e, thr, flag != 0.0, tau_f, tau_f_hat, theta)
                return None
            self.sync()  # not the usual sample, a refused one, or the flag that latches: the pure path takes it
            self._lane_misses = self._lane_misses + 1 if code == LANE_FORM else 0
            if self._lane_misses >= LANE_MISSES:
                # a publisher whose samples are not in the usual form (ints for floats, float32): each would cost
                # the trip to the lane and back (~30 us) for nothing, so the pure path takes the next ones alone
                self._lane_pause, self._lane_misses = LANE_PAUSE, 0
        try:
            t, seq, _q, qd, tau_cmd, tau_s = decode_sample_fields(payload)
        except WireError as exc:
            self._reject(exc.kind, exc.detail)
            return None
        if self._last_seq is not None:
            if seq == self._last_seq:
                self._reject("duplicate", f"seq {seq} again")
                return None
            if seq < self._last_seq:
                self._reject("out_of_order", f"seq {seq} after {self._last_seq}")
                return None
        det = self.detector
        try:
            flag = det.step(t, qd, tau_s, tau_cmd)
        except SampleOrderError as exc:
            self._reject("out_of_order", str(exc))
            return None
        except NonFiniteSampleError as exc:
            self._reject("non_finite", str(exc))
            return None
        except SampleError as exc:  # beyond max_abs_input, or a state that would turn non-finite
            self._reject("out_of_range", str(exc))
            return None
        self.samples += 1
        self._accepted_since_report += 1
        if self._last_seq is not None and seq != self._last_seq + 1:
            # a gap in seq: samples lost on the way, refused, or never sent
            self._missed += seq - self._last_seq - 1
            self._missed_since_report += seq - self._last_seq - 1
        if lag is not None and (self._lag_max is None or lag > self._lag_max):
            self._lag_max = lag if lag > 0.0 else 0.0  # a clock a little ahead of the publisher's: no lag
        self._last_t = t
        self._last_seq = seq
        self.last_rx = now
        e = det.e
        if self.fault_latched:
            if t <= self._watch_until:
                self._keep_since((t, e, tau_cmd, qd, tau_s))
        else:
            self._ring[self._ring_n % RING] = (t, e, tau_cmd, qd, tau_s)
            self._ring_n += 1
        if flag:
            if not self.fault_latched:
                self._latch(t)
            elif self._last_flag_t is None or t - self._last_flag_t > FLAG_GAP:
                self._episode_start = t  # a new episode (or the first since a checkpoint without one)
            else:
                self._longest_flag = max(self._longest_flag, t - self._episode_start)
            self._last_flag_t = t
        if self.residual_every == 1:
            return encode_residual(
                self.module, t, seq, det.e, det.threshold, flag, det.tau_f, det.tau_f_hat, det.theta_hat
            )
        return self._decimated(t, seq, flag)

    def __post_init__(self) -> None:
        # whether the compiled lane can take this monitor's samples, decided once
        kernel = compiled.lane_kernel() if self.compiled else None
        det = self.detector
        if kernel is None or type(det) is not FaultDetector:
            return
        self._lane_able, self._lane_step = True, kernel
        self._ring = np.zeros((RING, 5))  # the lane writes it too
        # what stays as it is: the detector's constants, residual_every, the threshold's kind and t_c
        L = self._lane_buf = np.zeros((LANE_ROWS, C_LEN))
        L[L_CONST] = compiled.constants(det)
        self._record = np.zeros(1, dtype=MONITOR_RECORD)
        self._residual = residual_view(self._record)
        m = self._record[0]
        m["every"] = self.residual_every
        m["dead_zone"], m["t_c"] = det.thresholds.mode == "dead_zone", det.thresholds.t_c

    # ---------------------------------------------------------------- the compiled lane
    def _enter_lane(self) -> F64 | None:
        """The pure path's state onto the lane; ``None`` when the lane cannot take the next sample (a seq past
        2**53)."""
        if self._last_seq is not None and self._last_seq >= 2**53:
            return None
        det = self.detector
        L, record = self._lane_buf, self._record
        assert isinstance(det, FaultDetector) and L is not None and record is not None
        L[L_STATE, :S_LEN] = compiled.state_row(det)
        m = record[0]
        m["cur"] = L_STATE
        m["seq"] = -1 if self._last_seq is None else self._last_seq
        m["t"] = math.nan if self._last_t is None else self._last_t
        m["accepted_since"], m["missed_since"] = self._accepted_since_report, self._missed_since_report
        m["missed"], m["ring_n"] = self._missed, self._ring_n
        m["lag"] = math.nan if self._lag_max is None else self._lag_max
        m["window_n"], m["peak"], m["last_flag"] = self._window_n, self._window_peak, self._last_flag
        if self._window_best is not None:
            _m, t, seq, e, thr, flag, tau_f, tau_f_hat, theta = self._window_best
            m["best_t"], m["best_seq"], m["best_e"], m["best_threshold"] = t, seq, e, thr
            m["best_flag"], m["best_tau_f"], m["best_tau_f_hat"], m["best_theta"] = flag, tau_f, tau_f_hat, theta
        m["latched"], m["watch_until"], m["since_n"] = self.fault_latched, self._watch_until, self._since_n
        m["last_flag_t"] = math.nan if self._last_flag_t is None else self._last_flag_t
        m["episode_start"], m["longest_flag"] = self._episode_start, self._longest_flag
        self._lane_converging = det.converging
        self._lane = L
        return L

    def sync(self) -> None:
        """Take the state back from the compiled lane (if it holds it): the detector and the fields as the pure
        path would have left them. Every method and property that reads or changes what the lane holds does it
        first; a caller that reads ``detector`` itself (a checkpoint, a status reply) calls it. The next usual
        sample goes back to the lane."""
        L, record = self._lane, self._record
        if L is None or record is None:
            return
        self._lane = None
        m = record[0]
        compiled.set_state_row(self.detector, L[int(m["cur"]), :S_LEN])  # type: ignore[arg-type]
        self._last_seq = None if m["seq"] < 0 else int(m["seq"])
        self._last_t = None if math.isnan(m["t"]) else float(m["t"])
        self._accepted_since_report, self._missed_since_report = int(m["accepted_since"]), int(m["missed_since"])
        self._missed, self._ring_n = int(m["missed"]), int(m["ring_n"])
        self._lag_max = None if math.isnan(m["lag"]) else float(m["lag"])
        self._window_n, self._window_peak, self._last_flag = int(m["window_n"]), float(m["peak"]), bool(m["last_flag"])
        if self._window_n:
            self._window_best = (
                self.module,
                float(m["best_t"]),
                int(m["best_seq"]),
                float(m["best_e"]),
                float(m["best_threshold"]),
                bool(m["best_flag"] != 0.0),
                float(m["best_tau_f"]),
                float(m["best_tau_f_hat"]),
                tuple(m["best_theta"].tolist()),
            )
        else:
            self._window_best = None
        self._since_n = int(m["since_n"])
        self._last_flag_t = None if math.isnan(m["last_flag_t"]) else float(m["last_flag_t"])
        self._episode_start, self._longest_flag = float(m["episode_start"]), float(m["longest_flag"])

    def _decimated(self, t: float, seq: int, flag: bool) -> bytes | None:
        """One residual per ``residual_every`` samples, the window's largest ``|e|``; a flag's change at once."""
        if flag != self._last_flag:
            # a flag rising or falling is news: out now, and a new window from the next sample
            self._last_flag = flag
            self._window_n, self._window_peak, self._window_best = 0, -1.0, None
            return encode_residual(*self._residual_fields(t, seq, flag))
        a = abs(self.detector.e)
        if a > self._window_peak:  # the fields taken only for a new peak: this runs on every sample
            self._window_peak, self._window_best = a, self._residual_fields(t, seq, flag)
        self._window_n += 1
        if self._window_n < self.residual_every or self._window_best is None:
            return None
        best = self._window_best
        self._window_n, self._window_peak, self._window_best = 0, -1.0, None
        return encode_residual(*best)

    def _residual_fields(self, t: float, seq: int, flag: bool) -> tuple[Any, ...]:
        det = self.detector
        return (self.module, t, seq, det.e, det.threshold, flag, det.tau_f, det.tau_f_hat, det.theta_hat)

    def _reject(self, kind: str, detail: str) -> None:
        self.rejected[kind] = self.rejected.get(kind, 0) + 1
        self._rejected_since_report += 1
        self.last_reject = f"{kind}: {detail}"

    def source_rejected(self, kind: str, count: int, detail: str) -> None:
        """``count`` samples its source could not make (a ROS 2 state without its effort, ...), counted under
        ``kind`` in the health's ``rejected`` beside the monitor's own reasons."""
        if count > 0:
            self.rejected[kind] = self.rejected.get(kind, 0) + count
            self._rejected_since_report += count
            self.last_reject = f"{kind}: {detail}"

    def _latch(self, t: float) -> None:
        self.fault_latched = True
        self.detection_time = t
        self._last_flag_t, self._episode_start, self._longest_flag = t, t, 0.0
        self.diagnosis, self.diagnosis_note = None, ""
        self.diagnosis_wait = ""
        self._next_look = t + self.fit_span
        self._watch_until = t + self.end_watch
        # the ring, oldest first, up to the flagged sample (its last row), with room after it for end_watch of
        # samples at up to 2 kHz (more: _keep_since makes it)
        n = min(self._ring_n, RING)
        start = self._ring_n - n
        since = np.empty((n + int(self.end_watch * 2000.0) + 1, 5))
        ring = self._ring
        if isinstance(ring, np.ndarray):
            since[:n] = ring[np.arange(start, self._ring_n) % RING]
        else:
            since[:n] = [ring[k % RING] for k in range(start, self._ring_n)] or np.zeros((0, 5))
        self._since, self._since_n = since, n
        self._ring_n = 0

    def _keep_since(self, row: tuple[float, float, float, float, float]) -> None:
        """One more row after the flag (the pure path's; the lane writes its own)."""
        if self._since_n == len(self._since):
            self._since = np.concatenate([self._since, np.empty((max(len(self._since), 1024), 5))])
        self._since[self._since_n] = row
        self._since_n += 1

    def diagnosis_job(self) -> DiagnosisJob | None:
        """A copy of what the latched fault's diagnosis needs, when one is due (else ``None``).

        Due ``fit_span`` after the flag, then every ``recheck`` seconds while the fault has not ended and the
        samples are still kept (``end_watch``).
        """
        self.sync()
        if not self.fault_latched or self._last_t is None or self._last_t < self._next_look:
            return None
        det_t = self.detection_time
        assert det_t is not None
        self._next_look = self._last_t + self.recheck
        if self._last_t - det_t > self.end_watch + self.recheck:
            self._next_look = math.inf  # nothing kept since the last look
        rows = self._since[: self._since_n].copy()
        det = self.detector
        return DiagnosisJob(
            det_t, rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4], det.model, det.params, self.fit_span
        )

    def apply_diagnosis(self, job: DiagnosisJob, result: Diagnosis | str) -> bool:
        """Take a job's result; ``True`` when the diagnosis changed (a health report is due).

        A result for a fault since reset (another detection time) is dropped. Once the fault is seen to
        have ended, no more looks are due.
        """
        if not self.fault_latched or job.detection_time != self.detection_time:
            return False
        self.diagnosis_wait = ""
        if isinstance(result, str):
            changed = self.diagnosis_note != result or self.diagnosis is not None
            self.diagnosis, self.diagnosis_note = None, result
            self._next_look = math.inf  # more samples after the flag do not bring back those before it
            return changed
        try:
            msg = diagnosis_message(result)
        except ValueError as exc:  # a non-finite estimate: said, not published
            return self.apply_diagnosis(job, f"the diagnosis is not finite ({exc})")
        changed = msg != self.diagnosis
        self.diagnosis, self.diagnosis_note = msg, ""
        if msg.ended:
            self._next_look = math.inf
        return changed

    def restore_latch(
        self,
        latched: bool,
        detection_time: float | None,
        last_flag_t: float | None,
        longest_flag: float,
        diagnosis: DiagnosisMsg | None,
    ) -> None:
        """Resume a latch from a checkpoint. The samples behind its diagnosis are not kept, so the diagnosis stays
        as saved; the flag episode in progress is taken to start at its last flag."""
        self.sync()
        self.fault_latched, self.detection_time = latched, detection_time if latched else None
        self._last_flag_t, self._longest_flag = (last_flag_t, longest_flag) if latched else (None, 0.0)
        self._episode_start = last_flag_t if last_flag_t is not None else 0.0
        self.diagnosis = diagnosis if latched else None

    def reset(self) -> None:
        """Clear the latched fault and its diagnosis (the detector keeps its adapted estimate)."""
        self.sync()
        self.fault_latched = False
        self.detection_time = None
        self._last_flag_t, self._longest_flag = None, 0.0
        self.diagnosis, self.diagnosis_note = None, ""
        self.diagnosis_wait = ""
        self._since, self._since_n = np.zeros((0, 5)), 0
        self._next_look = math.inf
        self._watch_until = -math.inf

    # what the compiled lane holds while it takes the samples: read through sync()
    @property
    def missed(self) -> int:
        """Samples never received: the gaps in seq between accepted samples."""
        self.sync()
        return self._missed

    @missed.setter
    def missed(self, value: int) -> None:
        self.sync()
        self._missed = value

    @property
    def last_seq(self) -> int | None:
        """The seq of the last accepted sample."""
        self.sync()
        return self._last_seq

    @last_seq.setter
    def last_seq(self, value: int | None) -> None:
        self.sync()
        self._last_seq = value

    @property
    def last_t(self) -> float | None:
        """The sample time of the last accepted sample [s]."""
        self.sync()
        return self._last_t

    @last_t.setter
    def last_t(self, value: float | None) -> None:
        self.sync()
        self._last_t = value

    @property
    def last_flag_t(self) -> float | None:
        """The sample time of the latched fault's last flagged sample [s] (``None``: none)."""
        self.sync()
        return self._last_flag_t

    @last_flag_t.setter
    def last_flag_t(self, value: float | None) -> None:
        self.sync()
        self._last_flag_t = value

    @property
    def longest_flag(self) -> float:
        """The latched fault's longest flag episode so far [s]."""
        self.sync()
        return self._longest_flag

    @longest_flag.setter
    def longest_flag(self, value: float) -> None:
        self.sync()
        self._longest_flag = value

    @property
    def state(self) -> DetectorState:
        if self.fault_latched:
            return "fault"
        converging = self._lane_converging if self._lane is not None else self.detector.converging
        return "converging" if converging else "monitoring"

    def unchanged(self, last: tuple[DetectorState, bool, bool] | None) -> bool:
        """Whether a sample just accepted leaves the health ``last`` reported (``(state, latched, stale)``) as it was.

        The per-sample check of the agent, kept cheap: after a sample the module is not stale, so its level
        need not be computed.
        """
        return last is not None and not last[2] and last[1] == self.fault_latched and last[0] == self.state

    def level(self, now: float) -> Level:
        """Current level; ERROR outranks STALE, which outranks WARN."""
        self.sync()
        if self.fault_latched:
            return Level.ERROR
        if self.last_rx is None or now - self.last_rx > self.stale_timeout:
            return Level.STALE
        if self._rejected_since_report or self.behind():
            return Level.WARN
        return Level.OK

    def behind(self) -> str:
        """What says the agent does not keep up since the last report (empty when it does)."""
        self.sync()
        out = []
        if self._lag_max is not None and self._lag_max > LAG_WARN:
            out.append(f"behind its samples by {self._lag_max:.2f} s")
        due = self._accepted_since_report + self._missed_since_report
        if due and self._missed_since_report > MISSED_WARN * due:
            out.append(f"{self._missed_since_report} of {due} samples missed")
        return "; ".join(out)

    def health(self, now: float, stamp: float) -> HealthMsg:
        """The health report at wall time ``now`` (``stamp`` is what the message carries)."""
        self.sync()
        level = self.level(now)
        if level == Level.ERROR:
            if self.diagnosis is not None:
                text = describe_diagnosis(self.diagnosis, self.detection_time, full=False)
            elif self.diagnosis_note:
                text = f"fault flagged at t={self.detection_time:.3f} s; no diagnosis: {self.diagnosis_note}"
            elif self._next_look < math.inf:
                wait = f" ({self.diagnosis_wait})" if self.diagnosis_wait else ""
                text = f"fault flagged at t={self.detection_time:.3f} s; diagnosis pending{wait}"
            else:  # resumed from a checkpoint without one
                text = f"fault flagged at t={self.detection_time:.3f} s"
        elif level == Level.STALE:
            text = "no samples yet" if self.last_rx is None else f"no sample for {now - self.last_rx:.1f} s"
        elif level == Level.WARN:
            said = []
            if self._rejected_since_report:
                said.append(f"{self._rejected_since_report} sample(s) rejected; last: {self.last_reject}")
            if behind := self.behind():
                said.append(behind)
            text = "; ".join(said)
        else:
            text = self.state
        msg = HealthMsg(
            module=self.module,
            level=int(level),
            state=self.state,
            message=text,
            stamp=stamp,
            last_t=self._last_t,
            fault_latched=self.fault_latched,
            detection_time=self.detection_time,
            samples=self.samples,
            missed=self._missed,
            rejected=dict(self.rejected),
            last_flag_t=self._last_flag_t if self.fault_latched else None,
            longest_flag=self._longest_flag if self.fault_latched else 0.0,
            diagnosis=self.diagnosis,
            lag=self._lag_max,
            missed_recent=self._missed_since_report,
        )
        return msg

    def reported(self) -> None:
        """A health report went out: WARN for rejects, lag or missed samples lasts one report period."""
        self.sync()
        self._rejected_since_report = 0
        self._lag_max = None
        self._accepted_since_report = self._missed_since_report = 0
