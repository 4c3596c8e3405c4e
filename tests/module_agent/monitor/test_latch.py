"""The latched fault and its flag episodes (:class:`module_agent.monitor.latch.FaultLatch`)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from module_agent.monitor.latch import FLAG_GAP, FaultLatch


def test_the_first_flag_latches_and_the_next_ones_make_episodes() -> None:
    latch = FaultLatch()
    assert latch.flag(1.0) and (latch.latched, latch.detection_time, latch.longest_flag) == (True, 1.0, 0.0)
    for k in range(1, 201):  # flagged every ms for 0.2 s: one episode
        assert not latch.flag(1.0 + k * 1e-3)
    assert latch.longest_flag == pytest.approx(0.2) and latch.detection_time == 1.0
    # a gap longer than FLAG_GAP: a new episode, shorter; the longest is kept
    t = 1.2 + FLAG_GAP + 0.01
    for k in range(50):
        latch.flag(t + k * 1e-3)
    assert latch.episode_start == t and latch.longest_flag == pytest.approx(0.2)
    assert latch.last_flag_t == pytest.approx(t + 0.049)


def test_flags_closer_than_the_gap_are_one_episode() -> None:
    latch = FaultLatch()
    latch.flag(0.0)
    latch.flag(FLAG_GAP - 0.01)  # within the gap: the same episode
    assert latch.longest_flag == pytest.approx(FLAG_GAP - 0.01)


@given(st.lists(st.floats(0.0, 0.9), min_size=1, max_size=60))
def test_the_longest_episode_never_exceeds_the_time_since_the_detection(steps: list[float]) -> None:
    latch = FaultLatch()
    t = 0.0
    for dt in steps:
        t += dt
        latch.flag(t)
    assert latch.detection_time is not None
    assert 0.0 <= latch.longest_flag <= t - latch.detection_time + 1e-12


def test_a_latch_restored_without_its_last_flag_starts_a_new_episode_at_the_next_flag() -> None:
    latch = FaultLatch()
    latch.restore(True, 0.5, None, 0.0)
    assert latch.latched and not latch.flag(10.0)  # already latched: no new detection
    latch.flag(10.1)
    assert latch.detection_time == 0.5 and latch.longest_flag == pytest.approx(0.1)


def test_restoring_an_unlatched_state_or_a_reset_clears_it() -> None:
    latch = FaultLatch()
    latch.flag(2.0)
    latch.flag(2.3)
    latch.restore(False, 2.0, 2.3, 0.3)
    assert (latch.latched, latch.detection_time, latch.last_flag_t, latch.longest_flag) == (False, None, None, 0.0)
    latch.flag(3.0)
    latch.reset()
    assert (latch.latched, latch.detection_time, latch.last_flag_t, latch.longest_flag) == (False, None, None, 0.0)
    assert latch.flag(4.0) and latch.detection_time == 4.0  # the next flag latches again
