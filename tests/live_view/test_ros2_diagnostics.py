"""``/diagnostics`` for ROS 2: the DiagnosticArray, its CDR and rmw_zenoh's key, tokens and attachment.

The CDR is checked with a decoder the project did not write: rosbags' ROS 2 Jazzy typestore (``deserialize_cdr``,
and ``serialize_cdr`` for the exact bytes); the type hash with its ``hash_rihs01``; the attachment with Zenoh's
own deserializer (``zenoh.ext.z_deserialize``, the Python side of the zenoh-ext format rmw_zenoh writes with).
"""

from __future__ import annotations

import re
import struct
from typing import Any

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import Int64, UInt8, z_deserialize

from live_view.ros2_cdr import (
    CDR_LE,
    DDS_TYPE_NAME,
    TYPE_HASH,
    TYPE_NAME,
    DiagnosticArray,
    DiagnosticStatus,
    Ros2DiagnosticsState,
    Ros2Graph,
    attachment,
    diagnostics_of,
    stale_diagnostics,
    to_cdr,
    topic_key,
)
from mrr_contract.ros2_graph import PUBLISHER_QOS
from mrr_contract.wire import DiagnosisMsg, ModuleState, ModuleView, SupervisorHealth

JAZZY = get_typestore(Stores.ROS2_JAZZY)
ZID = "8b20917502ee955ac4476e0266340d5c"
RAMP = DiagnosisMsg(
    kind="ramp", onset=28.983, zeta=-0.438, zeta_ci=0.01, parameter=-0.953, explained=1.0, ended=False, end=None
)
JOLT = DiagnosisMsg(
    kind="unknown", onset=29.055, zeta=-0.0117, zeta_ci=None, parameter=0.0, explained=0.4, ended=True, end=29.296
)


def view(*modules: ModuleView, level: int | None = None, message: str = "all OK") -> SupervisorHealth:
    worst = max((m.level for m in modules), default=0)
    return SupervisorHealth(
        robot="paper_two_link",
        level=worst if level is None else level,
        message=message,
        stamp=1_700_000_000.25,
        modules=list(modules),
        rejected={"health": 2, "topology": 0},
    )


def module(m: int, level: int, state: ModuleState, message: str = "", **kw: Any) -> ModuleView:
    present = state not in ("missing", "removed", "gone")
    return ModuleView(
        module=m, level=level, state=state, message=message or state, present=present, expected=True, **kw
    )


def decoded(array: DiagnosticArray) -> Any:
    return JAZZY.deserialize_cdr(to_cdr(array), TYPE_NAME)


def values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_the_type_hash_is_jazzys_and_the_key_is_rmw_zenohs() -> None:
    assert JAZZY.hash_rihs01(TYPE_NAME) == TYPE_HASH
    # rmw_zenoh docs/design.md: <domain_id>/<fully_qualified_name>/<type_name>/<type_hash>
    assert topic_key(0) == f"0/diagnostics/diagnostic_msgs::msg::dds_::DiagnosticArray_/{TYPE_HASH}"
    assert topic_key(7).startswith("7/diagnostics/")
    assert DDS_TYPE_NAME == "{}::msg::dds_::{}_".format(*TYPE_NAME.split("/msg/"))
    assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", TYPE_HASH)
    with pytest.raises(ValueError, match="domain id"):
        topic_key(-1)


def test_the_cdr_is_byte_for_byte_what_rosbags_serializes() -> None:
    array = diagnostics_of(
        view(
            module(1, 2, "fault", "ramp since 28.983 s", fault_latched=True, detection_time=29.088, diagnosis=RAMP),
            module(2, 1, "fault", "consequential of module 1", fault_latched=True, consequential_of=1),
            level=2,
            message="module 1 ERROR ramp",
        )
    )
    raw = to_cdr(array)
    assert raw[:4] == CDR_LE == b"\x00\x01\x00\x00"
    msg = JAZZY.deserialize_cdr(raw, TYPE_NAME)
    assert bytes(JAZZY.serialize_cdr(msg, TYPE_NAME)) == raw


