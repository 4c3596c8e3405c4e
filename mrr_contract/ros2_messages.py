"""A ROS 2 robot's own streams as rmw_zenoh puts them: ``sensor_msgs/JointState`` and ``std_msgs/Float64MultiArray``.

Pure (``struct`` only: no Zenoh, no ROS, no clock read). What is read here, and where each format comes from:

**The messages** (ros2/common_interfaces, Jazzy; ``builtin_interfaces/msg/Time.msg``, ``std_msgs/msg/Header.msg``)::

    sensor_msgs/JointState         std_msgs/Header header   # Time stamp (int32 sec, uint32 nanosec), string frame_id
                                   string[] name
                                   float64[] position       # [rad] (or [m] for a prismatic joint)
                                   float64[] velocity       # [rad/s]
                                   float64[] effort         # [Nm]
    std_msgs/Float64MultiArray     MultiArrayLayout layout  # MultiArrayDimension[] dim (string label, uint32 size,
                                                            # uint32 stride), uint32 data_offset
                                   float64[] data

``JointState``'s ``name`` gives each entry's joint; ``velocity`` and ``effort`` may be empty (a driver that does
not measure them), else as long as ``name``. A ``forward_command_controller``'s ``~/commands`` is a
``Float64MultiArray`` whose ``data`` follows the controller's joint list (its parameters, not the message).

**CDR** (OMG CDR version 1, as Fast-CDR writes a ROS 2 message): a 4-byte encapsulation header (``00 01 00 00``
little-endian, ``00 00 00 00`` big-endian), then the fields in order, each primitive aligned to its own size
counted from the first byte after the header; a string is its ``uint32`` length counting a terminating NUL, its
bytes and the NUL; a sequence its ``uint32`` count, then its elements.

**rmw_zenoh** (ros2/rmw_zenoh, rmw_zenoh_cpp 0.2.4 and later; the files are named in
:mod:`live_view.ros2_cdr`, which writes ``/diagnostics`` the same way): a topic's data key is
``<domain_id>/<topic without its leading '/'>/<DDS type name>/<type hash>``, the DDS type name
``<package>::msg::dds_::<Type>_``, the type hash REP-2016's ``RIHS01_<sha256 hex>``; each put's attachment is the
publisher's sequence number (``int64`` LE, from 1), its source timestamp (``int64`` LE, ns since the epoch) and its
GID (a LEB128 length, 16, and 16 bytes).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = [
    "ATTACHMENT_SIZE",
    "Attachment",
    "CDR_BE",
    "CDR_LE",
    "COMMAND_ARRAY",
    "CdrError",
    "CdrWriter",
    "CommandArray",
    "GID_SIZE",
    "JOINT_STATE",
    "JointState",
    "MessageType",
    "parse_attachment",
    "read_command_array",
    "read_joint_state",
    "topic_key",
    "write_attachment",
    "write_command_array",
    "write_joint_state",
]

CDR_LE = b"\x00\x01\x00\x00"
CDR_BE = b"\x00\x00\x00\x00"
GID_SIZE = 16  # RMW_GID_STORAGE_SIZE (rmw/types.h)
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE
# a sequence longer than this many elements is not a robot's joint list (a corrupted count would allocate)
_MAX_ITEMS = 4096


@dataclass(frozen=True)
class MessageType:
    """A ROS 2 message type as rmw_zenoh names it on the wire."""

    name: str  # ``package/msg/Type``
    type_hash: str  # REP-2016 ``RIHS01_...`` of the Jazzy definition

    @property
    def dds_name(self) -> str:
        """``package::msg::dds_::Type_`` (rmw_zenoh's ``_create_type_name``)."""
        package, kind, short = self.name.split("/")
        return f"{package}::{kind}::dds_::{short}_"


# the hashes as rosbags' Jazzy type store computes them (tests/mrr_contract/test_ros2_messages.py holds them equal)
JOINT_STATE = MessageType(
    "sensor_msgs/msg/JointState", "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
)
COMMAND_ARRAY = MessageType(
    "std_msgs/msg/Float64MultiArray", "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
)


class CdrError(ValueError):
    """Bytes that are not the message they should be: the reason names the field and the offset."""


def topic_key(topic: str, kind: MessageType, domain_id: int = 0) -> str:
    """rmw_zenoh's data key of ``topic`` (``/joint_states``, ``/ns/controller/commands``) carrying ``kind``."""
    name = topic.strip("/")
    if not name or "//" in name or any(c in name for c in "*$#?"):
        raise ValueError(f"{topic!r} is not a ROS 2 topic name")
    if domain_id < 0:
        raise ValueError(f"domain id {domain_id}: must be >= 0")
    return f"{domain_id}/{name}/{kind.dds_name}/{kind.type_hash}"


class _Reader:
    """CDR version 1 after its encapsulation header; alignment counts from after the header."""

    def __init__(self, data: bytes, what: str) -> None:
        if len(data) < 4:
            raise CdrError(f"{what}: {len(data)} bytes, shorter than the CDR encapsulation header")
        header = bytes(data[:4])
        if header[:2] == CDR_LE[:2]:
            self.order = "<"
        elif header[:2] == CDR_BE[:2]:
            self.order = ">"
        else:
            raise CdrError(f"{what}: encapsulation {header[:2].hex()} is not plain CDR (0000 or 0001)")
        self.data = bytes(data)
        self.int32_, self.uint32_ = _INT32[self.order], _UINT32[self.order]
        self.size = len(data) - 4
        self.at = 0  # from after the header
        self.what = what

    def _take(self, size: int, align: int, field: str) -> int:
        """The field's offset in ``data``, past its alignment; it must fit."""
        self.at += -self.at % align
        end = self.at + size
        if end > self.size:
            raise CdrError(f"{self.what}: {field} runs past the end ({end} of {self.size} bytes)")
        start, self.at = self.at + 4, end
        return start

    def int32(self, field: str) -> int:
        return int(self.int32_.unpack_from(self.data, self._take(4, 4, field))[0])

    def uint32(self, field: str) -> int:
        return int(self.uint32_.unpack_from(self.data, self._take(4, 4, field))[0])

    def count(self, field: str) -> int:
        n = self.uint32(field)
        if n > _MAX_ITEMS:
            raise CdrError(f"{self.what}: {field} has {n} elements (more than {_MAX_ITEMS})")
        return n

    def string(self, field: str) -> str:
        n = self.uint32(field)
        if n == 0 or n > self.size - self.at:
            raise CdrError(f"{self.what}: {field}'s length {n} does not fit the message")
        start = self._take(n, 1, field)
        if self.data[start + n - 1] != 0:
            raise CdrError(f"{self.what}: {field} does not end in NUL")
        try:
            return self.data[start : start + n - 1].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"{self.what}: {field} is not UTF-8 ({exc})") from None

    def float64s(self, field: str) -> tuple[float, ...]:
        n = self.count(field)
        if n == 0:
            return ()
        return struct.unpack_from(f"{self.order}{n}d", self.data, self._take(8 * n, 8, field))


