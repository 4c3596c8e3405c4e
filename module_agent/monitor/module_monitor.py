"""One module's monitor: its parts, each a job, and the order a sample goes through them.

A payload is decoded and checked (:class:`~module_agent.monitor.intake.SampleIntake`), stepped through the
detector, kept for a diagnosis (:class:`~module_agent.monitor.diagnosis_schedule.DiagnosisSchedule`), latched
when flagged (:class:`~module_agent.monitor.latch.FaultLatch`) and thinned into the residuals to send
(:class:`~module_agent.monitor.thinning.ResidualThinning`, or every one batched:
:class:`~module_agent.monitor.batching.ResidualBatch`); the health is made from them
(:func:`~module_agent.monitor.health.health_report`). With numba the usual sample takes the compiled lane
(:class:`~module_agent.monitor.lane.CompiledLane`) for all of it at once.
"""

from __future__ import annotations

import math

from mrr_contract.errors import NonFiniteSampleError, SampleError, SampleOrderError
from mrr_contract.wire import DetectorState, DiagnosisMsg, HealthMsg, Level, WireError, decode_sample_fields

from ..compiled import lane_kernel
from ..core import Detector, Diagnosis, FaultDetector
from ..kernel_layout import LANE_CONVERGING, LANE_DUE
from .batching import ResidualBatch
from .diagnosis_schedule import END_WATCH, FIRST_FIT_SPAN, DiagnosisJob, DiagnosisSchedule
from .health import health_report, level_of
from .intake import SampleIntake
from .lane import CompiledLane
from .latch import FaultLatch
from .thinning import ResidualThinning, residual_row

