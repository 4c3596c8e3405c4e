"""A ROS 2 robot's JointState and commands: CDR written by ``rosbags`` (a library this project did not write), read
here; rmw_zenoh's keys, hashes and attachment."""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrr_contract.ros2_messages import (
    COMMAND_ARRAY,
    JOINT_STATE,
    CdrError,
    parse_attachment,
    read_command_array,
    read_joint_state,
    topic_key,
    write_attachment,
)

rosbags = pytest.importorskip("rosbags.typesys")
STORE = rosbags.get_typestore(rosbags.Stores.ROS2_JAZZY)
T = STORE.types


def joint_state(stamp: tuple[int, int], names: list[str], *columns: list[float], frame: str = "") -> Any:
    position, velocity, effort = (np.array(c, dtype=np.float64) for c in columns)
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]), frame_id=frame
    )
    return T["sensor_msgs/msg/JointState"](
        header=header, name=names, position=position, velocity=velocity, effort=effort
    )


def serialized(msg: Any, little_endian: bool = True) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msg.__msgtype__, little_endian=little_endian))


def test_the_type_hashes_are_rosbags_jazzy_ones() -> None:
    for kind in (JOINT_STATE, COMMAND_ARRAY):
        assert STORE.hash_rihs01(kind.name) == kind.type_hash
    assert JOINT_STATE.dds_name == "sensor_msgs::msg::dds_::JointState_"
    assert (
        topic_key("/joint_states", JOINT_STATE)
        == f"0/joint_states/sensor_msgs::msg::dds_::JointState_/{JOINT_STATE.type_hash}"
    )
    assert topic_key("/arm/forward_command_controller/commands", COMMAND_ARRAY, 7).startswith(
        "7/arm/forward_command_controller/commands/std_msgs::msg::dds_::Float64MultiArray_/RIHS01_"
    )
    for bad in ("", "/", "a//b", "/a/*"):
        with pytest.raises(ValueError, match="not a ROS 2 topic name"):
            topic_key(bad, JOINT_STATE)


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize(
    ("names", "position", "velocity", "effort"),
    [
        (["panda_joint1", "panda_joint2"], [0.1, -0.2], [1.5, -2.5], [0.3, 12.0]),
        (["j2", "j1", "j3"], [0.0, 1.0, 2.0], [], []),  # any order; a driver that measures no velocity nor effort
        ([], [], [], []),
        (["j1"], [math.nan], [math.inf], [-0.0]),  # read as they came: what is not finite is the bridge's to refuse
    ],
)
def test_a_joint_state_written_by_rosbags_reads_back(
    little_endian: bool, names: list[str], position: list[float], velocity: list[float], effort: list[float]
) -> None:
    msg = joint_state((1766500000, 123456789), names, position, velocity, effort, frame="base_link")
    got = read_joint_state(serialized(msg, little_endian))
    assert got.stamp == pytest.approx(1766500000.123456789, abs=1e-6)
    assert got.frame_id == "base_link" and got.name == tuple(names)
    for ours, theirs in ((got.position, position), (got.velocity, velocity), (got.effort, effort)):
        np.testing.assert_array_equal(np.array(ours), np.array(theirs))


def test_a_command_array_written_by_rosbags_reads_back() -> None:
    layout = T["std_msgs/msg/MultiArrayLayout"](
        dim=[T["std_msgs/msg/MultiArrayDimension"](label="joints", size=3, stride=3)], data_offset=0
    )
    msg = T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.array([0.5, -1.25, 3.0]))
    assert read_command_array(serialized(msg)).data == (0.5, -1.25, 3.0)
    bare = T["std_msgs/msg/Float64MultiArray"](
        layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=2), data=np.array([])
    )
    got = read_command_array(serialized(bare, little_endian=False))
    assert got.data == () and got.data_offset == 2


def test_bytes_that_are_not_the_message_are_named() -> None:
    good = serialized(joint_state((1, 0), ["j1"], [0.1], [0.2], [0.3]))
    cases = [
        (b"", "shorter than the CDR encapsulation header"),
        (b"\x00\x03\x00\x00" + good[4:], "is not plain CDR"),
        (good[:-4], "effort runs past the end"),
        (good[:12] + b"\xff\xff\xff\x7f" + good[16:], "does not fit the message"),
    ]
    for data, reason in cases:
        with pytest.raises(CdrError, match=reason):
            read_joint_state(data)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_any_bytes_decode_or_are_refused_never_crash(data: bytes) -> None:
    for read in (read_joint_state, read_command_array):
        with contextlib.suppress(CdrError):
            read(b"\x00\x01\x00\x00" + data)


def test_the_attachment_round_trips_and_a_wrong_one_is_refused() -> None:
    gid = bytes(range(16))
    raw = write_attachment(42, 1_766_500_000_123_456_789, gid)
    assert len(raw) == 33 and raw[16] == 16
    got = parse_attachment(raw)
    assert (got.sequence_number, got.source_timestamp, got.gid) == (42, 1_766_500_000_123_456_789, gid)
    assert got.source_time == pytest.approx(1_766_500_000.123456789)
    for bad in (raw[:-1], raw[:16] + b"\x08" + raw[17:]):
        with pytest.raises(CdrError, match="not rmw_zenoh's 33"):
            parse_attachment(bad)


@pytest.mark.parametrize(
    ("names", "columns"),
    [
        (["panda_joint1", "panda_joint2"], ([0.1, 0.2], [1.0, -2.0], [0.5, 12.25])),
        (["j1"], ([0.0], [], [])),
        ([], ([], [], [])),
    ],
)
def test_what_is_written_here_rosbags_reads_as_the_message(names: list[str], columns: tuple[list[float], ...]) -> None:
    from mrr_contract.ros2_messages import JointState, write_command_array, write_joint_state

    position, velocity, effort = (tuple(c) for c in columns)
    state = JointState(29.0123456789, "base", tuple(names), position, velocity, effort)
    theirs = STORE.deserialize_cdr(write_joint_state(state), "sensor_msgs/msg/JointState")
    assert (theirs.header.stamp.sec, theirs.header.stamp.nanosec) == (29, 12345679)
    assert theirs.header.frame_id == "base" and list(theirs.name) == names
    for got, want in zip((theirs.position, theirs.velocity, theirs.effort), columns, strict=True):
        assert got.tolist() == want
    command = STORE.deserialize_cdr(write_command_array([0.5, -1.0]), "std_msgs/msg/Float64MultiArray")
    assert command.data.tolist() == [0.5, -1.0] and list(command.layout.dim) == []
    # and it reads back here too
    position, velocity, effort = (tuple(c) for c in columns)
    assert read_joint_state(write_joint_state(state)) == JointState(
        29.012345679, "base", tuple(names), position, velocity, effort
    )
