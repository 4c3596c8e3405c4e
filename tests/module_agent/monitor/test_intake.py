"""The samples' order and counts (:class:`module_agent.monitor.intake.SampleIntake`)."""

from __future__ import annotations

import pytest

from module_agent.monitor.intake import LAG_WARN, MISSED_WARN, REJECT_KINDS, SampleIntake


@pytest.mark.parametrize(
    ("last", "seq", "refused"),
    [
        (None, 0, None),  # the first sample: any seq
        (None, 7, None),
        (5, 6, None),
        (5, 9, None),  # a gap is accepted (and counted missed)
        (5, 5, ("duplicate", "seq 5 again")),
        (5, 4, ("out_of_order", "seq 4 after 5")),
        (5, 0, ("out_of_order", "seq 0 after 5")),
    ],
)
def test_a_sample_follows_the_last_accepted_one_or_is_refused_saying_why(
    last: int | None, seq: int, refused: tuple[str, str] | None
) -> None:
    intake = SampleIntake(last_seq=last)
    assert intake.out_of_order(seq) == refused


def test_gaps_in_seq_are_missed_all_told_and_since_the_report() -> None:
    intake = SampleIntake()
    for seq, now in ((0, 1.0), (1, 2.0), (5, 3.0), (6, 4.0), (16, 5.0)):
        intake.accept(seq * 1e-3, seq, None, now)
    assert (intake.samples, intake.missed, intake.missed_since_report) == (5, 3 + 9, 3 + 9)
    assert (intake.last_seq, intake.last_t, intake.last_rx) == (16, 16e-3, 5.0)
    intake.reported()
    assert (intake.missed, intake.missed_since_report, intake.accepted_since_report) == (12, 0, 0)
    intake.accept(17e-3, 17, None, 6.0)
    assert (intake.samples, intake.accepted_since_report) == (6, 1)


@pytest.mark.parametrize(
    ("lags", "largest"),
    [
        ([None, None], None),  # no stamped sample
        ([0.01, 0.3, 0.02], 0.3),
        ([-0.004], 0.0),  # a clock a little ahead of the publisher's: no lag
        ([None, 0.2, None], 0.2),
    ],
)
def test_the_largest_lag_since_the_report(lags: list[float | None], largest: float | None) -> None:
    intake = SampleIntake()
    for k, lag in enumerate(lags):
        intake.accept(k * 1e-3, k, lag, float(k))
    assert intake.lag_max == largest


@pytest.mark.parametrize(
    ("lag", "missed", "said"),
    [
        (None, 0, ""),
        (LAG_WARN, 0, ""),  # at the limit: not yet
        (LAG_WARN + 0.01, 0, "behind its samples by 0.51 s"),
        (None, 1, ""),  # 1 of 102 due: under 1 %
        (None, 2, "2 of 103 samples missed"),
        (0.75, 2, "behind its samples by 0.75 s; 2 of 103 samples missed"),
    ],
)
def test_behind_says_a_lag_past_the_limit_and_a_share_of_samples_missed(
    lag: float | None, missed: int, said: str
) -> None:
    intake = SampleIntake()
    for k in range(100):
        intake.accept(k * 1e-3, k, None, float(k))
    intake.accept(0.2, 100 + missed, lag, 100.0)
    assert MISSED_WARN == 0.01 and intake.behind() == said


def test_refusals_are_counted_by_kind_with_the_last_one_said() -> None:
    intake = SampleIntake()
    assert set(intake.rejected) == set(REJECT_KINDS) and not any(intake.rejected.values())
    intake.reject("duplicate", "seq 3 again")
    intake.reject("ros2_no_effort", "4 joint state(s) of /joint_states", count=4)  # a source's own reason
    assert intake.rejected["duplicate"] == 1 and intake.rejected["ros2_no_effort"] == 4
    assert (
        intake.rejected_since_report == 5 and intake.last_reject == "ros2_no_effort: 4 joint state(s) of /joint_states"
    )
    intake.reported()
    assert intake.rejected_since_report == 0 and intake.rejected["duplicate"] == 1
