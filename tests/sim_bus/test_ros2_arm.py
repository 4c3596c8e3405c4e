"""The simulated robot as a ROS 2 arm: its messages read back as the agents' pairing reads them, its graph tokens."""

from __future__ import annotations

import pytest

from mrr_contract.config import default_config_path, load_robot_config
from mrr_contract.ros2_graph import gid_of
from mrr_contract.ros2_messages import parse_attachment, read_command_array, read_joint_state
from mrr_contract.ros2_streams import StreamPairer
from sim_bus.ros2_arm import Ros2Arm

ZID = "8b20917502ee955ac4476e0266340d5c"


@pytest.fixture
def panda() -> tuple[Ros2Arm, StreamPairer]:
    robot = load_robot_config(default_config_path("robots/panda.yaml"))
    assert robot.ros2 is not None
    gears = {m.id: m.gear_ratio for m in robot.modules}
    return Ros2Arm(robot.ros2, gears, ZID), StreamPairer(robot.ros2, gears)


def test_its_messages_pair_back_into_the_samples_it_was_given(panda: tuple[Ros2Arm, StreamPairer]) -> None:
    arm, pairer = panda
    samples = {m: (0.1 * m, 0.01 * m, 0.2 * m, 3.0 * m) for m in range(1, 8)}  # (q, qd, tau_cmd, tau_s)
    state, command = arm.messages(1.25, samples, 1_700_000_000_000_000_000)
    js = read_joint_state(state.payload)
    att = parse_attachment(command.attachment)
    pairer.on_state(js.stamp, js.name, js.position, js.velocity, js.effort, 0.0, at=att.source_time)
    out = pairer.command_array(att.source_time, read_command_array(command.payload).data, 0.0)
    assert len(out) == 7
    for s in out:
        q, qd, tau_cmd, tau_s = samples[s.module]
        assert (s.t, s.q, s.qd, s.tau_s) == (1.25, q, qd, tau_s)
        # link side on the wire (times the gear ratio), rotor side again after the pairing: to rounding
        assert s.tau_cmd == pytest.approx(tau_cmd, rel=1e-12)


def test_it_is_one_node_whose_puts_carry_their_publishers_gid(panda: tuple[Ros2Arm, StreamPairer]) -> None:
    arm, _ = panda
    node, state_token, command_token = arm.tokens
    assert node == f"@ros2_lv/0/{ZID}/0/0/NN/%/%/mrr_sim_arm"
    assert "/0/1/MP/%/%/mrr_sim_arm/%joint_states/sensor_msgs::msg::dds_::JointState_/" in state_token
    assert "/0/2/MP/%/%/mrr_sim_arm/%effort_controller%commands/" in command_token
    for k in (1, 2):
        state, command = arm.messages(0.001 * k, {1: (0.0, 0.0, 0.0, 0.0)}, 5)
        for put, token in ((state, state_token), (command, command_token)):
            att = parse_attachment(put.attachment)
            assert (att.sequence_number, att.gid) == (k, gid_of(token))


def test_a_robot_with_a_ros2_block_runs_with_some_of_its_modules_plugged() -> None:
    """The live chain of the first modules (mrr sim, a hot-plug) is built although the ros2: block names them all."""
    from mrr_contract.scenario import ScenarioConfig
    from sim_bus.live import LiveRobot

    inventory = load_robot_config(default_config_path("robots/paper_two_link.yaml"))
    assert inventory.ros2 is not None and sorted(inventory.ros2.joints) == [1, 2]
    live = LiveRobot(inventory, 1, ScenarioConfig(seed=1))
    assert live.module_ids == [1] and live.step()
    live.plug()
    assert live.module_ids == [1, 2]
    live.unplug(2)
    assert live.module_ids == [1] and live.step()
