"""A robot file's ``ros2:`` block: which ROS 2 topics carry a robot's joint states and torque commands, which joint
is which module, and which side and unit each value is on.

The model's samples (docs/protocol.md, ``SampleMsg``) are the joint's velocity ``qd`` [rad/s] and its torque
sensor ``tau_s`` [Nm] on the link side, and the motor's command ``tau_cmd`` [Nm] on the rotor side. A ROS 2 arm
publishes ``sensor_msgs/JointState`` (for a Franka arm, ``effort`` is the measured link-side torque tau_J) and
commands on a controller's topic, usually link-side joint torques: a link-side command is divided by the
module's gear ratio (``tau_cmd_side: link``), a rotor-side torque sensor multiplied by it (``tau_s_side: rotor``)::

    ros2:
      domain_id: 0
      joint_states: /joint_states                # sensor_msgs/JointState: qd from velocity, tau_s from effort
      commands:
        topic: /effort_controller/commands
        type: Float64MultiArray                  # or JointState (its effort), e.g. a controller state's output
        joints: [panda_joint1, panda_joint2]     # a Float64MultiArray's order: the controller's joint list
      joints: {1: panda_joint1, 2: panda_joint2}  # module id -> joint name
      tau_s_side: link
      tau_cmd_side: link
      pair_tolerance: 0.002                      # a command within this of a state's stamp is its command [s]
      command_timeout: 0.05                      # no command this long after a state: it is not paired [s]
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from ._fields import PositiveFloat, _Model

__all__ = ["CommandSource", "Ros2Mapping"]

Side = Literal["link", "rotor"]
_TOPIC = r"^(/[A-Za-z_~{][A-Za-z0-9_{}]*)+$"


class CommandSource(_Model):
    """Where the torque commands come from."""

    topic: Annotated[str, Field(pattern=_TOPIC, description="a ROS 2 topic name, /ns/controller/commands")]
    type: Literal["Float64MultiArray", "JointState"] = Field(
        default="Float64MultiArray",
        description="std_msgs/Float64MultiArray (a forward_command_controller's ~/commands: joints in the order of "
        "`joints`) or sensor_msgs/JointState (its effort, by name)",
    )
    joints: list[str] = Field(
        default_factory=list, description="a Float64MultiArray's joint order (its controller's `joints` parameter)"
    )

    @model_validator(mode="after")
    def _order(self) -> CommandSource:
        if self.type == "Float64MultiArray" and not self.joints:
            raise ValueError("a Float64MultiArray carries no joint names: give `joints`, the controller's order")
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"joints repeat a name: {self.joints}")
        return self


class Ros2Mapping(_Model):
    """The ``ros2:`` block of a robot file (the module docstring has an example)."""

    domain_id: Annotated[int, Field(ge=0, le=232)] = Field(default=0, description="ROS_DOMAIN_ID")
    joint_states: Annotated[str, Field(pattern=_TOPIC)] = Field(
        default="/joint_states", description="the sensor_msgs/JointState topic (joint_state_broadcaster's)"
    )
    commands: CommandSource
    joints: Annotated[dict[int, str], Field(min_length=1)] = Field(description="module id -> joint name")
    tau_s_side: Side = Field(default="link", description="the side JointState's effort is measured on")
    tau_cmd_side: Side = Field(default="link", description="the side the commands are torques of")
    pair_tolerance: PositiveFloat = Field(
        default=0.002, description="a command stamped within this of a state's stamp is that state's command [s]"
    )
    command_timeout: PositiveFloat = Field(
        default=0.05, description="a state with no command within this long is not paired: counted, not sent [s]"
    )

    @model_validator(mode="after")
    def _joints(self) -> Ros2Mapping:
        names = list(self.joints.values())
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"joints: {twice} mapped to more than one module")
        if self.commands.type == "Float64MultiArray":
            missing = [n for n in names if n not in self.commands.joints]
            if missing:
                raise ValueError(f"commands.joints has no entry for joint(s) {missing}: their commands cannot be read")
        return self

    def module_of(self) -> dict[str, int]:
        """Joint name -> module id."""
        return {name: module for module, name in self.joints.items()}
