"""A process's diagnoses, one at a time: in order, a module waiting at most once, bounded, shed when full."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import Any

import pytest

from module_agent.diagnosis_queue import DiagnosisQueue, diagnose
from tests.module_agent.monitor.test_module_monitor import latched_on_the_ramp

LOG = logging.getLogger("test.diagnoses")
WAIT = 10.0  # [s] generous: a loaded CI machine; each job here takes microseconds once released


@dataclass
class Job:
    """A stand-in for a DiagnosisJob: its result is its name, given once ``release`` is set."""

    name: str
    release: threading.Event = field(default_factory=threading.Event)
    started: threading.Event = field(default_factory=threading.Event)

    def run(self) -> str:
        self.started.set()
        assert self.release.wait(WAIT)
        return self.name


class Results:
    def __init__(self) -> None:
        self.got: list[tuple[str, Any]] = []
        self.cond = threading.Condition()

    def done(self, job: Any, result: Any) -> None:
        with self.cond:
            self.got.append((getattr(job, "name", "a real job"), result))
            self.cond.notify_all()

    def wait_for(self, n: int) -> list[tuple[str, Any]]:
        with self.cond:
            assert self.cond.wait_for(lambda: len(self.got) >= n, WAIT), self.got
            return list(self.got)


@dataclass
class Named:
    """A job a worker process can be sent (pickled): its result is its name."""

    name: str

    def run(self) -> str:
        return self.name


def occupied(q: DiagnosisQueue, out: Results, name: str = "m9", module: int = 9) -> Job:
    """``q``'s worker busy with a job of ``module`` until the returned job's ``release`` is set."""
    job = Job(name)
    assert q.submit(module, job, out.done) == "queued"  # type: ignore[arg-type]
    assert job.started.wait(WAIT)
    return job


def released(name: str) -> Job:
    job = Job(name)
    job.release.set()
    return job


def test_jobs_run_one_at_a_time_in_the_order_asked() -> None:
    q, out = DiagnosisQueue(8, "thread", LOG), Results()
    first = occupied(q, out, "m1", 1)
    for m in (2, 3, 4):
        assert q.submit(m, released(f"m{m}"), out.done) == "queued"  # type: ignore[arg-type]
    assert (q.ahead_of(2), q.ahead_of(4), q.ahead_of(1)) == (1, 3, None)  # the running one counts; m1 waits no more
    first.release.set()
    assert [name for name, _ in out.wait_for(4)] == ["m1", "m2", "m3", "m4"]
    assert all(name == result for name, result in out.got)
    q.close()


def test_a_module_still_waiting_has_its_job_replaced_by_its_newer_one() -> None:
    q, out = DiagnosisQueue(8, "thread", LOG), Results()
    blocker = occupied(q, out)
    assert q.submit(1, released("m1 older"), out.done) == "queued"  # type: ignore[arg-type]
    assert q.submit(2, released("m2"), out.done) == "queued"  # type: ignore[arg-type]
    assert q.submit(1, released("m1 newer"), out.done) == "coalesced"  # type: ignore[arg-type]
    assert q.ahead_of(1) == 1 and q.coalesced == 1  # it keeps its place in the line
    blocker.release.set()
    assert [name for name, _ in out.wait_for(3)] == ["m9", "m1 newer", "m2"]
    q.close()


def test_beyond_its_limit_a_request_is_shed_and_counted() -> None:
    q, out = DiagnosisQueue(2, "thread", LOG), Results()
    blocker = occupied(q, out)
    assert [q.submit(m, released(f"m{m}"), out.done) for m in (1, 2, 3)] == ["queued", "queued", "shed"]  # type: ignore[arg-type]
    assert q.shed == 1 and q.waiting == 2
    blocker.release.set()
    out.wait_for(3)
    assert q.submit(3, released("m3"), out.done) == "queued"  # type: ignore[arg-type]  # room again
    assert [name for name, _ in out.wait_for(4)] == ["m9", "m1", "m2", "m3"]
    with pytest.raises(ValueError, match="at least one"):
        DiagnosisQueue(0, "thread", LOG)
    q.close()


def test_a_failing_result_handler_is_logged_and_the_next_job_runs(caplog: pytest.LogCaptureFixture) -> None:
    q, out = DiagnosisQueue(4, "thread", LOG), Results()

    def broken(job: Any, result: Any) -> None:
        raise RuntimeError("boom")

    q.submit(1, released("m1"), broken)  # type: ignore[arg-type]
    q.submit(2, released("m2"), out.done)  # type: ignore[arg-type]
    assert out.wait_for(1) == [("m2", "m2")]
    assert "module 1: taking its diagnosis failed" in caplog.text
    q.close()


def test_closing_drops_the_waiting_jobs_and_takes_no_more() -> None:
    q, out = DiagnosisQueue(4, "thread", LOG), Results()
    running = occupied(q, out, "m1", 1)
    q.submit(2, released("m2"), out.done)  # type: ignore[arg-type]
    threading.Timer(0.2, running.release.set).start()
    q.close()
    assert out.got == [("m1", "m1")]  # the running one finished; m2 dropped
    assert q.submit(3, released("m3"), out.done) == "shed"  # type: ignore[arg-type]


def test_a_hosts_worker_process_diagnoses_as_the_agent_itself_would() -> None:
    # a real latched fault: the bundled ramp on joint 1, flagged at 29.088 s, its job run in a spawned process
    _, job = latched_on_the_ramp()
    here = diagnose(job)  # as the agent's own thread runs it: numpy's BLAS on one thread
    q, out = DiagnosisQueue(4, "process", LOG), Results()
    try:
        assert q.submit(1, job, out.done) == "queued"
        with out.cond:
            assert out.cond.wait_for(lambda: out.got, 60.0), "no result from the worker process"
    finally:
        q.close()
    [(_, there)] = out.got
    assert there == here  # the same fit, bit for bit, in the other process


def test_the_health_says_where_a_pending_diagnosis_waits() -> None:
    m, job = latched_on_the_ramp()
    m.diagnosis_wait = "queued behind 12 other module(s)"
    assert m.health(0.0, 0.0).message.endswith("diagnosis pending (queued behind 12 other module(s))")
    assert m.apply_diagnosis(job, job.run()) and m.diagnosis_wait == ""
    assert "queued" not in m.health(0.0, 0.0).message


def test_a_lost_worker_process_is_said_and_replaced() -> None:
    import os
    import signal

    q, out = DiagnosisQueue(4, "process", LOG), Results()
    try:
        pool = q._pool
        assert pool is not None
        pool.submit(os.getpid).result(timeout=60)  # the worker is up
        for pid in list(pool._processes):  # the test kills it as the OOM killer would
            os.kill(pid, signal.SIGKILL)
        q.submit(1, Named("m1"), out.done)  # type: ignore[arg-type]
        [(_, lost)] = out.wait_for(1)
        assert isinstance(lost, str) and "worker process was lost" in lost
        q.submit(2, Named("m2"), out.done)  # type: ignore[arg-type]
        assert out.wait_for(2)[1] == ("m2", "m2")  # a new worker ran it
    finally:
        q.close()


def test_a_queue_not_started_runs_nothing_until_it_is_and_closes_either_way() -> None:
    q, out = DiagnosisQueue(4, "thread", LOG, start=False), Results()
    q.submit(1, released("m1"), out.done)  # type: ignore[arg-type]
    assert q.waiting == 1 and out.got == []
    q.start()
    q.start()  # once is enough: a second start changes nothing
    assert out.wait_for(1) == [("m1", "m1")]
    q.close()
    DiagnosisQueue(4, "process", LOG, start=False).close()  # never spawned: nothing to stop


def test_first_looks_run_before_later_ones_each_in_the_order_asked() -> None:
    q, out = DiagnosisQueue(8, "thread", LOG), Results()
    blocker = occupied(q, out)
    for m, first in ((1, False), (2, True), (3, False), (4, True)):
        assert q.submit(m, released(f"m{m}"), out.done, first=first) == "queued"  # type: ignore[arg-type]
    assert [q.ahead_of(m) for m in (2, 4, 1, 3)] == [1, 2, 3, 4]  # the running one counts
    # a later job of a module waiting for its first look is still its first look
    assert q.submit(4, released("m4 newer"), out.done) == "coalesced"  # type: ignore[arg-type]
    blocker.release.set()
    assert [name for name, _ in out.wait_for(5)] == ["m9", "m2", "m4 newer", "m1", "m3"]
    q.close()
