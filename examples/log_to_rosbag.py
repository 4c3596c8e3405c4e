"""Write a sample log as the rosbag2 a ROS 2 arm's ``ros2 bag record`` would give, with the ``rosbags`` library.

    python examples/log_to_rosbag.py LOG BAG_FOLDER [--robot ROBOT.yaml] [--from T0] [--to T1] [--storage mcap]

For each sample time of the log (CSV, Parquet or MCAP: what ``mrr detect`` reads), one ``sensor_msgs/JointState``
on the robot file's ``ros2.joint_states`` topic (the mapped joints' position, velocity, and the torque sensor as
``effort``, on the side ``ros2.tau_s_side`` names), stamped with the sample time, and 0.2 ms later one
``std_msgs/Float64MultiArray`` of the commands in the controller's joint order on ``ros2.commands.topic`` (times
the gear ratio when ``ros2.tau_cmd_side`` is ``link``), as a ``forward_command_controller`` takes them. Each
message's log time is the sample time after a fixed wall-clock start. The messages are serialized by rosbags'
ROS 2 Jazzy type store, not by this project's writer: ``mrr detect --samples BAG_FOLDER --robot ROBOT.yaml``
then reads what a library this project did not write made (README, "Monitoring a ROS 2 robot").

Needs the ``ros2`` extra (``pip install 'mrr-fdi[ros2]'``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mrr_contract.config import load_robot_config
from mrr_contract.errors import ConfigError, LogFormatError
from mrr_contract.logs import read_sample_log

# the recorder's wall clock at the log's t = 0 [s since the epoch]: 2026-01-01 00:00 UTC
WALL_START = 1_767_225_600.0
# the controller's command follows its state by this much in the log [ns]
COMMAND_AFTER = 200_000


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="the sample log (CSV, Parquet, MCAP)")
    ap.add_argument("bag", help="the rosbag2 folder to write (must not exist)")
    ap.add_argument("--robot", default=None, help="robot file with a ros2: block (default: the paper's)")
    ap.add_argument("--from", dest="t0", type=float, default=-np.inf, help="first sample time kept [s]")
    ap.add_argument("--to", dest="t1", type=float, default=np.inf, help="samples before this time kept [s]")
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    args = ap.parse_args(argv)
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415 - the ros2 extra, said if missing
        from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415
    except ImportError as exc:
        print(f"log_to_rosbag: needs rosbags: pip install 'mrr-fdi[ros2]' ({exc})", file=sys.stderr)
        return 2
    try:
        robot = load_robot_config(args.robot)
        log = read_sample_log(args.log)
    except (ConfigError, LogFormatError) as exc:
        print(f"log_to_rosbag: {exc}", file=sys.stderr)
        return 2
    mapping = robot.ros2
    if mapping is None or mapping.commands.type != "Float64MultiArray":
        print(f"log_to_rosbag: {robot.source}: needs a ros2: block with Float64MultiArray commands", file=sys.stderr)
        return 2
    if Path(args.bag).exists():
        print(f"log_to_rosbag: {args.bag} exists; give a new folder", file=sys.stderr)
        return 2
    modules = sorted(mapping.joints)
    unmapped = [j for j in mapping.commands.joints if j not in mapping.joints.values()]
    if unmapped:
        print(f"log_to_rosbag: ros2.commands.joints {unmapped} map to no module: no command to write", file=sys.stderr)
        return 2
    missing = [m for m in modules if log.rows_of(m).size == 0]
    if missing:
        print(f"log_to_rosbag: {args.log} has no samples of mapped module(s) {missing}", file=sys.stderr)
        return 2
    # the samples at times every mapped module has, in the window
    rows = {m: log.rows_of(m) for m in modules}
    times = log.t[rows[modules[0]]]
    keep = (times >= args.t0) & (times < args.t1)
    for m in modules[1:]:
        keep &= np.isin(times, log.t[rows[m]])
    times = times[keep]
    index = {m: rows[m][np.searchsorted(log.t[rows[m]], times)] for m in modules}
    gear = {m.id: m.gear_ratio for m in robot.modules}
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    command_joints = [mapping.commands.joints.index(mapping.joints[m]) for m in modules]
    storage = StoragePlugin.MCAP if args.storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(args.bag, version=9, storage_plugin=storage) as bag:
        states = bag.add_connection(mapping.joint_states, "sensor_msgs/msg/JointState", typestore=store)
        commands = bag.add_connection(mapping.commands.topic, "std_msgs/msg/Float64MultiArray", typestore=store)
        for k, t in enumerate(times):
            i = [index[m][k] for m in modules]
            sec = int(np.floor(t))
            stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=min(round((t - sec) * 1e9), 999_999_999))
            # effort: the link-side sensor, or on the rotor side divided by the gear ratio
            rotor = mapping.tau_s_side == "rotor"
            tau_s = np.array([log.tau_s[r] / (gear[m] if rotor else 1.0) for m, r in zip(modules, i, strict=True)])
            state = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
                name=[mapping.joints[m] for m in modules],
                position=log.q[i],
                velocity=log.qd[i],
                effort=tau_s,
            )
            logged = round((WALL_START + t) * 1e9)
            bag.write(states, logged, store.serialize_cdr(state, "sensor_msgs/msg/JointState"))
            # the controller's joint order; a link-side command is the motor's times the gear ratio
            data = np.zeros(len(mapping.commands.joints))
            for m, r, c in zip(modules, i, command_joints, strict=True):
                data[c] = log.tau_cmd[r] * (gear[m] if mapping.tau_cmd_side == "link" else 1.0)
            command = T["std_msgs/msg/Float64MultiArray"](layout=layout, data=data)
            bag.write(commands, logged + COMMAND_AFTER, store.serialize_cdr(command, "std_msgs/msg/Float64MultiArray"))
    span = f"t = {times[0]:.3f} to {times[-1]:.3f} s" if times.size else "no sample time"
    print(f"log_to_rosbag: {args.bag}: {times.size} joint states and as many commands ({span}), {args.storage}")
    return 0 if times.size else 1


if __name__ == "__main__":
    raise SystemExit(main())
