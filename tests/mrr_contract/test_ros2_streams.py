"""Pairing a ROS 2 arm's joint states with its commands: what real topics do, each counted, none guessed."""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrr_contract.ros2_mapping import Ros2Mapping
from mrr_contract.ros2_streams import PAIR_REASONS, StreamPairer

JOINTS = ["j1", "j2"]
GEAR = {1: 100.0, 2: 50.0}


def mapping(**kw: object) -> Ros2Mapping:
    base = {
        "commands": {"topic": "/effort_controller/commands", "joints": JOINTS},
        "joints": {1: "j1", 2: "j2"},
        "pair_tolerance": 0.002,
        "command_timeout": 0.05,
    }
    return Ros2Mapping.model_validate(base | kw)


def pairer(**kw: object) -> StreamPairer:
    return StreamPairer(mapping(**kw), GEAR)


def state(p: StreamPairer, t: float, velocity=(0.1, 0.2), effort=(1.0, 2.0), name=JOINTS, arrived=None):
    return p.on_state(t, name, (0.0, 0.0), velocity, effort, t if arrived is None else arrived)


def counts(p: StreamPairer, module: int) -> dict[str, int]:
    return {k: v for k, v in p.rejected[module].items() if v}


def test_a_state_and_its_command_make_one_sample_per_module_on_the_models_sides() -> None:
    p = pairer()
    assert state(p, 1.000) == []  # its command has not come
    out = p.command_array(1.0005, [3.0, -5.0], 1.0006)
    assert [(s.module, s.t, s.seq) for s in out] == [(1, 1.0, 1), (2, 1.0, 1)]
    one, two = out
    # link-side commands divided by the gear ratio; the link-side sensor as it is
    assert (one.qd, one.tau_s, one.tau_cmd) == (0.1, 1.0, 3.0 / 100.0)
    assert (two.qd, two.tau_s, two.tau_cmd) == (0.2, 2.0, -5.0 / 50.0)
    # a command that came first: the state's sample goes out at once
    p.command_array(1.001, [1.0, 1.0], 1.001)
    assert [s.seq for s in state(p, 1.001)] == [2, 2]


def test_rotor_side_torques_are_taken_to_the_models_sides() -> None:
    p = pairer(tau_s_side="rotor", tau_cmd_side="rotor")
    state(p, 1.0)
    one, _ = p.command_array(1.0, [0.03, 0.1], 1.0)
    assert (one.tau_s, one.tau_cmd) == (1.0 * 100.0, 0.03)


@pytest.mark.parametrize(
    ("kw", "module", "reason"),
    [
        ({"velocity": (0.1,)}, 2, "no_velocity"),  # an array shorter than the names
        ({"effort": (1.0,)}, 2, "no_effort"),
        ({"velocity": (math.nan, 0.2)}, 1, "non_finite"),
        ({"effort": (1.0, math.inf)}, 2, "non_finite"),
        ({"name": ["j2", "j3"], "velocity": (0.1, 0.2), "effort": (1.0, 2.0)}, 1, "joint_missing"),
    ],
)
def test_a_bad_state_is_counted_for_its_module_and_the_others_go_on(
    kw: dict[str, Any], module: int, reason: str
) -> None:
    p = pairer()
    p.command_array(1.0, [1.0, 1.0], 1.0)
    out = state(p, 1.0, **kw)
    assert module not in {s.module for s in out}
    assert counts(p, module) == {reason: 1}
    assert len(out) == 1 and counts(p, 3 - module) == {}


@pytest.mark.parametrize(("kw", "reason"), [({"velocity": ()}, "no_velocity"), ({"effort": ()}, "no_effort")])
def test_a_driver_that_measures_no_velocity_or_no_effort_is_counted_for_every_module(
    kw: dict[str, Any], reason: str
) -> None:
    p = pairer()
    p.command_array(1.0, [1.0, 1.0], 1.0)
    assert state(p, 1.0, **kw) == []
    assert counts(p, 1) == counts(p, 2) == {reason: 1}


def test_joints_in_any_order_are_read_by_name() -> None:
    p = pairer()
    p.command_array(1.0, [1.0, 2.0], 1.0)
    out = state(p, 1.0, name=["j2", "j1"], velocity=(0.2, 0.1), effort=(2.0, 1.0))
    assert {s.module: (s.qd, s.tau_s) for s in out} == {1: (0.1, 1.0), 2: (0.2, 2.0)}


