"""rmw_zenoh's graph tokens and GIDs, as its liveliness_utils.cpp writes and reads them."""

from __future__ import annotations

import struct

import pytest

from mrr_contract.ros2_graph import PUBLISHER_QOS, Ros2Node, gid_of, mangle, valid_node_name
from mrr_contract.ros2_messages import COMMAND_ARRAY, JOINT_STATE

ZID = "8b20917502ee955ac4476e0266340d5c"
# liveliness_utils.cpp, KeyexprIndex: the parts of a token in order (Backends, optional, left out)
PARTS = ["admin", "domain", "zid", "nid", "id", "kind", "enclave", "namespace", "node"]
PARTS += ["topic", "type", "hash", "qos"]


def parse(token: str) -> dict[str, str]:
    """A token split as ``Entity::make(keyexpr)`` splits it; rmw_zenoh refuses one with an empty part."""
    parts = token.split("/")
    assert all(parts), token
    return dict(zip(PARTS, parts, strict=False))


def test_the_gid_is_xxh3_128_of_the_token_low_half_first() -> None:
    # xxHash's own test vector: XXH3_128bits("") = {low64 0x6001C324468D497F, high64 0x99AA06D3014798D8}
    assert gid_of("") == struct.pack("<QQ", 0x6001C324468D497F, 0x99AA06D3014798D8)
    node = Ros2Node(0, ZID, "arm")
    token = node.publisher_token(1, "/joint_states", JOINT_STATE)
    assert len(gid_of(token)) == 16 and gid_of(token) == gid_of(token) != gid_of(token + "x")


def test_a_joint_state_publishers_token_reads_back_as_rmw_zenoh_reads_it() -> None:
    node = Ros2Node(3, ZID, "joint_state_broadcaster", node_id=2)
    assert node.token == f"@ros2_lv/3/{ZID}/2/2/NN/%/%/joint_state_broadcaster"
    pub = parse(node.publisher_token(5, "/joint_states", JOINT_STATE))
    assert len(pub) == len(PARTS)
    assert (pub["domain"], pub["nid"], pub["id"], pub["kind"]) == ("3", "2", "5", "MP")
    assert (pub["enclave"], pub["namespace"]) == ("%", "%")  # the root namespace and enclave, mangled
    assert pub["topic"] == "%joint_states" and pub["type"] == "sensor_msgs::msg::dds_::JointState_"
    assert pub["hash"] == JOINT_STATE.type_hash and pub["qos"] == PUBLISHER_QOS
    commands = parse(node.publisher_token(6, "/effort_controller/commands", COMMAND_ARRAY))
    assert commands["topic"] == "%effort_controller%commands"
    assert commands["type"] == "std_msgs::msg::dds_::Float64MultiArray_"


def test_the_qos_field_is_keyexpr_to_qos_s_six_fields() -> None:
    # keyexpr_to_qos: 6 fields by ':'; history (kind, depth), deadline, lifespan by ','; liveliness 3 by ','
    fields = PUBLISHER_QOS.split(":")
    assert len(fields) == 6
    assert [len(f.split(",")) for f in fields] == [1, 1, 2, 2, 2, 3]
    assert fields[2] == ",10"  # keep last (the default kind), depth 10 (not the default 42)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"domain_id": -1}, "domain id"),
        ({"name": "9lives"}, "node name"),
        ({"name": "a-b"}, "node name"),
        ({"zid": ""}, "zid"),
        ({"zid": "a/b"}, "zid"),
        ({"zid": "a*"}, "zid"),
    ],
)
def test_a_bad_node_is_refused_naming_what(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Ros2Node(**{"domain_id": 0, "zid": ZID, "name": "arm", **kwargs})  # type: ignore[arg-type]


def test_a_publisher_needs_its_own_id_and_a_fully_qualified_topic() -> None:
    node = Ros2Node(0, ZID, "arm")
    with pytest.raises(ValueError, match="node's own"):
        node.publisher_token(0, "/joint_states", JOINT_STATE)
    with pytest.raises(ValueError, match="starts with '/'"):
        node.publisher_token(1, "joint_states", JOINT_STATE)
    assert mangle("/a/b") == "%a%b" and valid_node_name("_x1") and not valid_node_name("")
