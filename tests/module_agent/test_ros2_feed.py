"""The ROS 2 feed's subscriptions (:class:`module_agent.ros2_feed.Ros2Feed`); its pairing is
tests/mrr_contract/test_ros2_streams.py's, its messages over real sessions tests/integration/test_ros2_source.py's."""

from __future__ import annotations

from typing import Any

from module_agent.ros2_feed import Ros2Feed
from mrr_contract.config import default_config_path, load_robot_config


class _DeclarationOrder:
    """Stands in for a session where only the order of ``declare_subscriber`` is asked about."""

    def __init__(self) -> None:
        self.keys: list[str] = []

    def declare_subscriber(self, key: str, handler: Any) -> str:
        self.keys.append(key)
        return key


def test_the_commands_are_subscribed_before_the_states() -> None:
    # a state routed here before the router knew of the command subscriber would wait for a command never routed
    # here, and be counted ros2_no_command: the command subscriber goes first
    robot = load_robot_config(default_config_path("robots/panda.yaml"))
    feed = Ros2Feed(robot, [1, 2], lambda *a: None, lambda *a: None)
    session = _DeclarationOrder()
    feed.declare(session)  # type: ignore[arg-type]
    assert session.keys == [feed.command_key, feed.state_key]
    assert "effort_controller/commands" in feed.command_key and "joint_states" in feed.state_key
