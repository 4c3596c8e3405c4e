"""ROS 2 ``diagnostic_msgs/msg/DiagnosticArray`` from the supervisor's health: the message, its CDR, rmw_zenoh's keys.

Pure (no Zenoh, no clock read): :mod:`live_view.ros2_diagnostics` asks the supervisor, hands its answer (or its
silence) to a :class:`Ros2DiagnosticsState` and puts what comes back. No ROS installation is needed at run time:
the message is serialized by the small CDR writer below, and the test checks its bytes against a decoder this
project did not write (``rosbags``).

**The message** (ros2/common_interfaces, ``diagnostic_msgs/msg/DiagnosticArray.msg``, ``DiagnosticStatus.msg``,
``KeyValue.msg``; ``std_msgs/msg/Header.msg``, ``builtin_interfaces/msg/Time.msg``)::

    std_msgs/Header header            # builtin_interfaces/Time stamp (int32 sec, uint32 nanosec), string frame_id
    DiagnosticStatus[] status         # byte level, string name, string message, string hardware_id,
                                      # KeyValue[] values (string key, string value)

One status for the robot (the supervisor's aggregated level: the worst module's) and one per module the
supervisor knows or expects, with the levels the project already uses (:class:`mrr_contract.wire.Level`,
those of ``DiagnosticStatus``: OK 0, WARN 1, ERROR 2, STALE 3). Values (strings, as ROS has them):

==================== ============================================================================
key                  value
==================== ============================================================================
``state``            the agent's state, or ``missing``, ``removed``, ``gone``, ``unknown``
``present``          ``True``/``False``: the agent's liveliness token is there
``expected``         ``True``/``False``: the supervisor was told to expect the module
``fault_latched``    ``True``/``False``
``detection_time``   sample time the latched fault was flagged [s] (only with a latched fault)
``consequential_of`` the module whose fault this alarm follows (only for a consequential alarm)
``diagnosis``        the diagnosed kind: ``ramp``, ``free_swing``, ... (only once diagnosed)
``onset``            the fault's estimated start, sample time [s]
``zeta``             the actuator's output error at the end of the fit [Nm]
``explained``        share of the residual the fit explains [-]
``ended``            ``True``/``False``; ``end`` its estimated end [s] when ``True``
==================== ============================================================================

**CDR** (OMG CDR version 1, little-endian, as Fast-CDR writes a ROS 2 message): a 4-byte encapsulation header
``00 01 00 00`` (CDR_LE), then the fields in order, each primitive aligned to its own size counted from the
first byte after the header; a string is its ``uint32`` length counting a terminating NUL, its UTF-8 bytes and
the NUL; a sequence its ``uint32`` count, then its elements. ``byte`` needs no alignment.

**rmw_zenoh** (ros2/rmw_zenoh, as its Jazzy release, rmw_zenoh_cpp 0.2.4 and later, has it; every format below
was read in its source, the file named beside it):

- the data key: ``<domain_id>/<fully qualified topic name without its leading '/'>/<DDS type name>/<type hash>``
  (``docs/design.md``, "Topic and Service name mapping to Zenoh key expressions";
  ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``, ``TopicInfo::TopicInfo``), the DDS type name
  ``<package>::msg::dds_::<Type>_`` (``rmw_zenoh_cpp/src/detail/type_support_common.cpp``, ``_create_type_name``),
  the type hash REP-2016's ``RIHS01_<sha256 hex>`` of the type description (rosidl's
  ``rosidl_generator_type_description``);
- the payload: the CDR bytes (``rmw_zenoh_cpp/src/detail/rmw_publisher_data.cpp``, ``PublisherData::publish``);
- the attachment of each put: the sequence number (``int64``, little-endian, 1 for the first put), the source
  timestamp (``int64`` ns since the epoch, little-endian), the publisher's GID as a zenoh-ext sequence: its length
  (one byte, 16) and its 16 bytes (``rmw_zenoh_cpp/src/detail/attachment_helpers.cpp``,
  ``AttachmentData::serialize_to_zbytes``; ``docs/design.md``, "Publishers"). This is the format of rmw_zenoh_cpp
  0.2.4 (Jazzy) and 0.6.0 (Rolling) on (ros2/rmw_zenoh#605, #601); 0.2.3 and before put key/value pairs;
- the graph: a node's liveliness token and its publisher's, and the publisher's GID (the XXH3-128 hash of its
  token, as rmw_zenoh makes it): :mod:`mrr_contract.ros2_graph`, where their formats and sources are written.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

from mrr_contract.ros2_graph import Ros2Node, gid_of
from mrr_contract.ros2_messages import CdrWriter, MessageType, write_attachment
from mrr_contract.wire import DiagnosisMsg, Keys, Level, ModuleView, SupervisorHealth

__all__ = [
    "CDR_LE",
    "DDS_TYPE_NAME",
    "DEFAULT_NODE_NAME",
    "DiagnosticArray",
    "DiagnosticStatus",
    "Ros2DiagnosticsState",
    "Ros2Graph",
    "TOPIC",
    "TYPE_HASH",
    "TYPE_NAME",
    "attachment",
    "diagnostics_of",
    "module_status_name",
    "stale_diagnostics",
    "to_cdr",
    "topic_key",
]

TOPIC = "/diagnostics"
TYPE_NAME = "diagnostic_msgs/msg/DiagnosticArray"
# rmw_zenoh_cpp/src/detail/type_support_common.cpp, _create_type_name: "<message_namespace>::dds_::<name>_"
DDS_TYPE_NAME = "diagnostic_msgs::msg::dds_::DiagnosticArray_"
# REP-2016 type hash of diagnostic_msgs/msg/DiagnosticArray in ROS 2 Jazzy (rosidl_generator_type_description);
# tests/live_view/test_ros2_diagnostics.py checks it against rosbags' hash_rihs01 of its Jazzy typestore
TYPE_HASH = "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e"
# the encapsulation header of a little-endian CDR payload (CDR_LE), as Fast-CDR writes it for rmw_zenoh
CDR_LE = b"\x00\x01\x00\x00"
DIAGNOSTIC_ARRAY = MessageType(TYPE_NAME, TYPE_HASH)
DEFAULT_NODE_NAME = "mrr_diagnostics"
_INT32_MAX = 2**31 - 1


@dataclass(frozen=True)
class DiagnosticStatus:
    """``diagnostic_msgs/msg/DiagnosticStatus``: ``level`` OK 0, WARN 1, ERROR 2, STALE 3; ``values`` (key, value)."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class DiagnosticArray:
    """``diagnostic_msgs/msg/DiagnosticArray``: the header's stamp (``sec`` [s], ``nanosec`` [ns]) and the statuses."""

    sec: int
    nanosec: int
    status: tuple[DiagnosticStatus, ...]
    frame_id: str = ""


