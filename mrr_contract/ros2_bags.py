"""rosbag2 logs (MCAP or sqlite3 storage) as sample logs: a ROS 2 robot's joint states and commands, read through
the ``rosbags`` library (the ``ros2`` extra) and paired as the live path pairs them (:mod:`.ros2_streams`).

A bag is its folder (``metadata.yaml`` beside its storage files), as ``ros2 bag record`` writes it. The robot file's
``ros2:`` block says which topics to read and how (:class:`mrr_contract.ros2_mapping.Ros2Mapping`). The states are
paired with their commands by the bag's log time when the commands carry no header (``Float64MultiArray``), by
their header stamps otherwise; each sample's time is its state's header stamp.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import ConfigError, LogFormatError
from .logs import SampleLog
from .ros2_messages import COMMAND_ARRAY, JOINT_STATE
from .ros2_streams import PAIR_REASONS, PairedSample, StreamPairer

if TYPE_CHECKING:
    from .config import RobotConfig

__all__ = ["is_rosbag", "read_rosbag"]


def is_rosbag(path: str | Path) -> bool:
    """Whether ``path`` is a rosbag2 folder (it holds a ``metadata.yaml``)."""
    p = Path(path)
    return p.is_dir() and (p / "metadata.yaml").is_file()


def _stamp(header: Any) -> float:
    # t = sec + nanosec / 1e9 [s]
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def read_rosbag(path: str | Path, robot: RobotConfig) -> SampleLog:
    """The samples of the bag at ``path``, for ``robot``'s mapped modules.

    Raises:
        ConfigError: the robot file has no ``ros2:`` block, or ``rosbags`` is not installed.
        LogFormatError: the bag lacks a mapped topic or joint, or a topic has another type than the mapping's.
    """
    mapping = robot.ros2
    if mapping is None:
        why = "a rosbag2 log is read by the robot file's ros2: block (topics, joints); this one has none: give --robot"
        raise ConfigError(robot.source, [("ros2", why)])
    try:
        from rosbags.highlevel import AnyReader  # noqa: PLC0415 - the ros2 extra, loaded for a bag only
        from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415
    except ImportError as exc:
        why = f"reading a rosbag2 log needs rosbags: pip install 'mrr-fdi[ros2]' ({exc})"
        raise ConfigError("rosbag2", [("", why)]) from None
    path = str(path)
    gears = {m.id: m.gear_ratio for m in robot.modules if m.id in mapping.joints}
    pairer = StreamPairer(mapping, gears)
    command_type = JOINT_STATE.name if mapping.commands.type == "JointState" else COMMAND_ARRAY.name
    wanted = {mapping.joint_states: JOINT_STATE.name, mapping.commands.topic: command_type}
    samples: list[PairedSample] = []
    seen_joints: set[str] = set()
    states = 0
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        have = {c.topic: c.msgtype for c in reader.connections}
        missing = [f"{topic} ({kind})" for topic, kind in wanted.items() if topic not in have]
        if missing:
            raise LogFormatError(path, None, f"no {', '.join(missing)} in the bag; it has {sorted(have) or 'no topic'}")
        wrong = [f"{topic} is {have[topic]}, not {kind}" for topic, kind in wanted.items() if have[topic] != kind]
        if wrong:
            raise LogFormatError(path, None, "; ".join(wrong))
        connections = [c for c in reader.connections if c.topic in wanted]
        for conn, logged, raw in reader.messages(connections=connections):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            t_log = logged * 1e-9
            if conn.topic == mapping.joint_states:
                states += 1
                seen_joints.update(msg.name)
                at = None if mapping.commands.type == "JointState" else t_log
                samples += pairer.on_state(
                    _stamp(msg.header), list(msg.name), msg.position, msg.velocity, msg.effort, t_log, at
                )
            elif mapping.commands.type == "JointState":
                samples += pairer.on_command(_stamp(msg.header), dict(zip(msg.name, msg.effort, strict=False)), t_log)
            else:
                samples += pairer.command_array(t_log, msg.data.tolist(), t_log)
    samples += pairer.expire(math.inf)
    absent = [f"{j} (module {m})" for m, j in mapping.joints.items() if j not in seen_joints]
    if absent:
        raise LogFormatError(
            path, None, f"no joint {', '.join(absent)} in {mapping.joint_states}'s {states} message(s)"
        )
    if not samples:
        raise LogFormatError(path, None, f"no sample paired from {states} joint state(s): {_counted(pairer)}")
    samples.sort(key=lambda s: (s.t, s.module))
    column = {
        name: np.array([getattr(s, name) for s in samples], dtype=np.float64)
        for name in ("t", "q", "qd", "tau_cmd", "tau_s")
    }
    refused = _counted(pairer)
    return SampleLog(
        path=path,
        t=column["t"],
        module=np.array([s.module for s in samples], dtype=np.int64),
        q=column["q"],
        qd=column["qd"],
        tau_cmd=column["tau_cmd"],
        tau_s=column["tau_s"],
        comments=(f"rosbag2 {path}: {mapping.joint_states} paired with {mapping.commands.topic}",),
        warnings=(f"states not taken: {refused}",) if refused != "none" else (),
    )


def _counted(pairer: StreamPairer) -> str:
    """The pairer's refusals, per module and reason, in words."""
    parts = [
        f"module {m}: " + ", ".join(f"{r} {n}" for r, n in counts.items() if n)
        for m, counts in sorted(pairer.rejected.items())
        if any(counts[r] for r in PAIR_REASONS)
    ]
    return "; ".join(parts) or "none"
