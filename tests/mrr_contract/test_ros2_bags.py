"""rosbag2 logs written by ``rosbags``' own writer (MCAP and sqlite3) read as sample logs, and detected as the same
samples' CSV is; a bag of the wrong types or without a mapped joint is refused, naming what is missing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mrr_contract.config import default_config_path, load_robot_config
from mrr_contract.errors import ConfigError, LogFormatError
from mrr_contract.logs import SampleLog, read_sample_log

rosbags_typesys = pytest.importorskip("rosbags.typesys")
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402 - after the skip

STORE = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
T = STORE.types
EXAMPLE = Path(__file__).parents[2] / "examples" / "two_link_ramp_fault.csv.gz"
JOINTS = ["shoulder", "elbow"]
WALL = 1_766_500_000.0  # the recorder's clock at the log's t = 0 [s]


@pytest.fixture(scope="module")
def robot_file() -> Path:
    """The paper's robot, whose ros2: block maps its joints as shoulder and elbow."""
    return default_config_path("robots/paper_two_link.yaml")


@pytest.fixture(scope="module")
def example() -> SampleLog:
    """The bundled example from t = 26 s on: the ramp fault at 29 s."""
    log = read_sample_log(EXAMPLE)
    keep = log.t >= 26.0
    return SampleLog(
        "late", log.t[keep], log.module[keep], log.q[keep], log.qd[keep], log.tau_cmd[keep], log.tau_s[keep]
    )


def _stamp(t: float) -> Any:
    sec = int(np.floor(t))
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9))


def write_bag(path: Path, log: SampleLog, gears: dict[int, float], storage: StoragePlugin, **change: Any) -> Path:
    """A ROS 2 arm's bag of ``log``: a JointState per time (link-side effort) and, 0.2 ms later, a Float64MultiArray
    of link-side commands; ``change`` alters it (``state_type``, ``names``)."""
    names = change.get("names", JOINTS)
    state_type = change.get("state_type", "sensor_msgs/msg/JointState")
    with Writer(path, version=9, storage_plugin=storage) as bag:
        states = bag.add_connection("/joint_states", state_type, typestore=STORE)
        commands = bag.add_connection("/effort_controller/commands", "std_msgs/msg/Float64MultiArray", typestore=STORE)
        rows = {m: log.rows_of(m) for m in (1, 2)}
        layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        for k in range(rows[1].size):
            i, j = rows[1][k], rows[2][k]
            t = float(log.t[i])
            logged = round((WALL + t) * 1e9)
            if state_type == "sensor_msgs/msg/JointState":
                msg = T[state_type](
                    header=T["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=""),
                    name=names,
                    position=np.array([log.q[i], log.q[j]]),
                    velocity=np.array([log.qd[i], log.qd[j]]),
                    effort=np.array([log.tau_s[i], log.tau_s[j]]),
                )
            else:
                msg = T[state_type](data=np.array([log.qd[i], log.qd[j]]), layout=layout)
            bag.write(states, logged, STORE.serialize_cdr(msg, state_type))
            command = np.array([log.tau_cmd[i] * gears[1], log.tau_cmd[j] * gears[2]])  # link side
            cmd = T["std_msgs/msg/Float64MultiArray"](layout=layout, data=command)
            bag.write(commands, logged + 200_000, STORE.serialize_cdr(cmd, "std_msgs/msg/Float64MultiArray"))
    return path


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3], ids=["mcap", "sqlite3"])
def test_a_bag_reads_as_the_samples_it_was_written_from(tmp_path: Path, robot_file: Path, example, storage) -> None:
    robot = load_robot_config(robot_file)
    gears = {m.id: m.gear_ratio for m in robot.modules}
    bag = write_bag(tmp_path / "run", example, gears, storage)
    got = read_sample_log(bag, robot)
    assert got.warnings == () and len(got) == len(example)
    for m in (1, 2):
        a, b = got.rows_of(m), example.rows_of(m)
        np.testing.assert_allclose(got.t[a], example.t[b], rtol=0, atol=1e-9)  # ns stamps
        np.testing.assert_array_equal(got.qd[a], example.qd[b])
        np.testing.assert_array_equal(got.tau_s[a], example.tau_s[b])
        # the link-side command back on the rotor side
        np.testing.assert_allclose(got.tau_cmd[a], example.tau_cmd[b], rtol=1e-15, atol=0)


