"""The primary-or-consequential rule on hand-made sequences of alarms (sample times [s])."""

from __future__ import annotations

import math

import pytest

from mrr_contract.wire import DiagnosisMsg
from supervisor.attribution import Alarm, AttributionRule, attribute

RULE = AttributionRule(window=0.5, onset_tolerance=0.1, credible_fit=0.9, own_evidence=1.0)

# (what, alarms, chain, expected: module -> consequential of)
CASES = [
    (
        "a neighbour's jolt: module 1 flags 5 ms after module 2's free swing, its flag dies out",
        [Alarm(2, 30.010, onset=30.000, longest_flag=1.49), Alarm(1, 30.015, onset=30.004, longest_flag=0.005)],
        [1, 2],
        {2: None, 1: 2},
    ),
    (
        "before the diagnoses come: the detection times alone",
        [Alarm(2, 30.010), Alarm(1, 30.015)],
        [1, 2],
        {2: None, 1: 2},
    ),
    (
        "two real faults: the second one's flag persists past own_evidence",
        [Alarm(1, 10.0, onset=9.99, longest_flag=4.0), Alarm(2, 10.2, onset=10.15, longest_flag=1.1)],
        [1, 2],
        {1: None, 2: None},
    ),
    (
        "a short flag while another module's fault goes on, seconds later: its consequence",
        [Alarm(1, 10.0, onset=9.99, longest_flag=9.0), Alarm(2, 16.0, onset=15.99, longest_flag=0.1)],
        [1, 2],
        {1: None, 2: 1},
    ),
    (
        "a flag long after the other fault ended: its own",
        [Alarm(1, 10.0, onset=9.99, end=11.0, longest_flag=0.9), Alarm(2, 20.0, onset=19.9, longest_flag=0.1)],
        [1, 2],
        {1: None, 2: None},
    ),
    (
        "a credible onset well before the first one's: its own fault, seen later",
        [
            Alarm(1, 10.0, onset=9.99, longest_flag=0.5, credible=True),
            Alarm(2, 10.1, onset=9.80, longest_flag=0.1, credible=True),
        ],
        [1, 2],
        {1: None, 2: None},
    ),
    (
        "the same onset from a fit that explains little (a jolt's): it does not count",
        [
            Alarm(1, 10.0, onset=9.99, longest_flag=0.5, credible=True),
            Alarm(2, 10.1, onset=9.80, longest_flag=0.1, credible=False),
        ],
        [1, 2],
        {1: None, 2: 1},
    ),
    (
        "a fault that ends: the neighbour flags as it ends",
        [Alarm(1, 10.0, onset=9.99, end=13.0, longest_flag=2.9), Alarm(2, 13.004, onset=13.001, longest_flag=0.006)],
        [1, 2],
        {1: None, 2: 1},
    ),
    (
        "flagged at the same sample: the later onset is the consequence",
        [Alarm(1, 5.0, onset=4.95, longest_flag=0.0), Alarm(2, 5.0, onset=4.99, longest_flag=0.0)],
        [1, 2],
        {1: None, 2: 1},
    ),
    (
        "flagged at the same sample, no onsets yet: neither is held as the other's",
        [Alarm(1, 5.0), Alarm(2, 5.0)],
        [1, 2],
        {1: None, 2: None},
    ),
    (
        "a second real fault 1.5 s after the first: a credible signature starting while nothing changed on module 1",
        [
            Alarm(1, 10.0, onset=9.99, onset_earliest=9.985, onset_latest=9.995, longest_flag=4.0, credible=True),
            Alarm(2, 11.6, onset=11.5, onset_earliest=11.45, onset_latest=11.52, longest_flag=0.3, credible=True),
        ],
        [1, 2],
        {1: None, 2: None},
    ),
    (
        "a credible jolt at the first fault's onset: its consequence",
        [
            Alarm(1, 10.0, onset=9.99, onset_earliest=9.985, onset_latest=9.995, longest_flag=4.0, credible=True),
            Alarm(2, 10.02, onset=10.05, onset_earliest=10.04, onset_latest=10.06, longest_flag=0.05, credible=True),
        ],
        [1, 2],
        {1: None, 2: 1},
    ),
    (
        "a credible jolt at the first fault's end: its consequence",
        [
            Alarm(1, 10.0, onset=9.99, end=13.0, longest_flag=2.9, credible=True),
            Alarm(2, 13.05, onset=13.01, onset_earliest=13.0, onset_latest=13.02, longest_flag=0.05, credible=True),
        ],
        [1, 2],
        {1: None, 2: 1},
    ),
    (
        "a credible signature whose interval reaches back to the first fault's onset (a clip biting late): held",
        [
            Alarm(1, 10.0, onset=9.99, longest_flag=4.0, credible=True),
            Alarm(2, 11.6, onset=11.5, onset_earliest=9.92, onset_latest=11.52, longest_flag=0.3, credible=True),
        ],
        [1, 2],
        {1: None, 2: 1},
    ),
    (
        "a credible signature whose onset its samples do not bound from below: it began long before its flag",
        [
            Alarm(1, 10.0, onset=9.99, longest_flag=4.0, credible=True),
            Alarm(2, 15.6, onset=10.6, onset_earliest=-math.inf, onset_latest=10.61, longest_flag=0.3, credible=True),
        ],
        [1, 2],
        {1: None, 2: None},
    ),
    (
        "an agent that sends no interval: its onset alone",
        [
            Alarm(1, 10.0, onset=9.99, longest_flag=4.0, credible=True),
            Alarm(2, 11.6, onset=11.5, longest_flag=0.3, credible=True),
        ],
        [1, 2],
        {1: None, 2: None},
    ),
    (
        "flags that follow one fault are all its consequences",
        [Alarm(1, 5.0), Alarm(2, 5.01), Alarm(3, 5.02)],
        [1, 2, 3],
        {1: None, 2: 1, 3: 1},
    ),
    (
        "only a primary holds: a flag after a consequence whose end was never found, past the primary's end",
        [Alarm(1, 5.0, end=5.5), Alarm(2, 5.2), Alarm(3, 9.0)],
        [1, 2, 3],
        {1: None, 2: 1, 3: None},
    ),
    (
        "a module no longer in the chain is coupled to none",
        [Alarm(3, 5.0), Alarm(2, 5.01)],
        [1, 2],
        {3: None, 2: None},
    ),
    (
        "no topology known: every module is coupled",
        [Alarm(3, 5.0), Alarm(2, 5.01)],
        None,
        {3: None, 2: 3},
    ),
]