LEVELS = [
    # (the supervisor's module view, the level byte, the message, values that must be there, values that must not)
    (module(1, 0, "monitoring"), 0, "monitoring", {"state": "monitoring", "fault_latched": "False"}, ["diagnosis"]),
    (module(1, 0, "converging"), 0, "converging", {"present": "True", "expected": "True"}, ["detection_time"]),
    (
        module(1, 2, "fault", "ramp since 28.983 s", fault_latched=True, detection_time=29.088, diagnosis=RAMP),
        2,
        "ramp since 28.983 s",
        {"fault_latched": "True", "detection_time": "29.088", "diagnosis": "ramp", "onset": "28.983", "zeta": "-0.438"},
        ["consequential_of", "end"],
    ),
    (
        module(
            2, 1, "fault", "consequential of module 1", fault_latched=True, detection_time=29.174, consequential_of=1
        ),
        1,
        "consequential of module 1",
        {"consequential_of": "1", "detection_time": "29.174"},
        ["diagnosis"],
    ),
    (
        module(2, 1, "fault", "x", fault_latched=True, detection_time=29.174, consequential_of=1, diagnosis=JOLT),
        1,
        "x",
        {"diagnosis": "unknown", "explained": "0.40", "ended": "True", "end": "29.296"},
        [],
    ),
    (module(3, 3, "monitoring", "no sample for 0.5 s"), 3, "no sample for 0.5 s", {"state": "monitoring"}, []),
    (module(3, 2, "missing", "expected, no agent"), 2, "expected, no agent", {"present": "False"}, []),
    (module(3, 0, "removed", "unplugged"), 0, "unplugged", {"state": "removed", "present": "False"}, []),
    (module(4, 1, "gone", "agent gone"), 1, "agent gone", {"state": "gone"}, []),
    (module(4, 0, "unknown", "no health yet"), 0, "no health yet", {"state": "unknown"}, []),
]


@pytest.mark.parametrize(("mv", "level", "message", "present", "absent"), LEVELS)
def test_each_module_is_a_status_rosbags_decodes(
    mv: ModuleView, level: int, message: str, present: dict[str, str], absent: list[str]
) -> None:
    msg = decoded(diagnostics_of(view(mv)))
    robot, status = msg.status
    assert robot.name == "mrr/paper_two_link" and robot.hardware_id == "paper_two_link"
    assert status.level == level and isinstance(status.level, int)
    assert status.name == f"mrr/paper_two_link/module {mv.module}"
    assert status.hardware_id == f"module {mv.module}"
    assert status.message == message
    got = values(status)
    assert {k: got.get(k) for k in present} == present
    assert not set(absent) & set(got)


def test_the_robot_comes_first_with_the_aggregated_level_then_the_modules_by_id() -> None:
    v = view(module(2, 1, "fault", "late"), module(1, 2, "fault", "first"), level=2, message="module 1 ERROR")
    msg = decoded(diagnostics_of(v, prefix="lab"))
    assert [s.name for s in msg.status] == [
        "lab/paper_two_link",
        "lab/paper_two_link/module 1",
        "lab/paper_two_link/module 2",
    ]
    assert [s.level for s in msg.status] == [2, 2, 1]
    assert msg.status[0].message == "module 1 ERROR"
    assert values(msg.status[0]) == {"modules": "1,2", "supervisor": "answers", "rejected health": "2"}
    # the header's stamp is the supervisor's wall clock
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (1_700_000_000, 250_000_000, "")