def test_a_bag_detects_as_the_csv_of_the_same_samples(tmp_path: Path, robot_file: Path, example) -> None:
    from module_agent.offline import detect_log

    robot = load_robot_config(robot_file)
    bag = write_bag(tmp_path / "run", example, {m.id: m.gear_ratio for m in robot.modules}, StoragePlugin.MCAP)
    from mrr_contract.config import load_detector_config

    cfg = load_detector_config(robot=robot)
    rows_bag, sums_bag = detect_log(read_sample_log(bag, robot), robot, cfg)
    rows_csv, sums_csv = detect_log(example, robot, cfg)
    e_bag, e_csv = np.asarray(rows_bag)[:, 2], np.asarray(rows_csv)[:, 2]
    np.testing.assert_allclose(e_bag, e_csv, rtol=0, atol=1e-9)
    assert [s.first_fault_time for s in sums_bag] == pytest.approx([s.first_fault_time for s in sums_csv], abs=1e-9)
    assert sums_bag[0].first_fault_time is not None and 29.0 < sums_bag[0].first_fault_time < 29.3


def test_a_bag_without_what_the_mapping_names_is_refused_naming_it(tmp_path: Path, robot_file: Path, example) -> None:
    robot = load_robot_config(robot_file)
    short = SampleLog(
        "short", example.t[:200], example.module[:200], example.q[:200], example.qd[:200],
        example.tau_cmd[:200], example.tau_s[:200],
    )  # fmt: skip
    gears = {m.id: m.gear_ratio for m in robot.modules}
    wrong_type = write_bag(
        tmp_path / "wrong", short, gears, StoragePlugin.MCAP, state_type="std_msgs/msg/Float64MultiArray"
    )
    with pytest.raises(
        LogFormatError, match="/joint_states is std_msgs/msg/Float64MultiArray, not sensor_msgs/msg/JointState"
    ):
        read_sample_log(wrong_type, robot)
    no_elbow = write_bag(tmp_path / "renamed", short, gears, StoragePlugin.MCAP, names=["shoulder", "wrist"])
    with pytest.raises(LogFormatError, match=r"no joint elbow \(module 2\) in /joint_states's 100 message\(s\)"):
        read_sample_log(no_elbow, robot)
    with pytest.raises(LogFormatError, match="give --robot"):
        read_sample_log(no_elbow)
    with pytest.raises(ConfigError, match="read by the robot file's ros2: block"):
        read_sample_log(no_elbow, robot.model_copy(update={"ros2": None}))
    (tmp_path / "plain").mkdir()
    with pytest.raises(LogFormatError, match="not a rosbag2 log"):
        read_sample_log(tmp_path / "plain", robot)


def test_mrr_detect_calibrate_and_identify_read_a_bag(tmp_path: Path, robot_file: Path, example) -> None:
    import subprocess
    import sys

    robot = load_robot_config(robot_file)
    bag = write_bag(tmp_path / "run", example, {m.id: m.gear_ratio for m in robot.modules}, StoragePlugin.SQLITE3)

    def mrr(*args: str) -> subprocess.CompletedProcess[str]:
        argv = [sys.executable, "-m", "mrr_cli", *args, "--robot", str(robot_file)]
        return subprocess.run(argv, capture_output=True, text=True, timeout=300, check=False)

    detected = mrr("detect", "--samples", str(bag))
    assert detected.returncode == 0, detected.stderr
    assert "fault flagged on module(s) [1]" in detected.stdout
    assert "module 1: primary; ramp since 28.99" in detected.stdout
    ff = SampleLog(
        "ff", example.t[example.t < 28.5], example.module[example.t < 28.5], example.q[example.t < 28.5],
        example.qd[example.t < 28.5], example.tau_cmd[example.t < 28.5], example.tau_s[example.t < 28.5],
    )  # fmt: skip
    quiet = write_bag(tmp_path / "quiet", ff, {m.id: m.gear_ratio for m in robot.modules}, StoragePlugin.MCAP)
    calibrated = mrr("calibrate", "--samples", str(quiet), "--samples", str(quiet), "--out", str(tmp_path / "d.yaml"))
    assert calibrated.returncode == 0, calibrated.stderr
    identified = mrr("identify", "--samples", str(quiet), "--out", str(tmp_path / "r.yaml"))
    assert identified.returncode == 0, identified.stderr
    assert (tmp_path / "r.yaml").exists() and (tmp_path / "d.yaml").exists()
