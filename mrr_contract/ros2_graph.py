"""A ROS 2 graph as rmw_zenoh declares it: liveliness tokens for a node and its publishers, and their GIDs.

Pure (no Zenoh session, no clock). What a publisher of this project (``mrr ros2-diagnostics``, ``mrr sim --ros2``,
``mrr replay --samples BAG``) declares so that ``ros2 node list`` and ``ros2 topic info -v`` on an rmw_zenoh
robot see it as a node of its own, with the formats read in rmw_zenoh's source (``rmw_zenoh_cpp/src/detail/
liveliness_utils.cpp``: ``Entity::Entity``, ``qos_to_keyexpr``, ``mangle_name``; ``rmw_publisher_data.cpp``:
``PublisherData::make``; ``docs/design.md``, "Graph Cache"):

- a node: ``@ros2_lv/<domain_id>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<node name>``;
- a publisher: ``@ros2_lv/<domain_id>/<zid>/<node id>/<publisher id>/MP/<enclave>/<namespace>/<node name>/
  <topic>/<DDS type name>/<type hash>/<qos>``;

each name mangled (every ``/`` becomes ``%``: the root namespace and the default enclave ``/`` are ``%``), the ids
the session's own counters in decimal, the QoS as ``qos_to_keyexpr`` writes it (``reliability:durability:
history,depth:deadline sec,nsec:lifespan sec,nsec:liveliness,lease sec,lease nsec``, each field empty where it is
rmw_zenoh's default: reliable, volatile, keep last 42, infinite durations, automatic liveliness).

**The GID** (``Entity::Entity``): the XXH3-128 hash (seed 0, xxHash's default secret: ``simplified_xxhash3.cpp``
is xxHash's portable code cut down) of the entity's whole token, its low 64 bits then its high 64 bits, each in
the machine's byte order (little-endian on the machines ROS 2 runs on). Computed here by the ``xxhash`` library,
so the GID in each put's attachment is the one ``ros2 topic info -v`` shows for the publisher's token.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import xxhash

from .ros2_messages import GID_SIZE, MessageType

__all__ = ["ADMIN_SPACE", "PUBLISHER_QOS", "Ros2Node", "gid_of", "mangle", "valid_node_name"]

# liveliness_utils.cpp: ADMIN_SPACE, NODE_STR, PUB_STR
ADMIN_SPACE = "@ros2_lv"
_NODE = "NN"
_PUBLISHER = "MP"
# reliable, volatile, keep last 10 (rclcpp's default for a publisher) in qos_to_keyexpr's form: only the depth
# differs from rmw_zenoh's default (qos.cpp: keep last 42)
PUBLISHER_QOS = "::,10:,:,:,,"
# rcl's node name rule (rmw_validate_node_name): letters, digits and '_', not starting with a digit
_NODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def valid_node_name(name: str) -> bool:
    """Whether ``name`` is a ROS 2 node name (``rmw_validate_node_name``)."""
    return bool(_NODE_NAME.match(name))


def mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: each ``/`` becomes ``%``."""
    return name.replace("/", "%")


def gid_of(token: str) -> bytes:
    """An entity's 16-byte GID, as rmw_zenoh makes it from its liveliness ``token``: XXH3-128, low half first."""
    # memcpy(gid, &low64, 8); memcpy(gid + 8, &high64, 8) on a little-endian machine: the 128-bit value's bytes,
    # least significant first
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


@dataclass(frozen=True)
class Ros2Node:
    """One node of a ROS 2 graph on a Zenoh session: its token, and its publishers' tokens and GIDs.

    Args:
        domain_id: ``ROS_DOMAIN_ID``.
        zid: the Zenoh session's id, as ``str(session.info.zid())`` gives it.
        name: the node's name (in the root namespace, with the default enclave).
        node_id: the node's id within the session (rmw_zenoh counts entities per session from 0).
    """

    domain_id: int
    zid: str
    name: str
    node_id: int = 0

    def __post_init__(self) -> None:
        if self.domain_id < 0:
            raise ValueError(f"domain id {self.domain_id}: must be >= 0")
        if not valid_node_name(self.name):
            raise ValueError(f"node name {self.name!r}: use letters, digits and '_', not starting with a digit")
        if not self.zid or "/" in self.zid or any(c in self.zid for c in "*$#?"):
            raise ValueError(f"zid {self.zid!r}: not a Zenoh session id")

    def _entity(self, entity_id: int, kind: str) -> str:
        enclave, namespace = mangle("/"), mangle("/")
        return (
            f"{ADMIN_SPACE}/{self.domain_id}/{self.zid}/{self.node_id}/{entity_id}/{kind}/"
            f"{enclave}/{namespace}/{mangle(self.name)}"
        )

    @property
    def token(self) -> str:
        """``@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/%/%/<node name>``."""
        return self._entity(self.node_id, _NODE)

    def publisher_token(self, entity_id: int, topic: str, kind: MessageType, qos: str = PUBLISHER_QOS) -> str:
        """The token of its publisher number ``entity_id`` of ``kind`` on ``topic`` (``/joint_states``)."""
        if entity_id == self.node_id:
            raise ValueError(f"entity id {entity_id} is the node's own")
        if not topic.startswith("/"):
            raise ValueError(f"topic {topic!r}: a fully qualified name starts with '/'")
        base = self._entity(entity_id, _PUBLISHER)
        return f"{base}/{mangle(topic)}/{mangle(kind.dds_name)}/{mangle(kind.type_hash)}/{qos}"