__all__ = ["ModuleMonitor"]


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
        residual_batch: publish every residual, this many to a message (a
            :class:`~mrr_contract.wire.ResidualBatchMsg`), a batch ending at once with a sample whose flag differs
            from the one before (1: one :class:`~mrr_contract.wire.ResidualMsg` per residual); not with
            ``residual_every``.
        compiled: take the usual sample on the compiled lane when it can run here (numba installed, a
            :class:`~module_agent.core.FaultDetector`): decoding, the checks, the detector, the kept rows and
            the residual window in one compiled call, the same numbers as the pure path (a test holds them
            equal); a latched module's samples too (the rows after its flag and its flag episodes), so that a
            host whose every module flags keeps up. Any other sample, the flag that latches, and every other
            method go the pure way; a method that reads the state first takes it back from the lane
            (:meth:`sync`). While the lane holds it, ``detector``'s own fields are those of its last
            :meth:`sync`.
    """

    def __init__(
        self,
        module: int,
        detector: Detector,
        stale_timeout: float = 1.0,
        fit_span: float = FIRST_FIT_SPAN,
        recheck: float = 1.0,
        end_watch: float = END_WATCH,
        residual_every: int = 1,
        compiled: bool = True,
        residual_batch: int = 1,
    ) -> None:
        if residual_batch > 1 and residual_every > 1:
            raise ValueError(
                f"residual_batch {residual_batch} and residual_every {residual_every}: batch every residual, or "
                "thin them, not both"
            )
        self.module, self.detector, self.stale_timeout = module, detector, stale_timeout
        self.intake = SampleIntake()
        self.latch = FaultLatch()
        self.schedule = DiagnosisSchedule(fit_span, recheck, end_watch)
        self.thinning = ResidualThinning(residual_every)
        # whether an accepted sample may have changed the state (converging, monitoring, latched) since the caller
        # last cleared it: the lane's samples set it only when they change it, so that its caller need not compute
        # the state after each of them (unchanged)
        self.news = False
        self.batch = ResidualBatch(residual_batch) if residual_batch > 1 else None
        # the compiled lane, decided once: None where it cannot run (no numba, another detector, compiled=False)
        kernel = lane_kernel() if compiled and type(detector) is FaultDetector else None
        self.lane = (
            CompiledLane(detector, residual_every, kernel, self.schedule, module, residual_batch)  # type: ignore[arg-type]
            if kernel is not None
            else None
        )

    # ---------------------------------------------------------------- a sample
    def on_payload(self, payload: bytes, now: float, lag: float | None = None) -> bytes | None:
        """Process one payload received at time ``now``; the encoded residual to publish, or ``None``
        (refused, or with ``residual_every > 1`` none due); with ``residual_batch > 1`` the encoded batch
        when one is due.

        Args:
            lag: how long after its publisher stamped it the sample is handled [s], when it carries a
                timestamp (the service reads Zenoh's); the health reports the largest since the last report.
        """
        lane, intake, schedule = self.lane, self.intake, self.schedule
        if lane is not None:
            if not lane.active:
                if lane.pause:
                    lane.pause -= 1
                else:
                    lane.enter(self.detector, intake, self.latch, schedule, self.thinning, self.batch)  # type: ignore[arg-type]
            if lane.active:
                # a NaN lag counts as 0 on the pure path (the largest since the report becomes at least 0)
                code = lane.kernel(
                    lane.L,
                    lane.record_bytes,
                    schedule.ring,
                    schedule.since,
                    lane.batch,
                    lane.buf,
                    payload,
                    math.nan if lag is None else (0.0 if math.isnan(lag) else lag),
                )
                if code >= 0:
                    intake.samples += 1
                    intake.last_rx = now
                    converging = bool(code & LANE_CONVERGING)
                    if converging != lane.converging:
                        lane.converging = converging
                        self.news = True
                    lane.misses = 0
                    if not code & LANE_DUE:
                        return None
                    return lane.residual(self.module) if self.batch is None else lane.encoded_batch()
                self.sync()  # not the usual sample, a refused one, or the flag that latches: the pure path's
                lane.refused(code)
        try:
            t, seq, _q, qd, tau_cmd, tau_s = decode_sample_fields(payload)
        except WireError as exc:
            intake.reject(exc.kind, exc.detail)
            return None
        order = intake.out_of_order(seq)
        if order is not None:
            intake.reject(*order)
            return None
        det = self.detector
        try:
            flag = det.step(t, qd, tau_s, tau_cmd)
        except SampleOrderError as exc:
            intake.reject("out_of_order", str(exc))
            return None
        except NonFiniteSampleError as exc:
            intake.reject("non_finite", str(exc))
            return None
        except SampleError as exc:  # beyond max_abs_input, or a state that would turn non-finite
            intake.reject("out_of_range", str(exc))
            return None
        intake.accept(t, seq, lag, now)
        self.news = True  # the pure path's samples are few: its caller looks at the state after each
        schedule.keep((t, det.e, tau_cmd, qd, tau_s), self.latch.latched)
        if flag and self.latch.flag(t):
            schedule.latched(t)
        if self.batch is not None:
            return self.batch.offer(self.module, residual_row(det, t, seq, flag))
        return self.thinning.offer(self.module, det, t, seq, flag)

    def flush_residuals(self) -> bytes | None:
        """The batch of residuals not yet sent, encoded (``None``: none, or not batching): the agent's heartbeat
        and its close send it, so that a stream that stops leaves no residual unsent."""
        if self.batch is None:
            return None
        self.sync()  # the lane holds the batch while it takes the samples
        return self.batch.flush(self.module)

    def sync(self) -> None:
        """Take the state back from the compiled lane (if it holds it): the detector and the parts as the pure
        path would have left them. Every method and property that reads or changes what the lane holds does it
        first; a caller that reads ``detector`` itself (a checkpoint, a status reply) calls it. The next usual
        sample goes back to the lane."""
        lane = self.lane
        if lane is not None and lane.active:
            lane.leave(self.module, self.detector, self.intake, self.latch, self.schedule, self.thinning, self.batch)  # type: ignore[arg-type]

    def source_rejected(self, kind: str, count: int, detail: str) -> None:
        """``count`` samples its source could not make (a ROS 2 state without its effort, ...), counted under
        ``kind`` in the health's ``rejected`` beside the monitor's own reasons."""
        if count > 0:
            self.intake.reject(kind, detail, count)

    # ---------------------------------------------------------------- the latched fault and its diagnosis
    def diagnosis_job(self) -> DiagnosisJob | None:
        """A copy of what the latched fault's diagnosis needs, when one is due (else ``None``).

        Due ``fit_span`` after the flag, then every ``recheck`` seconds while the fault has not ended and the
        samples are still kept (``end_watch``).
        """
        self.sync()
        latch = self.latch
        if not latch.latched or latch.detection_time is None:
            return None
        det = self.detector
        return self.schedule.job(self.intake.last_t, latch.detection_time, det.model, det.params)

    def apply_diagnosis(self, job: DiagnosisJob, result: Diagnosis | str) -> bool:
        """Take a job's result; ``True`` when the diagnosis changed (a health report is due).

        A result for a fault since reset (another detection time) is dropped. Once the fault is seen to
        have ended, no more looks are due.
        """
        if not self.latch.latched or job.detection_time != self.latch.detection_time:
            return False
        return self.schedule.apply(job, result)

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
        self.latch.restore(latched, detection_time, last_flag_t, longest_flag)
        self.schedule.diagnosis = diagnosis if latched else None

    def reset(self) -> None:
        """Clear the latched fault and its diagnosis (the detector keeps its adapted estimate)."""
        self.sync()
        self.latch.reset()
        self.schedule.reset()

    # ---------------------------------------------------------------- health
    @property
    def state(self) -> DetectorState:
        if self.latch.latched:
            return "fault"
        lane = self.lane
        converging = lane.converging if lane is not None and lane.active else self.detector.converging
        return "converging" if converging else "monitoring"

    def unchanged(self, last: tuple[DetectorState, bool, bool] | None) -> bool:
        """Whether a sample just accepted leaves the health ``last`` reported (``(state, latched, stale)``) as it was.

        The per-sample check of the agent, kept cheap: after a sample the module is not stale, so its level
        need not be computed.
        """
        return last is not None and not last[2] and last[1] == self.latch.latched and last[0] == self.state

    def level(self, now: float) -> Level:
        """Current level; ERROR outranks STALE, which outranks WARN."""
        self.sync()
        return level_of(self.intake, self.latch, now, self.stale_timeout)

    def behind(self) -> str:
        """What says the agent does not keep up since the last report (empty when it does)."""
        self.sync()
        return self.intake.behind()

    def health(self, now: float, stamp: float) -> HealthMsg:
        """The health report at wall time ``now`` (``stamp`` is what the message carries)."""
        self.sync()
        return health_report(
            self.module, self.state, self.intake, self.latch, self.schedule, now, stamp, self.stale_timeout
        )

    def reported(self) -> None:
        """A health report went out: WARN for rejects, lag or missed samples lasts one report period."""
        self.sync()
        self.intake.reported()

    # ---------------------------------------------------------------- the parts' fields, as before the split
    # (what the compiled lane holds while it takes the samples is read through sync())
    @property
    def samples(self) -> int:
        """Samples accepted."""
        return self.intake.samples

    @samples.setter
    def samples(self, value: int) -> None:
        self.intake.samples = value

    @property
    def rejected(self) -> dict[str, int]:
        """Refused samples by kind."""
        return self.intake.rejected

    @property
    def last_rx(self) -> float | None:
        """When the last accepted sample was received (the caller's clock) [s]."""
        return self.intake.last_rx

    @property
    def missed(self) -> int:
        """Samples never received: the gaps in seq between accepted samples."""
        self.sync()
        return self.intake.missed

    @missed.setter
    def missed(self, value: int) -> None:
        self.sync()
        self.intake.missed = value

    @property
    def last_seq(self) -> int | None:
        """The seq of the last accepted sample."""
        self.sync()
        return self.intake.last_seq

    @last_seq.setter
    def last_seq(self, value: int | None) -> None:
        self.sync()
        self.intake.last_seq = value

    @property
    def last_t(self) -> float | None:
        """The sample time of the last accepted sample [s]."""
        self.sync()
        return self.intake.last_t

    @last_t.setter
    def last_t(self, value: float | None) -> None:
        self.sync()
        self.intake.last_t = value

    @property
    def fault_latched(self) -> bool:
        return self.latch.latched

    @fault_latched.setter
    def fault_latched(self, value: bool) -> None:
        self.sync()
        self.latch.latched = value

    @property
    def detection_time(self) -> float | None:
        """The latched fault's detection time [s]."""
        return self.latch.detection_time

    @detection_time.setter
    def detection_time(self, value: float | None) -> None:
        self.sync()
        self.latch.detection_time = value

    @property
    def last_flag_t(self) -> float | None:
        """The sample time of the latched fault's last flagged sample [s] (``None``: none)."""
        self.sync()
        return self.latch.last_flag_t

    @last_flag_t.setter
    def last_flag_t(self, value: float | None) -> None:
        self.sync()
        self.latch.last_flag_t = value

    @property
    def longest_flag(self) -> float:
        """The latched fault's longest flag episode so far [s]."""
        self.sync()
        return self.latch.longest_flag

    @property
    def diagnosis(self) -> DiagnosisMsg | None:
        return self.schedule.diagnosis

    @diagnosis.setter
    def diagnosis(self, value: DiagnosisMsg | None) -> None:
        self.schedule.diagnosis = value

    @property
    def diagnosis_note(self) -> str:
        """Why the latched fault has no diagnosis (empty: it has one, or one is pending)."""
        return self.schedule.note

    @property
    def diagnosis_wait(self) -> str:
        """Where its pending diagnosis waits ("queued behind 3 other module(s)"), said with it."""
        return self.schedule.wait

    @diagnosis_wait.setter
    def diagnosis_wait(self, value: str) -> None:
        self.schedule.wait = value

    @property
    def residual_every(self) -> int:
        return self.thinning.every

    @property
    def residual_batch(self) -> int:
        """Residuals to a message (1: one :class:`~mrr_contract.wire.ResidualMsg` each)."""
        return 1 if self.batch is None else self.batch.size

    @property
    def fit_span(self) -> float:
        return self.schedule.fit_span

    @property
    def recheck(self) -> float:
        return self.schedule.recheck

    @property
    def end_watch(self) -> float:
        return self.schedule.end_watch

    @end_watch.setter
    def end_watch(self, value: float) -> None:
        self.schedule.end_watch = value