def test_a_stamp_that_goes_back_is_refused_and_the_next_one_forward_goes() -> None:
    p = pairer()
    for t in (1.0, 1.001):
        p.command_array(t, [1.0, 1.0], t)
        assert len(state(p, t)) == 2
    assert state(p, 1.0005) == [] and counts(p, 1) == {"stamp_backwards": 1}
    p.command_array(1.002, [1.0, 1.0], 1.002)
    assert [s.seq for s in state(p, 1.002)] == [3, 3]


def test_a_command_that_stops_coming_leaves_states_unsent_after_the_timeout() -> None:
    p = pairer()
    p.command_array(1.0, [1.0, 1.0], 1.0)
    assert len(state(p, 1.0)) == 2
    assert state(p, 1.001) == [] and state(p, 1.003) == []  # waiting for their command
    assert p.expire(1.03) == []  # not yet the timeout
    # the timeout: the first holds the command 1 ms before it (within the tolerance), the second has none
    out = p.expire(1.053)
    assert [(s.module, s.t) for s in out] == [(1, 1.001), (2, 1.001)]
    assert counts(p, 1) == {"no_command": 1} and counts(p, 2) == {"no_command": 1}


def test_a_later_command_decides_at_once_and_a_non_finite_command_is_counted() -> None:
    p = pairer()
    state(p, 1.0)
    # the next command is stamped past the tolerance: the state has none, without waiting for the timeout
    assert p.command_array(1.01, [1.0, math.nan], 1.01) == []
    assert counts(p, 1) == {"no_command": 1} and counts(p, 2) == {"no_command": 1, "non_finite": 1}
    # a short command array: the joint past its end has no command
    state(p, 1.011)
    out = p.command_array(1.011, [1.0], 1.011)
    assert [s.module for s in out] == [1] and counts(p, 2)["joint_missing"] == 1


def test_the_mappings_errors_name_what_is_wrong() -> None:
    with pytest.raises(ValueError, match="carries no joint names"):
        mapping(commands={"topic": "/c"})
    with pytest.raises(ValueError, match=r"commands.joints has no entry for joint\(s\) \['j2'\]"):
        mapping(commands={"topic": "/c", "joints": ["j1"]})
    with pytest.raises(ValueError, match=r"\['j1'\] mapped to more than one module"):
        mapping(joints={1: "j1", 2: "j1"})
    with pytest.raises(ValueError, match="String should match pattern"):
        mapping(joint_states="joint states")
    with pytest.raises(ValueError, match=r"no gear ratio for mapped module\(s\) \[2\]"):
        StreamPairer(mapping(), {1: 100.0})


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["state", "command", "expire"]),
            st.floats(0.0, 0.01),  # the time step to the next message [s]
            st.booleans(),  # a NaN in it
        ),
        max_size=60,
    )
)
def test_every_state_is_sent_or_counted_once_and_each_modules_samples_move_forward(steps) -> None:
    p = pairer()
    t, states = 1.0, 0
    sent, refused = [], []
    for what, dt, bad in steps:
        t += dt
        if what == "state":
            states += 1
            sent += state(p, t, velocity=(math.nan if bad else 0.1, 0.2))
        elif what == "command":
            sent += p.command_array(t, [1.0, 1.0], t)
        else:
            sent += p.expire(t)
        refused += p.take_refused()
    sent += p.expire(t + 1.0)  # everything still waiting times out
    refused += p.take_refused()
    for m in (1, 2):
        mine = [s for s in sent if s.module == m]
        assert [s.seq for s in mine] == list(range(1, len(mine) + 1))
        assert all(a.t < b.t for a, b in itertools.pairwise(mine))
        assert len(mine) + sum(p.rejected[m][r] for r in PAIR_REASONS) == states
        # what it hands back as new, taken as it goes, adds up to its totals
        assert sum(1 for module, _ in refused if module == m) == sum(p.rejected[m].values())


def test_take_refused_hands_back_each_refusal_once() -> None:
    p = pairer()
    state(p, 1.0, velocity=())  # both modules: no velocity
    state(p, 1.001, effort=(1.0, math.nan))  # module 2: not finite
    assert sorted(p.take_refused()) == [(1, "no_velocity"), (2, "no_velocity"), (2, "non_finite")]
    assert p.take_refused() == []
    assert counts(p, 2) == {"no_velocity": 1, "non_finite": 1}