def module_status_name(robot: str, module: int, prefix: str = "mrr") -> str:
    """The status name of module ``module``: ``<prefix>/<robot>/module <id>`` (the robot's is ``<prefix>/<robot>``)."""
    return f"{Keys(robot, prefix).base}/module {module}"


def _flag(value: bool) -> str:
    # as diagnostic_updater writes a bool
    return "True" if value else "False"


def _diagnosis_values(d: DiagnosisMsg) -> list[tuple[str, str]]:
    out = [
        ("diagnosis", d.kind),
        ("onset", f"{d.onset:.3f}"),
        ("zeta", f"{d.zeta:.4g}"),
        ("explained", f"{d.explained:.2f}"),
        ("ended", _flag(d.ended)),
    ]
    if d.ended and d.end is not None:
        out.append(("end", f"{d.end:.3f}"))
    return out


def _module_status(m: ModuleView, robot: str, prefix: str) -> DiagnosticStatus:
    values = [
        ("state", m.state),
        ("present", _flag(m.present)),
        ("expected", _flag(m.expected)),
        ("fault_latched", _flag(m.fault_latched)),
    ]
    if m.detection_time is not None:
        values.append(("detection_time", f"{m.detection_time:.3f}"))
    if m.consequential_of is not None:
        values.append(("consequential_of", str(m.consequential_of)))
    if m.diagnosis is not None:
        values += _diagnosis_values(m.diagnosis)
    return DiagnosticStatus(
        level=m.level,
        name=module_status_name(robot, m.module, prefix),
        message=m.message,
        hardware_id=f"module {m.module}",
        values=tuple(values),
    )