def test_a_silent_supervisor_makes_the_robot_and_its_last_modules_stale() -> None:
    state = Ros2DiagnosticsState("paper_two_link")
    first = decoded(state.of_silence("no supervisor answered", 5.5))
    assert [(s.name, s.level) for s in first.status] == [("mrr/paper_two_link", 3)]
    assert "no supervisor answered" in first.status[0].message
    state.of_answer(view(module(1, 0, "monitoring"), module(2, 2, "fault")))
    later = decoded(state.of_silence("timeout", 6.0))
    assert [(s.name, s.level) for s in later.status] == [
        ("mrr/paper_two_link", 3),
        ("mrr/paper_two_link/module 1", 3),
        ("mrr/paper_two_link/module 2", 3),
    ]
    assert (later.header.stamp.sec, later.header.stamp.nanosec) == (6, 0)
    assert stale_diagnostics("r", "x", 1.0, [2, 1, 2]).status[1].name == "mrr/r/module 1"


def test_odd_strings_and_stamps_stay_valid_cdr() -> None:
    odd = DiagnosticStatus(level=2, name="a\x00b", message="zéta ≈ −0.4 Nm \ud800", hardware_id="", values=(("", ""),))
    msg = decoded(DiagnosticArray(sec=0, nanosec=0, status=(odd,)))
    assert msg.status[0].name == "a\ufffdb" and msg.status[0].message.startswith("zéta ≈ −0.4 Nm")
    huge = view(module(1, 0, "monitoring")).model_copy(update={"stamp": 1e30})
    assert decoded(diagnostics_of(huge)).header.stamp.sec == 2**31 - 1
    with pytest.raises(ValueError, match="not a byte"):
        to_cdr(DiagnosticArray(sec=0, nanosec=0, status=(DiagnosticStatus(256, "", "", ""),)))
    with pytest.raises(ValueError, match="builtin_interfaces/Time"):
        to_cdr(DiagnosticArray(sec=0, nanosec=10**9, status=()))


text = st.text(max_size=12)


@settings(max_examples=150, deadline=None)
@given(
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=st.integers(0, 10**9 - 1),
    frame=text,
    # levels to 127: rosbags reads a ROS ``byte`` as int8 (ROS 2 has it an octet, 0-255; the levels are 0-3)
    statuses=st.lists(
        st.tuples(st.integers(0, 127), text, text, text, st.lists(st.tuples(text, text), max_size=3)), max_size=4
    ),
)
def test_any_array_round_trips_through_rosbags(
    sec: int, nanosec: int, frame: str, statuses: list[tuple[int, str, str, str, list[tuple[str, str]]]]
) -> None:
    # every string length, so every padding before a uint32, and every count of statuses and values; hypothesis'
    # text has no surrogates, and the NULs a ROS string cannot hold are left out (test_odd_strings_... has both)
    def c(s: str) -> str:
        return s.replace("\x00", "")

    clean = [(lv, c(n), c(m), c(h), [(c(k), c(v)) for k, v in kv]) for lv, n, m, h, kv in statuses]
    array = DiagnosticArray(
        sec=sec,
        nanosec=nanosec,
        frame_id=c(frame),
        status=tuple(DiagnosticStatus(lv, n, m, h, tuple(kv)) for lv, n, m, h, kv in clean),
    )
    msg = decoded(array)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (sec, nanosec, array.frame_id)
    got = [(s.level, s.name, s.message, s.hardware_id, [(kv.key, kv.value) for kv in s.values]) for s in msg.status]
    assert got == clean
    assert bytes(JAZZY.serialize_cdr(msg, TYPE_NAME)) == to_cdr(array)


