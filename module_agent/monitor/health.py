"""A module's health report: its level and what it says, from the monitor's parts.

One job of :class:`~module_agent.monitor.ModuleMonitor`. Levels as ROS ``diagnostic_msgs``: ERROR while a fault
is latched; STALE when no sample arrived for the stale timeout; WARN when samples were refused since the last
report, or the agent does not keep up with them (:data:`~module_agent.monitor.intake.LAG_WARN`,
:data:`~module_agent.monitor.intake.MISSED_WARN`); OK otherwise. ERROR outranks STALE, which outranks WARN.
"""

from __future__ import annotations

from mrr_contract.wire import DetectorState, HealthMsg, Level, describe_diagnosis

from .diagnosis_schedule import DiagnosisSchedule
from .intake import SampleIntake
from .latch import FaultLatch

__all__ = ["health_report", "level_of"]


def level_of(intake: SampleIntake, latch: FaultLatch, now: float, stale_timeout: float) -> Level:
    """The level at ``now`` [s, the clock ``last_rx`` is on]."""
    if latch.latched:
        return Level.ERROR
    if intake.last_rx is None or now - intake.last_rx > stale_timeout:
        return Level.STALE
    if intake.rejected_since_report or intake.behind():
        return Level.WARN
    return Level.OK


def _message(level: Level, state: DetectorState, intake: SampleIntake, latch: FaultLatch,
             schedule: DiagnosisSchedule, now: float) -> str:  # fmt: skip
    if level == Level.ERROR:
        at = f"fault flagged at t={latch.detection_time:.3f} s"
        if schedule.diagnosis is not None:
            return describe_diagnosis(schedule.diagnosis, latch.detection_time, full=False)
        if schedule.note:
            return f"{at}; no diagnosis: {schedule.note}"
        if schedule.pending:
            return f"{at}; diagnosis pending" + (f" ({schedule.wait})" if schedule.wait else "")
        return at  # resumed from a checkpoint without one
    if level == Level.STALE:
        return "no samples yet" if intake.last_rx is None else f"no sample for {now - intake.last_rx:.1f} s"
    if level == Level.WARN:
        said = []
        if intake.rejected_since_report:
            said.append(f"{intake.rejected_since_report} sample(s) rejected; last: {intake.last_reject}")
        if behind := intake.behind():
            said.append(behind)
        return "; ".join(said)
    return state


def health_report(
    module: int,
    state: DetectorState,
    intake: SampleIntake,
    latch: FaultLatch,
    schedule: DiagnosisSchedule,
    now: float,
    stamp: float,
    stale_timeout: float,
) -> HealthMsg:
    """The report at ``now`` (``stamp`` is what the message carries)."""
    level = level_of(intake, latch, now, stale_timeout)
    return HealthMsg(
        module=module,
        level=int(level),
        state=state,
        message=_message(level, state, intake, latch, schedule, now),
        stamp=stamp,
        last_t=intake.last_t,
        fault_latched=latch.latched,
        detection_time=latch.detection_time,
        samples=intake.samples,
        missed=intake.missed,
        rejected=dict(intake.rejected),
        last_flag_t=latch.last_flag_t if latch.latched else None,
        longest_flag=latch.longest_flag if latch.latched else 0.0,
        diagnosis=schedule.diagnosis,
        lag=intake.lag_max,
        missed_recent=intake.missed_since_report,
    )