def _stamp(seconds: float) -> tuple[int, int]:
    """``builtin_interfaces/Time`` of a wall-clock time [s since epoch], held within ``int32`` seconds."""
    if not math.isfinite(seconds) or seconds <= 0:
        return 0, 0
    if seconds >= _INT32_MAX + 1:
        return _INT32_MAX, 999_999_999
    # whole seconds apart: seconds * 1e9 would lose the nanoseconds (a double near 1.7e18 steps by 256 ns)
    sec = math.floor(seconds)
    nanosec = min(round((seconds - sec) * 1e9), 999_999_999)
    return sec, nanosec


def diagnostics_of(view: SupervisorHealth, prefix: str = "mrr") -> DiagnosticArray:
    """The supervisor's answer as a ``DiagnosticArray``: the robot first, then each module by id.

    The header's stamp is the supervisor's wall clock (``view.stamp``, [s since epoch]).
    """
    robot = DiagnosticStatus(
        level=view.level,
        name=Keys(view.robot, prefix).base,
        message=view.message,
        hardware_id=view.robot,
        values=(
            ("modules", ",".join(str(m.module) for m in sorted(view.modules, key=lambda m: m.module))),
            ("supervisor", "answers"),
            *((f"rejected {kind}", str(n)) for kind, n in sorted(view.rejected.items()) if n),
        ),
    )
    modules = [_module_status(m, view.robot, prefix) for m in sorted(view.modules, key=lambda m: m.module)]
    sec, nanosec = _stamp(view.stamp)
    return DiagnosticArray(sec=sec, nanosec=nanosec, status=(robot, *modules))


def stale_diagnostics(
    robot: str, reason: str, now: float, modules: Iterable[int] = (), prefix: str = "mrr"
) -> DiagnosticArray:
    """What is published while the supervisor does not answer: the robot STALE, saying why, and so each module.

    Args:
        reason: why there is no answer (the client's error), in the robot's message.
        now: the publisher's wall clock [s since epoch], the header's stamp.
        modules: the modules of the last answer, each STALE too, so that a monitor does not keep showing
            their last level as if it were current.
    """
    base = Keys(robot, prefix).base
    status = [
        DiagnosticStatus(
            level=Level.STALE,
            name=base,
            message=f"no answer from the supervisor: {reason}",
            hardware_id=robot,
            values=(("supervisor", "silent"),),
        )
    ]
    for m in sorted(set(modules)):
        status.append(
            DiagnosticStatus(
                level=Level.STALE,
                name=module_status_name(robot, m, prefix),
                message="no answer from the supervisor",
                hardware_id=f"module {m}",
                values=(("state", "unknown"),),
            )
        )
    sec, nanosec = _stamp(now)
    return DiagnosticArray(sec=sec, nanosec=nanosec, status=tuple(status))


def to_cdr(array: DiagnosticArray) -> bytes:
    """``array`` serialized as ROS 2 serializes a ``diagnostic_msgs/msg/DiagnosticArray``: CDR_LE header, then CDR.

    Raises:
        ValueError: a level outside 0-255 or a stamp outside ``builtin_interfaces/Time``'s range.
    """
    if not (-(2**31) <= array.sec <= _INT32_MAX and 0 <= array.nanosec < 10**9):
        raise ValueError(f"stamp {array.sec} s {array.nanosec} ns: not a builtin_interfaces/Time")
    w = CdrWriter()
    w.int32(array.sec)
    w.uint32(array.nanosec)
    w.string(array.frame_id)
    w.sequence_length(len(array.status))
    for s in array.status:
        if not 0 <= s.level <= 255:
            raise ValueError(f"status {s.name!r}: level {s.level} is not a byte")
        w.octet(s.level)
        w.string(s.name)
        w.string(s.message)
        w.string(s.hardware_id)
        w.sequence_length(len(s.values))
        for key, value in s.values:
            w.string(key)
            w.string(value)
    return w.bytes()


