"""The level and the message, from the parts (:mod:`module_agent.monitor.health`)."""

from __future__ import annotations

import pytest

from module_agent.monitor.diagnosis_schedule import DiagnosisSchedule
from module_agent.monitor.health import health_report, level_of
from module_agent.monitor.intake import SampleIntake
from module_agent.monitor.latch import FaultLatch
from mrr_contract.wire import DiagnosisMsg, Level

STALE = 1.0  # [s]


def parts(
    last_rx: float | None = 10.0, latched: bool = False, rejected: int = 0, lag: float | None = None
) -> tuple[SampleIntake, FaultLatch, DiagnosisSchedule]:
    intake = SampleIntake(last_rx=last_rx, samples=0 if last_rx is None else 100, lag_max=lag)
    if rejected:
        intake.reject("malformed", "no 'qd'", rejected)
    latch = FaultLatch()
    schedule = DiagnosisSchedule()
    if latched:
        latch.flag(5.0)
        schedule.latched(5.0)
    return intake, latch, schedule


@pytest.mark.parametrize(
    ("kwargs", "now", "level"),
    [
        ({}, 10.5, Level.OK),
        ({"last_rx": None}, 10.5, Level.STALE),  # no sample yet
        ({}, 11.5, Level.STALE),  # none for longer than the timeout
        ({"rejected": 2}, 10.5, Level.WARN),
        ({"lag": 0.8}, 10.5, Level.WARN),  # behind its samples
        ({"rejected": 2}, 11.5, Level.STALE),  # STALE outranks WARN
        ({"latched": True}, 11.5, Level.ERROR),  # ERROR outranks STALE
        ({"latched": True, "rejected": 2}, 10.5, Level.ERROR),
    ],
)
def test_the_worst_applies(kwargs: dict[str, object], now: float, level: Level) -> None:
    intake, latch, _ = parts(**kwargs)  # type: ignore[arg-type]
    assert level_of(intake, latch, now, STALE) == level


def test_a_latched_faults_message_says_where_its_diagnosis_is() -> None:
    intake, latch, schedule = parts(latched=True)

    def message() -> str:
        return health_report(1, "fault", intake, latch, schedule, 10.5, 0.0, STALE).message

    assert message() == "fault flagged at t=5.000 s; diagnosis pending"
    schedule.wait = "queued behind 3 other module(s)"
    assert message() == "fault flagged at t=5.000 s; diagnosis pending (queued behind 3 other module(s))"
    schedule.note, schedule.next_look = "too few samples before the flag", float("inf")
    assert message() == "fault flagged at t=5.000 s; no diagnosis: too few samples before the flag"
    schedule.note = ""
    assert message() == "fault flagged at t=5.000 s"  # resumed from a checkpoint without one
    schedule.diagnosis = DiagnosisMsg(
        kind="bias", onset=4.9, zeta=0.5, zeta_ci=0.01, parameter=0.5, explained=0.9, ended=False
    )
    assert message().startswith("bias")


@pytest.mark.parametrize(
    ("kwargs", "now", "said"),
    [
        ({"last_rx": None}, 10.5, "no samples yet"),
        ({}, 12.25, "no sample for 2.2 s"),
        ({"rejected": 2}, 10.5, "2 sample(s) rejected; last: malformed: no 'qd'"),
        (
            {"rejected": 1, "lag": 0.75},
            10.5,
            "1 sample(s) rejected; last: malformed: no 'qd'; behind its samples by 0.75 s",
        ),
        ({}, 10.5, "monitoring"),
    ],
)
def test_each_level_says_why(kwargs: dict[str, object], now: float, said: str) -> None:
    h = health_report(2, "monitoring", *parts(**kwargs), now, 123.0, STALE)  # type: ignore[arg-type]
    assert h.message == said and h.module == 2 and h.stamp == 123.0


def test_the_report_carries_the_parts_counts_and_the_latch() -> None:
    intake, latch, schedule = parts(latched=True)
    latch.flag(5.2)
    intake.accept(6.0, 7, 0.02, 10.0)
    h = health_report(1, "fault", intake, latch, schedule, 10.5, 0.0, STALE)
    assert (h.level, h.fault_latched, h.detection_time, h.last_flag_t) == (int(Level.ERROR), True, 5.0, 5.2)
    assert (h.samples, h.last_t, h.lag) == (101, 6.0, 0.02) and h.longest_flag == pytest.approx(0.2)
    latch.reset()
    h = health_report(1, "monitoring", intake, latch, schedule, 10.5, 0.0, STALE)
    assert h.last_flag_t is None and h.longest_flag == 0.0