_INT32 = {order: struct.Struct(order + "i") for order in "<>"}
_UINT32 = {order: struct.Struct(order + "I") for order in "<>"}


@dataclass(frozen=True)
class JointState:
    """A decoded ``sensor_msgs/JointState``; ``stamp`` its header's time [s], the arrays as they came."""

    stamp: float
    frame_id: str
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


@dataclass(frozen=True)
class CommandArray:
    """A decoded ``std_msgs/Float64MultiArray`` (no header: its time is its arrival's or its attachment's)."""

    data: tuple[float, ...]
    data_offset: int = 0


def _stamp(r: _Reader) -> float:
    sec = r.int32("header.stamp.sec")
    nanosec = r.uint32("header.stamp.nanosec")
    if nanosec >= 10**9:
        raise CdrError(f"{r.what}: header.stamp.nanosec {nanosec} is not below 10^9")
    # t = sec + nanosec / 1e9 [s]
    return sec + nanosec * 1e-9


def read_joint_state(data: bytes) -> JointState:
    """Decode the CDR of a ``sensor_msgs/msg/JointState``.

    Raises:
        CdrError: the bytes are not one (too short, a length that does not fit, not UTF-8), named.
    """
    r = _Reader(data, "JointState")
    stamp = _stamp(r)
    frame_id = r.string("header.frame_id")
    names = tuple(r.string(f"name[{k}]") for k in range(r.count("name")))
    position = r.float64s("position")
    velocity = r.float64s("velocity")
    effort = r.float64s("effort")
    return JointState(stamp, frame_id, names, position, velocity, effort)