def topic_key(domain_id: int = 0) -> str:
    """rmw_zenoh's key of ``/diagnostics`` in domain ``domain_id``: ``<domain>/diagnostics/<DDS type>/<hash>``."""
    if domain_id < 0:
        raise ValueError(f"domain id {domain_id}: must be >= 0")
    return f"{domain_id}/{TOPIC.strip('/')}/{DDS_TYPE_NAME}/{TYPE_HASH}"


@dataclass(frozen=True)
class Ros2Graph:
    """The liveliness tokens that make one node and its ``/diagnostics`` publisher part of a ROS 2 graph
    (:class:`mrr_contract.ros2_graph.Ros2Node`).

    Args:
        domain_id: ``ROS_DOMAIN_ID``.
        zid: the Zenoh session's id, as ``str(session.info.zid())`` gives it.
        node_name: the node's name (in the root namespace, with the default enclave).
        node_id: the node's id within the session; ``publisher_id`` the publisher's.
    """

    domain_id: int
    zid: str
    node_name: str = DEFAULT_NODE_NAME
    node_id: int = 0
    publisher_id: int = 1

    def __post_init__(self) -> None:
        self.node  # noqa: B018 - checks the domain, the name and the zid now

    # computed once (a frozen dataclass: cached_property writes the instance's __dict__ itself)
    @cached_property
    def node(self) -> Ros2Node:
        """The node."""
        return Ros2Node(self.domain_id, self.zid, self.node_name, self.node_id)

    @property
    def node_token(self) -> str:
        """``@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/%/%/<node name>``."""
        return self.node.token

    @cached_property
    def publisher_token(self) -> str:
        """The node's token with ``MP``, the publisher's id, then topic, DDS type, type hash and QoS."""
        return self.node.publisher_token(self.publisher_id, TOPIC, DIAGNOSTIC_ARRAY)

    @property
    def topic_key(self) -> str:
        """Where the publisher puts: :func:`topic_key` of this domain."""
        return topic_key(self.domain_id)

    @cached_property
    def gid(self) -> bytes:
        """The publisher's 16-byte GID, as rmw_zenoh makes it from its token (XXH3-128)."""
        return gid_of(self.publisher_token)


def attachment(sequence_number: int, source_timestamp: int, gid: Sequence[int] | bytes) -> bytes:
    """The attachment of one put, as rmw_zenoh's ``AttachmentData::serialize_to_zbytes`` writes it
    (:func:`mrr_contract.ros2_messages.write_attachment`)."""
    return write_attachment(sequence_number, source_timestamp, bytes(gid))


class Ros2DiagnosticsState:
    """What one period publishes: the supervisor's answer as a ``DiagnosticArray``, or STALE when it has none.

    Keeps the modules of the last answer (for their STALE statuses) and the sequence number (1, 2, ... per put,
    as rmw_zenoh's publisher counts).
    """

    def __init__(self, robot: str, prefix: str = "mrr") -> None:
        Keys(robot, prefix)  # a bad name fails here, not at the first period
        self.robot = robot
        self.prefix = prefix
        self.modules: list[int] = []
        self.sequence_number = 0

    def of_answer(self, view: SupervisorHealth) -> DiagnosticArray:
        """The supervisor answered ``view``."""
        self.modules = [m.module for m in view.modules]
        return diagnostics_of(view, self.prefix)

    def of_silence(self, reason: str, now: float) -> DiagnosticArray:
        """No answer, for ``reason``, at ``now`` [s since epoch]."""
        return stale_diagnostics(self.robot, reason, now, self.modules, self.prefix)

    def next_attachment(self, gid: bytes, now_ns: int) -> bytes:
        """The next put's attachment, stamped ``now_ns`` [ns since epoch]."""
        self.sequence_number += 1
        return attachment(self.sequence_number, now_ns, gid)