def test_the_attachment_is_what_zenoh_ext_deserializes_as_rmw_zenohs() -> None:
    graph = Ros2Graph(0, ZID)
    raw = attachment(7, 1_700_000_000_123_456_789, graph.gid)
    # rmw_zenoh docs/design.md, "Publishers": 8 + 8 + 1 (the GID's length, 16) + 16 bytes
    assert len(raw) == 33 and raw[16] == 16
    seq, stamp, gid = z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(raw))
    assert (seq, stamp, bytes(gid)) == (7, 1_700_000_000_123_456_789, graph.gid)
    assert struct.unpack_from("<qq", raw) == (7, 1_700_000_000_123_456_789)
    with pytest.raises(ValueError, match="16 bytes"):
        attachment(1, 0, b"short")
    state = Ros2DiagnosticsState("paper_two_link")
    firsts = [z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(state.next_attachment(graph.gid, 5)))[0]]
    firsts.append(z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(state.next_attachment(graph.gid, 6)))[0])
    assert firsts == [1, 2]  # rmw_zenoh's publisher counts from 1


def parse_token(token: str) -> dict[str, str]:
    """A liveliness token split as rmw_zenoh's ``Entity::make(keyexpr)`` does (liveliness_utils.cpp)."""
    names = ["admin", "domain", "zid", "nid", "id", "kind", "enclave", "namespace", "node"]
    names += ["topic", "type", "hash", "qos"]
    parts = token.split("/")
    assert all(parts), token  # rmw_zenoh refuses a token with an empty part
    return dict(zip(names, parts, strict=False))


def test_the_liveliness_tokens_are_rmw_zenohs() -> None:
    graph = Ros2Graph(0, ZID)
    # rmw_zenoh docs/design.md, "Graph Cache": the talker's examples, here for /diagnostics in domain 0
    assert graph.node_token == f"@ros2_lv/0/{ZID}/0/0/NN/%/%/mrr_diagnostics"
    assert graph.publisher_token == (
        f"@ros2_lv/0/{ZID}/0/1/MP/%/%/mrr_diagnostics/%diagnostics/"
        f"diagnostic_msgs::msg::dds_::DiagnosticArray_/{TYPE_HASH}/::,10:,:,:,,"
    )
    node, pub = parse_token(graph.node_token), parse_token(graph.publisher_token)
    assert len(node) == 9 and len(pub) == 13
    assert (node["kind"], pub["kind"], node["nid"], node["id"], pub["nid"]) == ("NN", "MP", "0", "0", "0")
    assert pub["topic"].replace("%", "/") == "/diagnostics" and pub["hash"] == TYPE_HASH
    # keyexpr_to_qos: 6 fields by ':', history 2 and liveliness 3 by ','
    qos = PUBLISHER_QOS.split(":")
    assert len(qos) == 6 and qos[2] == ",10" and qos[5] == ",,"
    assert len(graph.gid) == 16 and graph.gid == Ros2Graph(0, ZID).gid != Ros2Graph(1, ZID).gid
    assert Ros2Graph(3, ZID, "lab_arm").node_token == f"@ros2_lv/3/{ZID}/0/0/NN/%/%/lab_arm"
    for bad in ({"domain_id": -1}, {"node_name": "9lives"}, {"node_name": "a-b"}, {"zid": ""}):
        with pytest.raises(ValueError):
            Ros2Graph(**{"domain_id": 0, "zid": ZID, **bad})  # type: ignore[arg-type]


def test_the_command_checks_its_domain_and_node_name_before_any_session(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from mrr_cli.main import build_parser, main

    args = build_parser().parse_args(["ros2-diagnostics", "--domain-id", "5", "--node-name", "arm_diag"])
    assert (args.domain_id, args.node_name, args.period) == (5, "arm_diag", 1.0)
    for bad, message in ((["--domain-id", "-1"], "not a ROS 2 domain id"), (["--node-name", "9x"], "node name")):
        with pytest.raises(SystemExit) as exit_:
            main(["ros2-diagnostics", *bad])
        assert exit_.value.code == 2 and message in capsys.readouterr().err
    monkeypatch.setenv("ROS_DOMAIN_ID", "lab")
    assert main(["ros2-diagnostics"]) == 2
    assert "ROS_DOMAIN_ID: 'lab' is not a ROS 2 domain id" in capsys.readouterr().err