def read_command_array(data: bytes) -> CommandArray:
    """Decode the CDR of a ``std_msgs/msg/Float64MultiArray``.

    Raises:
        CdrError: the bytes are not one, named.
    """
    r = _Reader(data, "Float64MultiArray")
    for k in range(r.count("layout.dim")):
        r.string(f"layout.dim[{k}].label")
        r.uint32(f"layout.dim[{k}].size")
        r.uint32(f"layout.dim[{k}].stride")
    offset = r.uint32("layout.data_offset")
    return CommandArray(r.float64s("data"), offset)


class CdrWriter:
    """CDR version 1, little-endian, after the ``CDR_LE`` header; alignment counts from after it."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def _align(self, size: int) -> None:
        self.buf += b"\x00" * (-len(self.buf) % size)

    def octet(self, value: int) -> None:
        self.buf.append(value & 0xFF)

    def int32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack("<i", value)

    def uint32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack("<I", value)

    def string(self, text: str) -> None:
        # a ROS string holds no NUL (it ends one); a lone surrogate is not UTF-8: both replaced
        data = text.replace("\x00", "\ufffd").encode("utf-8", errors="replace") + b"\x00"
        self.uint32(len(data))
        self.buf += data

    def sequence_length(self, n: int) -> None:
        self.uint32(n)

    def float64s(self, values: tuple[float, ...] | list[float]) -> None:
        self.sequence_length(len(values))
        if values:
            self._align(8)
            self.buf += struct.pack(f"<{len(values)}d", *values)

    def bytes(self) -> bytes:
        return CDR_LE + bytes(self.buf)


def _time(t: float) -> tuple[int, int]:
    """``builtin_interfaces/Time`` of ``t`` [s]: whole seconds and nanoseconds below 10^9."""
    sec = int(t // 1)
    nanosec = round((t - sec) * 1e9)
    if nanosec >= 10**9:  # a t a hair below the next second
        sec, nanosec = sec + 1, nanosec - 10**9
    return sec, nanosec


def write_joint_state(msg: JointState) -> bytes:
    """``msg`` serialized as ROS 2 serializes a ``sensor_msgs/msg/JointState`` (CDR_LE)."""
    w = CdrWriter()
    sec, nanosec = _time(msg.stamp)
    w.int32(sec)
    w.uint32(nanosec)
    w.string(msg.frame_id)
    w.uint32(len(msg.name))
    for name in msg.name:
        w.string(name)
    for values in (msg.position, msg.velocity, msg.effort):
        w.float64s(values)
    return w.bytes()


def write_command_array(data: tuple[float, ...] | list[float]) -> bytes:
    """``data`` as a ``std_msgs/msg/Float64MultiArray`` with an empty layout (what a
    ``forward_command_controller``'s publisher sends), CDR_LE."""
    w = CdrWriter()
    w.uint32(0)  # layout.dim: none
    w.uint32(0)  # layout.data_offset
    w.float64s(data)
    return w.bytes()


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to each put: the publisher's sequence number, source time [ns] and GID."""

    sequence_number: int
    source_timestamp: int
    gid: bytes

    @property
    def source_time(self) -> float:
        """The source timestamp [s since the epoch]."""
        return self.source_timestamp * 1e-9


def write_attachment(sequence_number: int, source_timestamp: int, gid: bytes) -> bytes:
    """The attachment of one put, as rmw_zenoh's ``AttachmentData::serialize_to_zbytes`` writes it.

    ``int64`` sequence number, ``int64`` source timestamp [ns since epoch], both little-endian, then the GID as
    a zenoh-ext sequence of ``uint8``: its length as a LEB128 varint (16: one byte, ``0x10``) and its bytes.
    """
    gid = bytes(gid)
    if len(gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, not {len(gid)}")
    return struct.pack("<qqB", sequence_number, source_timestamp, GID_SIZE) + gid


def parse_attachment(data: bytes) -> Attachment:
    """Read an attachment :func:`write_attachment` (or rmw_zenoh) wrote.

    Raises:
        CdrError: not 33 bytes with a 16-byte GID.
    """
    if len(data) != ATTACHMENT_SIZE or data[16] != GID_SIZE:
        raise CdrError(
            f"attachment: {len(data)} bytes, not rmw_zenoh's {ATTACHMENT_SIZE} (sequence number, source "
            "timestamp, a 16-byte GID)"
        )
    seq, stamp = struct.unpack("<qq", data[:16])
    return Attachment(int(seq), int(stamp), bytes(data[17:]))