@pytest.mark.parametrize(("what", "alarms", "chain", "expected"), CASES, ids=[c[0] for c in CASES])
def test_the_rule(what: str, alarms: list[Alarm], chain: list[int] | None, expected: dict[int, int | None]) -> None:
    assert attribute(alarms, RULE, chain) == expected
    # the order the alarms are given in does not matter
    assert attribute(list(reversed(alarms)), RULE, chain) == expected


def test_the_rule_before_issue_21_held_a_second_real_fault_as_a_consequence() -> None:
    """``own_onset=False`` is the rule the study compares with: a credible onset after the first one's was not
    enough to make an alarm primary."""
    alarms = [
        Alarm(1, 10.0, onset=9.99, onset_earliest=9.985, onset_latest=9.995, longest_flag=4.0, credible=True),
        Alarm(2, 11.6, onset=11.5, onset_earliest=11.45, onset_latest=11.52, longest_flag=0.3, credible=True),
    ]
    assert attribute(alarms, AttributionRule(own_onset=False), [1, 2]) == {1: None, 2: 1}
    assert attribute(alarms, AttributionRule(), [1, 2]) == {1: None, 2: None}


def test_reach_limits_who_neighbours_whom_along_the_chain() -> None:
    alarms = [Alarm(1, 5.0), Alarm(3, 5.01)]
    assert attribute(alarms, AttributionRule(reach=1), [1, 2, 3]) == {1: None, 3: None}
    assert attribute(alarms, AttributionRule(reach=2), [1, 2, 3]) == {1: None, 3: 1}


