"""``mrr agent --source ros2``: a ROS 2 robot's own topics over rmw_zenoh, paired into each hosted module's samples.

The agent host subscribes to the robot file's JointState topic and command topic as rmw_zenoh publishes them
(plain Zenoh keys: :func:`mrr_contract.ros2_messages.topic_key`; no ROS installation needed), decodes each put
(:mod:`mrr_contract.ros2_messages`), pairs states with commands (:class:`mrr_contract.ros2_streams.StreamPairer`,
the same rule a rosbag2 log is read by offline) and hands each module's sample to its agent in this process.
Straight into the host rather than republished as ``SampleMsg``: one hop less between the robot's publication
and the residual, and what could not be a sample is counted in the module's own health (``rejected``, under
``ros2_<reason>``), where an operator looks.

Times: a ``Float64MultiArray`` has no header, so states and commands are paired by their publishers' source
timestamps (rmw_zenoh's attachment; the arrival time for a put without one), both on the robot's clock; a
``JointState`` of commands by the header stamps. Each sample's ``seq`` is its state's sequence number from the
attachment, so a state lost on the way shows in the agent's ``missed``. Beside the pairing's reasons it counts
``not_cdr`` (a put that is not the message) and ``bad_attachment`` (an attachment that is not rmw_zenoh's: the
put is still read, with its arrival time), for every hosted module.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable

import zenoh

from mrr_contract.config import RobotConfig
from mrr_contract.ros2_messages import (
    COMMAND_ARRAY,
    JOINT_STATE,
    Attachment,
    CdrError,
    parse_attachment,
    read_command_array,
    read_joint_state,
    topic_key,
)
from mrr_contract.ros2_streams import PairedSample, StreamPairer
from mrr_contract.runtime import guarded, service_logger
from mrr_contract.wire import encode_sample_fields

__all__ = ["Ros2Feed"]

Take = Callable[[int, bytes, float | None], None]
Reject = Callable[[int, str, int, str], None]


class Ros2Feed:
    """The two subscriptions' callbacks and the pairing between them (one lock: the samples go out in order).

    Args:
        robot: the robot file, with its ``ros2:`` block.
        modules: the hosted modules (each must be mapped).
        take: ``take(module, SampleMsg payload, stamped)`` hands a sample to its agent (``stamped``: the state's
            source time [s since epoch], or ``None``).
        reject: ``reject(module, kind, count, detail)`` counts what could not be a sample in its health.
    """

    def __init__(self, robot: RobotConfig, modules: Iterable[int], take: Take, reject: Reject) -> None:
        mapping = robot.ros2
        if mapping is None:
            raise ValueError(f"{robot.source}: --source ros2 needs the robot file's ros2: block")
        hosted = list(modules)
        unmapped = [m for m in hosted if m not in mapping.joints]
        if unmapped:
            raise ValueError(f"module(s) {unmapped}: no joint in the robot file's ros2.joints ({mapping.joints})")
        self.mapping = mapping.model_copy(update={"joints": {m: mapping.joints[m] for m in hosted}})
        self.pairer = StreamPairer(self.mapping, {m: robot.module(m).gear_ratio for m in hosted})
        self.take, self.reject = take, reject
        self.log = service_logger("agent.ros2")
        self.lock = threading.Lock()
        self._headerless = self.mapping.commands.type == "Float64MultiArray"
        command_kind = COMMAND_ARRAY if self._headerless else JOINT_STATE
        self.state_key = topic_key(self.mapping.joint_states, JOINT_STATE, self.mapping.domain_id)
        self.command_key = topic_key(self.mapping.commands.topic, command_kind, self.mapping.domain_id)
        self.on_state = guarded(self.log, "a joint state")(self._on_state)
        self.on_command = guarded(self.log, "a command")(self._on_command)

    def declare(self, session: zenoh.Session) -> list[zenoh.Subscriber[None]]:
        """The two subscriptions, the commands' first: a state published after both are known to the router has
        its command (published after it) delivered too. Declared the other way round, a state that came before
        the router knew of the command subscriber waited for a command never routed here (``ros2_no_command``
        at start-up, seen on a loaded machine)."""
        commands = session.declare_subscriber(self.command_key, self.on_command)
        return [commands, session.declare_subscriber(self.state_key, self.on_state)]

    # ---------------------------------------------------------------- the callbacks
    def _attachment(self, sample: zenoh.Sample) -> Attachment | None:
        if sample.attachment is None:
            return None
        try:
            return parse_attachment(sample.attachment.to_bytes())
        except CdrError as exc:
            self._everyone("bad_attachment", str(exc))
            return None

    def _on_state(self, sample: zenoh.Sample) -> None:
        wall = time.time()
        att = self._attachment(sample)
        try:
            state = read_joint_state(sample.payload.to_bytes())
        except CdrError as exc:
            self._everyone("not_cdr", str(exc))
            return
        source = att.source_time if att is not None else wall
        with self.lock:
            out = self.pairer.on_state(
                state.stamp,
                state.name,
                state.position,
                state.velocity,
                state.effort,
                time.monotonic(),
                at=source if self._headerless else None,
                seq=att.sequence_number if att is not None else None,
            )
            self._send(out, source)

    def _on_command(self, sample: zenoh.Sample) -> None:
        wall = time.time()
        att = self._attachment(sample)
        payload = sample.payload.to_bytes()
        try:
            if self._headerless:
                data = read_command_array(payload).data
            else:
                commands = read_joint_state(payload)
        except CdrError as exc:
            self._everyone("not_cdr", str(exc))
            return
        with self.lock:
            now = time.monotonic()
            if self._headerless:
                out = self.pairer.command_array(att.source_time if att is not None else wall, data, now)
            else:
                out = self.pairer.on_command(
                    commands.stamp, dict(zip(commands.name, commands.effort, strict=False)), now
                )
            self._send(out, None)

    def expire(self) -> None:
        """States whose command did not come within the timeout go (counted): called from the heartbeat."""
        with self.lock:
            self._send(self.pairer.expire(time.monotonic()), None)

    # ---------------------------------------------------------------- out
    def _send(self, samples: list[PairedSample], stamped: float | None) -> None:
        for s in samples:
            self.take(s.module, encode_sample_fields(s.t, s.seq, s.q, s.qd, s.tau_cmd, s.tau_s), stamped)
        if self.pairer.refused:
            for (module, reason), new in Counter(self.pairer.take_refused()).items():
                self.reject(module, f"ros2_{reason}", new, f"{new} joint state(s) of {self.mapping.joint_states}")

    def _everyone(self, reason: str, detail: str) -> None:
        for module in self.mapping.joints:
            self.reject(module, f"ros2_{reason}", 1, detail)
