"""A ROS 2 robot's own streams in: ``mrr agent --source ros2`` on rmw_zenoh's JointState and command keys.

The simulated Panda publishes as a ROS 2 arm (``mrr sim --ros2``: JointState, then the controller's
Float64MultiArray, each with rmw_zenoh's attachment); the agents pair them and find a fault. A third-party
publisher (this test's own Zenoh session, the messages written from their ROS definitions) sends what real topics
do wrong; each is counted in the module's health under its reason and the agent goes on.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest

from mrr_contract.client import AgentClient, NoAnswerError
from mrr_contract.config import default_config_path
from mrr_contract.ros2_graph import gid_of
from mrr_contract.ros2_messages import (
    COMMAND_ARRAY,
    JOINT_STATE,
    JointState,
    parse_attachment,
    topic_key,
    write_attachment,
    write_command_array,
    write_joint_state,
)
from tests.integration.conftest import Services, module_view, wait_until

pytestmark = pytest.mark.integration

PANDA = str(default_config_path("robots/panda.yaml"))
PANDA_DETECTOR = str(default_config_path("detectors/panda.yaml"))
TWO_LINK = str(default_config_path("robots/paper_two_link.yaml"))


def _health(services: Services, robot: str, module: int):
    try:
        return AgentClient(services._asking_session(), robot=robot, timeout=2.0).status(module).health
    except NoAnswerError:
        return None


def _status(services: Services, robot: str) -> dict[str, Any] | None:
    out = services.cli("status", "--json", "--robot", robot, "--timeout", "2")
    return json.loads(out.stdout) if out.returncode == 0 else None


def _patient_panda(folder: Path) -> str:
    """The bundled Panda with ``command_timeout`` 0.5 s instead of 0.05 s: on a busy machine the simulator's
    command can reach an agent more than 50 ms after its state (the two puts' processes descheduled in between),
    which the agent rightly counts ``ros2_no_command``; this test is about pairing a clean stream, not about
    the machine's scheduling (the timeout itself: the third-party test below, and tests/mrr_contract)."""
    text = Path(PANDA).read_text()
    for old, new in (
        ("command_timeout: 0.05", "command_timeout: 0.5"),
        ("urdf: panda.urdf", f"urdf: {Path(PANDA).with_name('panda.urdf')}"),
    ):
        assert old in text, old
        text = text.replace(old, new)
    (folder / "panda.yaml").write_text(text)
    return str(folder / "panda.yaml")


def test_the_simulated_panda_as_a_ros2_arm_is_watched_and_its_fault_found(services: Services, tmp_path: Path) -> None:
    services.router()
    services.supervisor("--robot", PANDA, "--expect", "1,2,3,4,5,6,7")
    ep = services.endpoint
    robot = _patient_panda(tmp_path)
    services.start(
        "agents", "agent", "--source", "ros2", "--robot", robot, "--detector", PANDA_DETECTOR, "--connect", ep
    )
    services.start("sim", "sim", "--robot", PANDA, "--ros2", "--connect", ep)

    def all_monitoring() -> bool:
        status = _status(services, PANDA)
        views = {m["module"]: m for m in status["modules"]} if status else {}
        return len(views) == 7 and all(v["present"] and v["state"] == "monitoring" for v in views.values())

    wait_until(all_monitoring, 60, interval=0.5)
    _the_arm_is_a_node_of_the_ros2_graph(services)
    before = _health(services, "panda", 4)
    assert before is not None and before.samples > 100, services.tail("agents", "sim")
    # a clean stream: every state paired, nothing refused
    assert not {k: v for k, v in before.rejected.items() if k.startswith("ros2_") and v}, before.rejected
    out = services.cli("inject", "--robot", PANDA, "--module", "4", "--kind", "bias", "--size", "0.05", "--in", "0.3")
    assert out.returncode == 0, out.stdout + out.stderr
    latched = wait_until(lambda: (h := _health(services, "panda", 4)) and h.fault_latched and h, 20)
    assert latched.detection_time is not None
    # and the supervisor has it, on module 4
    view = wait_until(lambda: (v := module_view(_status(services, PANDA), 4)) and v["fault_latched"] and v, 10)
    assert view["level"] == 2 and view["detection_time"] == latched.detection_time


def _the_arm_is_a_node_of_the_ros2_graph(services: Services) -> None:
    """Its node's and publishers' liveliness tokens are there, as rmw_zenoh's graph cache reads them, and each
    put's attachment carries its publisher's GID: the hash of that publisher's token."""
    session = services.session()
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok]
    parts = [t.split("/") for t in tokens]
    nodes = [p for p in parts if p[5] == "NN"]
    publishers = {p[9]: p for p in parts if p[5] == "MP"}
    assert [p[8] for p in nodes] == ["mrr_sim_arm"], tokens
    assert sorted(publishers) == ["%effort_controller%commands", "%joint_states"], tokens
    assert publishers["%joint_states"][10:12] == [JOINT_STATE.dds_name, JOINT_STATE.type_hash]
    assert publishers["%effort_controller%commands"][10:12] == [COMMAND_ARRAY.dds_name, COMMAND_ARRAY.type_hash]
    assert {p[2] for p in parts} == {nodes[0][2]}  # one session's
    got: list[bytes] = []
    sub = session.declare_subscriber(
        topic_key("/joint_states", JOINT_STATE), lambda s: got.append(s.attachment.to_bytes()) if s.attachment else None
    )
    wait_until(lambda: got, 5)
    sub.undeclare()
    token = next(t for t in tokens if "/MP/" in t and "%joint_states" in t)
    assert parse_attachment(got[0]).gid == gid_of(token)


