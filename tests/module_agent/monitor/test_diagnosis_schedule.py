"""The kept samples and the looks due (:class:`module_agent.monitor.diagnosis_schedule.DiagnosisSchedule`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from module_agent.core import DetectorParams, Diagnosis, ModuleModel
from module_agent.monitor.diagnosis_schedule import RING, DiagnosisJob, DiagnosisSchedule

MODEL = ModuleModel(1e-5, 100.0, 0.0, 0.0)
PARAMS = DetectorParams((0.1, 0.01, 0.01, 100.0))


def row(k: int) -> tuple[float, float, float, float, float]:
    """Sample ``k`` at 1 kHz, its columns told apart."""
    return (k * 1e-3, float(k), -float(k), 0.5 * k, 2.0 * k)


def fill(schedule: DiagnosisSchedule, n: int, latched_at: int | None = None) -> None:
    """``n`` samples, the one numbered ``latched_at`` latching (as the monitor: kept, then latched)."""
    latched = False
    for k in range(n):
        schedule.keep(row(k), latched)
        if k == latched_at:
            schedule.latched(row(k)[0])
            latched = True


@pytest.mark.parametrize("numpy_ring", [False, True])  # the pure path's tuples, the compiled lane's array
@pytest.mark.parametrize(("before", "after"), [(100, 50), (RING + 1234, 10), (3, 0)])
def test_the_rows_after_a_flag_start_with_the_ring_oldest_first_up_to_the_flagged_sample(
    numpy_ring: bool, before: int, after: int
) -> None:
    schedule = DiagnosisSchedule(end_watch=1.0)
    if numpy_ring:
        schedule.ring = np.zeros((RING, 5))
    fill(schedule, before + after, latched_at=before - 1)
    kept = schedule.since[: schedule.since_n]
    first = max(0, before - RING)  # the ring holds the last RING samples before the flag
    assert kept.tolist() == [list(row(k)) for k in range(first, before + after)]
    assert schedule.ring_n == 0  # the ring starts again


def test_rows_are_kept_up_to_end_watch_after_the_flag_and_room_is_made_past_the_first() -> None:
    schedule = DiagnosisSchedule(end_watch=0.5)
    room = None
    latched = False
    for k in range(4000):
        schedule.keep(row(k), latched)
        if k == 999:
            schedule.latched(row(k)[0])
            latched, room = True, len(schedule.since)
    assert room == 1000 + 1000 + 1  # the ring's 1000 rows, 0.5 s at 2 kHz, one more
    assert schedule.since_n == 1000 + 500 and schedule.since[schedule.since_n - 1, 0] == pytest.approx(1.499)
    # faster than 2 kHz: keep makes more room
    fast = DiagnosisSchedule(end_watch=0.5)
    fast.latched(0.0)
    for k in range(3000):
        fast.keep((k * 1e-4, 0.0, 0.0, 0.0, 0.0), True)
    assert fast.since_n == 3000 and len(fast.since) >= 3000


def test_looks_are_due_fit_span_after_the_flag_then_every_recheck_until_the_rows_end() -> None:
    schedule = DiagnosisSchedule(fit_span=0.3, recheck=1.0, end_watch=2.0)
    schedule.latched(10.0)
    assert schedule.pending
    due = [t for t in np.arange(10.0, 16.0, 0.05) if schedule.job(float(t), 10.0, MODEL, PARAMS) is not None]
    assert np.allclose(due, [10.3, 11.3, 12.3, 13.3])  # the last: more than end_watch + recheck after the flag
    assert not schedule.pending
    assert schedule.job(None, 10.0, MODEL, PARAMS) is None


def test_a_job_is_a_copy_of_the_rows_kept() -> None:
    schedule = DiagnosisSchedule()
    fill(schedule, 500, latched_at=400)
    job = schedule.job(0.7, 0.4, MODEL, PARAMS)
    assert job is not None and job.t.size == 500 and job.e[-1] == 499.0 and job.tau_s[0] == 0.0
    schedule.since[:] = -1.0  # the monitor goes on writing: the job keeps what it was given
    assert job.e[-1] == 499.0 and job.detection_time == 0.4 and job.fit_span == schedule.fit_span


def _diagnosis(ended: bool, zeta: float = 0.5) -> Diagnosis:
    return Diagnosis(
        kind="bias", onset=1.0, zeta=zeta, zeta_ci=0.01, parameter=0.5, explained=0.9, ended=ended, end=None,
        onset_earliest=0.99, onset_latest=1.01,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("result", "changed", "pending", "note"),
    [
        ("too few samples before the flag", True, False, "too few samples before the flag"),
        (_diagnosis(ended=False), True, True, ""),
        (_diagnosis(ended=True), True, False, ""),
        (_diagnosis(ended=False, zeta=math.nan), True, False, "the diagnosis is not finite"),
    ],
)
def test_a_result_is_taken_and_says_whether_more_looks_are_due(
    result: Diagnosis | str, changed: bool, pending: bool, note: str
) -> None:
    schedule = DiagnosisSchedule()
    schedule.latched(1.0)
    schedule.wait = "queued behind 2 other module(s)"
    z = np.zeros(3)
    job = DiagnosisJob(1.0, z, z, z, z, z, MODEL, PARAMS, 0.3)
    assert schedule.apply(job, result) is changed
    assert schedule.pending is pending and schedule.note.startswith(note) and schedule.wait == ""
    assert (schedule.diagnosis is None) == bool(note)
    assert schedule.apply(job, result) is False  # the same again changes nothing


def test_a_reset_drops_the_rows_and_the_looks() -> None:
    schedule = DiagnosisSchedule()
    fill(schedule, 100, latched_at=50)
    schedule.reset()
    assert (schedule.since_n, schedule.pending, schedule.diagnosis, schedule.note) == (0, False, None, "")
    schedule.keep(row(200), False)
    assert schedule.ring_n == 1  # the ring takes samples again


def test_a_jobs_first_says_whether_it_is_the_faults_first_look() -> None:
    schedule = DiagnosisSchedule(fit_span=0.3, recheck=1.0)
    fill(schedule, 500, latched_at=100)
    first = schedule.job(0.4, 0.1, MODEL, PARAMS)
    assert first is not None and first.first
    assert schedule.apply(first, _diagnosis(ended=False))
    later = schedule.job(1.4, 0.1, MODEL, PARAMS)
    assert later is not None and not later.first
