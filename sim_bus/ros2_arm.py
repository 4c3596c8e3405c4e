"""The simulated robot as a ROS 2 arm publishes itself: ``sensor_msgs/JointState`` and its torque commands.

What ``mrr sim --ros2`` puts instead of the modules' ``SampleMsg``: each step, one ``JointState`` of every mapped
joint (``joint_state_broadcaster``'s: position, velocity, and as ``effort`` the joint torque sensor, link side, as
a Franka arm's ``tau_J``) and then one ``Float64MultiArray`` of the commands in the controller's joint order (a
``forward_command_controller``'s ``~/commands``; link side when the robot file's ``ros2.tau_cmd_side`` says so: the
motor command times the gear ratio). Both on rmw_zenoh's keys with its attachment (sequence number, source
timestamp, GID); the messages are written from their ROS definitions (:mod:`mrr_contract.ros2_messages`), no
ROS installation needed. The header stamps are the simulated time (a robot under ``use_sim_time``). The arm is
one node of the robot's ROS 2 graph, ``mrr_sim_arm`` by default, with its two publishers: the service declares
their liveliness tokens (:attr:`Ros2Arm.tokens`), and each put's GID is its publisher's, computed from its token
as rmw_zenoh does (:mod:`mrr_contract.ros2_graph`).

Pure: the service puts what :meth:`Ros2Arm.messages` gives.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from mrr_contract.ros2_graph import Ros2Node, gid_of
from mrr_contract.ros2_mapping import Ros2Mapping
from mrr_contract.ros2_messages import (
    COMMAND_ARRAY,
    JOINT_STATE,
    JointState,
    MessageType,
    topic_key,
    write_attachment,
    write_command_array,
    write_joint_state,
)

__all__ = ["DEFAULT_NODE_NAME", "Ros2Arm", "Ros2Put"]

DEFAULT_NODE_NAME = "mrr_sim_arm"


@dataclass(frozen=True)
class Ros2Put:
    """One put: its key, payload (CDR) and attachment."""

    key: str
    payload: bytes
    attachment: bytes


class _Publisher:
    def __init__(self, node: Ros2Node, entity_id: int, topic: str, kind: MessageType) -> None:
        self.key = topic_key(topic, kind, node.domain_id)
        self.token = node.publisher_token(entity_id, topic, kind)
        self.gid = gid_of(self.token)
        self.seq = 0

    def put(self, payload: bytes, now_ns: int) -> Ros2Put:
        self.seq += 1
        return Ros2Put(self.key, payload, write_attachment(self.seq, now_ns, self.gid))


class Ros2Arm:
    """The two publishers of a ROS 2 arm for the robot file's ``ros2:`` block.

    Args:
        mapping: the ``ros2:`` block (its commands a ``Float64MultiArray``).
        gear_ratios: each mapped module's gear ratio [-].
        zid: the id of the Zenoh session it puts on (``str(session.info.zid())``), for its graph tokens.
        node_name: its node's name in the ROS 2 graph.
    """

    def __init__(
        self, mapping: Ros2Mapping, gear_ratios: Mapping[int, float], zid: str, node_name: str = DEFAULT_NODE_NAME
    ) -> None:
        if mapping.commands.type != "Float64MultiArray":
            raise ValueError("the simulated arm publishes its commands as a Float64MultiArray")
        self.mapping = mapping
        self.gear_ratios = dict(gear_ratios)
        self.node = Ros2Node(mapping.domain_id, zid, node_name)
        self.state = _Publisher(self.node, 1, mapping.joint_states, JOINT_STATE)
        self.command = _Publisher(self.node, 2, mapping.commands.topic, COMMAND_ARRAY)
        self._module_of = mapping.module_of()

    @property
    def tokens(self) -> list[str]:
        """The liveliness tokens to declare while it publishes: its node's, then its two publishers'."""
        return [self.node.token, self.state.token, self.command.token]

    def messages(self, t: float, samples: Mapping[int, Sequence[float]], now_ns: int) -> list[Ros2Put]:
        """The puts of one step at simulated time ``t`` [s]: ``samples`` per module ``(q, qd, tau_cmd, tau_s)``
        (the model's sides), ``now_ns`` the wall clock [ns]. Modules the mapping does not name are left out; a
        step without every mapped joint publishes what it has (a joint not plugged is missing, as on a robot)."""
        joints = [(m, j) for m, j in self.mapping.joints.items() if m in samples]
        state = JointState(
            stamp=t,
            frame_id="",
            name=tuple(j for _, j in joints),
            position=tuple(samples[m][0] for m, _ in joints),
            velocity=tuple(samples[m][1] for m, _ in joints),
            # the joint torque sensor (link side), as JointState's effort; rotor side if the file says so
            effort=tuple(
                samples[m][3] / self.gear_ratios[m] if self.mapping.tau_s_side == "rotor" else samples[m][3]
                for m, _ in joints
            ),
        )
        commands = []
        for joint in self.mapping.commands.joints:
            m = self._module_of.get(joint)
            if m is None or m not in samples:
                break  # the controller's array ends where the plugged joints do
            tau_cmd = samples[m][2]
            # link side: the motor's command times the gear ratio
            commands.append(tau_cmd * self.gear_ratios[m] if self.mapping.tau_cmd_side == "link" else tau_cmd)
        return [
            self.state.put(write_joint_state(state), now_ns),
            self.command.put(write_command_array(commands), now_ns),
        ]