def test_what_real_topics_do_wrong_is_counted_under_its_reason(services: Services) -> None:
    robot = TWO_LINK  # its ros2: block maps shoulder and elbow
    services.router()
    services.start("agents", "agent", "--source", "ros2", "--robot", str(robot), "--connect", services.endpoint)
    session = services.session()
    states = session.declare_publisher(topic_key("/joint_states", JOINT_STATE))
    commands = session.declare_publisher(topic_key("/effort_controller/commands", COMMAND_ARRAY))
    wait_until(lambda: _health(services, "paper_two_link", 1) is not None, 30)
    gid = bytes(range(16))
    seq = 0

    def put(t: float, *, velocity=(0.1, 0.2), effort=(0.01, 0.02), name=("shoulder", "elbow"), command=(1.0, 1.0)):
        nonlocal seq
        seq += 1
        now = time.time_ns()
        state = JointState(t, "", tuple(name), (0.0,) * len(name), tuple(velocity), tuple(effort))
        states.put(write_joint_state(state), attachment=write_attachment(seq, now, gid))
        if command is not None:
            commands.put(write_command_array(list(command)), attachment=write_attachment(seq, now, gid))

    t = 1.0
    for _ in range(50):  # a clean start
        t += 0.001
        put(t)
        time.sleep(0.001)
    put(t + 0.001, effort=())  # a driver that measures no effort
    put(t + 0.002, velocity=(float("nan"), 0.2))  # NaN on module 1
    put(t - 0.5)  # a stamp that goes back
    put(t + 0.003, name=("elbow",), velocity=(0.2,), effort=(0.02,))  # module 1's joint missing
    states.put(b"\x00\x01\x00\x00\xff", attachment=write_attachment(seq + 1, time.time_ns(), gid))  # not CDR
    seq += 1
    time.sleep(0.01)  # past the pairing's tolerance: the command before it is not its own
    put(t + 0.004, command=None)  # its command never comes
    time.sleep(0.3)  # past the command timeout
    for _ in range(20):  # and the stream goes on
        t += 0.001
        put(t + 0.01)
        time.sleep(0.001)

    def counted() -> dict[str, int] | None:
        h = _health(services, "paper_two_link", 1)
        if h is None:
            return None
        got = {k: v for k, v in h.rejected.items() if k.startswith("ros2_") and v}
        return got if len(got) >= 6 else None

    try:
        got = wait_until(counted, 10, interval=0.2)
    except AssertionError:
        h = _health(services, "paper_two_link", 1)
        raise AssertionError(f"module 1's health: {h}\n" + services.tail("agents")) from None
    assert got == {
        "ros2_no_effort": 1,
        "ros2_non_finite": 1,
        "ros2_stamp_backwards": 1,
        "ros2_joint_missing": 1,
        "ros2_not_cdr": 1,
        "ros2_no_command": 1,
    }, got
    h1 = _health(services, "paper_two_link", 1)
    assert h1 is not None and h1.samples >= 70 - 6
    assert services.procs["agents"].poll() is None  # never a crash


def test_a_bag_replayed_to_the_agents_gives_the_residuals_mrr_detect_gives(services: Services, tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin

    from module_agent.offline import detect_log
    from mrr_contract.config import load_detector_config, load_robot_config
    from mrr_contract.logs import SampleLog, read_sample_log
    from mrr_contract.wire import ResidualMsg, decode
    from tests.mrr_contract.test_ros2_bags import EXAMPLE, JOINTS, write_bag

    robot_file = TWO_LINK
    robot = load_robot_config(robot_file)
    assert list(robot.ros2.joints.values()) == JOINTS if robot.ros2 else False
    full = read_sample_log(EXAMPLE)
    keep = (full.t >= 26.0) & (full.t < 31.0)  # the ramp fault at 29 s
    log = SampleLog("late", *(getattr(full, c)[keep] for c in ("t", "module", "q", "qd", "tau_cmd", "tau_s")))
    bag = write_bag(tmp_path / "run", log, {m.id: m.gear_ratio for m in robot.modules}, StoragePlugin.MCAP)
    rows, summaries = detect_log(read_sample_log(bag, robot), robot, load_detector_config(robot=robot))
    offline = {(int(r[1]), round(r[0], 9)): (r[2], int(r[4])) for r in rows}

    services.router()
    services.start("agents", "agent", "--source", "ros2", "--robot", str(robot_file), "--connect", services.endpoint)
    live: dict[tuple[int, float], tuple[float, int]] = {}
    session = services.session()
    session.declare_subscriber(
        "mrr/paper_two_link/module/*/residual",
        lambda s: live.__setitem__(
            ((r := decode(ResidualMsg, s.payload.to_bytes())).module, round(r.t, 9)), (r.e, int(r.fault))
        ),
    )
    wait_until(lambda: _health(services, "paper_two_link", 1) is not None, 30)
    out = services.cli("replay", "--samples", str(bag), "--robot", str(robot_file))
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"mrr replay: {2 * log.rows_of(1).size} messages of" in out.stderr  # a state and a command per time
    wait_until(lambda: len(live) >= len(offline), 10)
    assert live.keys() == offline.keys()
    worst = max(abs(live[k][0] - offline[k][0]) for k in offline)
    assert worst < 1e-9, worst
    assert all(live[k][1] == offline[k][1] for k in offline)  # the same flags
    assert summaries[0].first_fault_time is not None  # and there was a fault in it
