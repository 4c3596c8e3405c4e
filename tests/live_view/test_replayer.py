"""The replayer without Zenoh: which samples, with which seq, on which schedule."""

from __future__ import annotations

import re
import threading
from pathlib import Path

import numpy as np
import pytest

from live_view.replayer import LATE, load_samples, pace, plan_replay
from mrr_contract.logs import SampleLog
from mrr_contract.recording import write_recording


def two_modules(n: int = 6) -> SampleLog:
    t = np.repeat(0.01 * np.arange(n), 2)
    module = np.tile([2, 1], n).astype(np.int64)
    x = np.arange(2 * n, dtype=np.float64)
    return SampleLog("log.csv", t, module, x, x + 0.5, -x, 2 * x)


def test_a_plan_takes_the_modules_and_window_asked_in_time_order_with_seq_per_module() -> None:
    log = two_modules()
    plan = plan_replay(log)
    assert len(plan) == 12 and plan.modules == [1, 2]
    assert plan.module.tolist() == [2, 1] * 6  # the log's order kept within a time
    assert plan.seq.tolist() == [k for k in range(1, 7) for _ in (1, 2)]
    sub = plan_replay(log, modules=[1], t_from=0.015, t_to=0.04)
    assert sub.t.tolist() == [0.02, 0.03, 0.04] and sub.modules == [1]
    assert sub.seq.tolist() == [1, 2, 3] and sub.q.tolist() == [5.0, 7.0, 9.0]
    msg = sub.message(0)
    assert (msg.t, msg.seq, msg.q, msg.qd, msg.tau_cmd, msg.tau_s) == (0.02, 1, 5.0, 5.5, -5.0, 10.0)
    recorded = plan_replay(log, seq=np.arange(100, 112, dtype=np.int64), modules=[2])
    assert recorded.seq.tolist() == [100, 102, 104, 106, 108, 110]


def test_a_plan_refuses_modules_the_log_lacks_and_an_empty_window() -> None:
    log = two_modules()
    with pytest.raises(ValueError, match=re.escape("module(s) [3] not in log.csv, which holds module(s) [1, 2]")):
        plan_replay(log, modules=[1, 3])
    with pytest.raises(ValueError, match=re.escape("no sample with t >= 1 s: log.csv spans t = 0 to 0.05 s")):
        plan_replay(log, t_from=1.0)


def test_an_mcap_recording_replays_with_its_own_seq(tmp_path: Path) -> None:
    msgs = [
        (f"/module/{m}/sample", {"t": 0.001 * k, "seq": 40 + k, "q": 0.0, "qd": 0.0, "tau_cmd": 0.0, "tau_s": 0.0}, k)
        for k in range(4)
        for m in (1, 2)
    ]
    write_recording(tmp_path / "run.mcap", msgs)
    log, seq = load_samples(tmp_path / "run.mcap")
    assert seq is not None
    plan = plan_replay(log, seq, modules=[2])
    assert plan.seq.tolist() == [40, 41, 42, 43]


class FakeClock:
    """A clock that moves only when slept on, or when the publisher is slow."""

    def __init__(self, publish_cost: float = 0.0) -> None:
        self.now = 100.0
        self.publish_cost = publish_cost
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += s + 0.0002  # every sleep oversleeps a little


def test_pacing_follows_an_absolute_schedule_and_never_drifts() -> None:
    clock = FakeClock()
    times = 0.001 * np.arange(3001)  # 3 s of samples at 1 kHz, at speed 2: 1.5 s
    at: list[float] = []
    ticks: list[tuple[int, float]] = []
    stats = pace(times, 2.0, lambda k: at.append(clock.now), threading.Event(), lambda n, s: ticks.append((n, s)),
                 clock=clock, sleep=clock.sleep)  # fmt: skip
    assert stats.published == 3001 and not stats.interrupted
    due = 100.0 + times / 2.0
    late = np.array(at) - due
    assert late.min() >= -0.0005 - 1e-12  # never early beyond the slack
    assert late.max() < 0.001  # oversleeping does not accumulate: each sample is near its own due time
    assert abs(stats.wall - 1.5) < 0.002 and stats.late == 0 and stats.max_behind < 0.001
    assert len(ticks) == 1 and ticks[0][0] in range(1990, 2002)  # once a second, with the samples put by then


def test_a_slow_publisher_puts_at_once_and_reports_how_far_behind() -> None:
    clock = FakeClock()

    def slow(k: int) -> None:
        clock.now += 0.002 if k < 100 else 0.0  # 2 ms a put for the first 100 samples of 1 ms each

    stats = pace(0.001 * np.arange(300), 1.0, slow, threading.Event(), clock=clock, sleep=clock.sleep)
    assert stats.published == 300
    assert stats.max_behind == pytest.approx(0.099, abs=0.002)  # sample 99, due at 99 ms, put at 198 ms
    assert stats.late > 50 and stats.final_behind < LATE  # then it caught up with the schedule


def test_speed_zero_never_sleeps_and_a_stop_interrupts() -> None:
    clock = FakeClock()
    stats = pace(np.arange(1000.0), 0.0, lambda k: None, threading.Event(), clock=clock, sleep=clock.sleep)
    assert stats.published == 1000 and clock.sleeps == []
    stop = threading.Event()

    def stop_at_10(k: int) -> None:
        if k == 10:
            stop.set()

    stats = pace(0.001 * np.arange(100), 1.0, stop_at_10, stop, clock=clock, sleep=clock.sleep)
    assert stats.interrupted and stats.published == 11