def test_the_window_after_an_end_and_the_own_evidence_bounds_are_inclusive() -> None:
    ended = Alarm(1, 1.0, end=2.0)
    assert attribute([ended, Alarm(2, 2.5)], RULE, [1, 2])[2] == 1
    assert attribute([ended, Alarm(2, 2.5001)], RULE, [1, 2])[2] is None
    # own evidence: a flag episode just short of 1 s keeps it consequential, 1 s makes it primary
    assert attribute([Alarm(1, 1.0), Alarm(2, 1.1, longest_flag=0.9999)], RULE, [1, 2])[2] == 1
    assert attribute([Alarm(1, 1.0), Alarm(2, 1.1, longest_flag=1.0)], RULE, [1, 2])[2] is None


def test_an_alarm_is_credible_when_its_diagnosis_is_a_known_kind_that_explains_its_residual() -> None:
    diagnosis = DiagnosisMsg(
        kind="bias", onset=9.9, zeta=0.1, zeta_ci=None, parameter=0.1, explained=0.95, ended=True, end=11.0
    )
    a = RULE.alarm(2, 10.0, diagnosis, longest_flag=0.2)
    assert (a.onset, a.end, a.longest_flag, a.credible) == (9.9, 11.0, 0.2, True)
    assert not RULE.alarm(2, 10.0, diagnosis.model_copy(update={"explained": 0.8})).credible
    assert not RULE.alarm(2, 10.0, diagnosis.model_copy(update={"kind": "unknown"})).credible
    assert RULE.alarm(2, 10.0, None) == Alarm(2, 10.0)
    # the onset interval comes with the diagnosis, when the agent sends one
    assert (a.onset_earliest, a.onset_latest) == (None, None) and a.onset_interval() == (9.9, 9.9)
    b = RULE.alarm(2, 10.0, diagnosis.model_copy(update={"onset_earliest": 9.7, "onset_latest": 9.95}))
    assert b.onset_interval() == (9.7, 9.95)
    # a latest without an earliest: the samples did not bound the onset from below
    c = RULE.alarm(2, 10.0, diagnosis.model_copy(update={"onset_latest": 9.95}))
    assert c.onset_interval() == (-math.inf, 9.95)


@pytest.mark.parametrize(
    ("what", "alarms", "past", "expected"),
    [
        (
            # module 1 reset at 33.0 (its fault ended there for the rule) and flagging again at 33.5: module 2's jolt
            # still follows module 1's first fault, and module 1's new alarm is primary, not module 2's consequence
            "a reset primary that flags again",
            [Alarm(2, 30.015), Alarm(1, 33.5)],
            [Alarm(1, 30.010, end=33.0)],
            {2: 1, 1: None},
        ),
        (
            "a module's new alarm never follows its own earlier one",
            [Alarm(1, 33.5)],
            [Alarm(1, 30.010, end=33.2)],
            {1: None},
        ),
        (
            "a past alarm that was a consequence holds nothing",
            [Alarm(3, 30.030)],
            [Alarm(1, 30.010), Alarm(2, 30.020, end=30.5)],
            {3: 1},
        ),
        (
            "a past alarm long ended holds no later flag",
            [Alarm(2, 40.0)],
            [Alarm(1, 30.010, end=33.0)],
            {2: None},
        ),
    ],
)
def test_past_alarms_are_sources_only(
    what: str, alarms: list[Alarm], past: list[Alarm], expected: dict[int, int | None]
) -> None:
    assert attribute(alarms, RULE, past=past) == expected, what
