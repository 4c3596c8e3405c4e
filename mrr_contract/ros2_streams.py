"""Pairing a ROS 2 robot's joint states with its torque commands into the model's samples, one module each.

Pure: the messages come in decoded (:mod:`mrr_contract.ros2_messages`, or a rosbag2 log's through ``rosbags``),
with the times they carry; nothing here reads a clock. The same pairing runs live (``mrr agent --source ros2``)
and over a rosbag2 log offline (:mod:`mrr_contract.ros2_bags`), so that both give the same samples.

**The rule.** A ``JointState`` is the sample clock: its ``header.stamp`` is the sample's time ``t``, its
``velocity`` the joint's ``qd``, its ``effort`` the torque sensor's ``tau_s``. A controller computes its command
from the state it has just read, so the state's command is the first one stamped in ``[t, t + pair_tolerance]``
(a ``JointState`` of commands: its header's stamp; a ``Float64MultiArray`` has none: the publisher's source
timestamp in rmw_zenoh's attachment, or the bag's log time), and the sample goes out as soon as it comes. While
none has, the state waits, until a command stamped after ``t + pair_tolerance`` has come or ``command_timeout``
has passed since the state did (:meth:`StreamPairer.expire`); it then takes the last command stamped in
``[t - pair_tolerance, t)`` (held from the state before), or, with none, it is not sent, and counted.

**What real topics do**, each counted per module under its reason, never guessed and never fatal:

=================== ==================================================================================
reason              what came
=================== ==================================================================================
``no_velocity``     a state whose ``velocity`` is empty (or shorter than ``name``)
``no_effort``       a state whose ``effort`` is empty (or shorter than ``name``)
``joint_missing``   a state without the module's joint, or a command without it
``non_finite``      a NaN or an infinity in the module's velocity, effort or command
``stamp_backwards`` a state stamped at or before the module's previous sample
``no_command``      no command within ``pair_tolerance`` of the state (the commands stopped, or run late)
=================== ==================================================================================

Units and sides (:class:`mrr_contract.ros2_mapping.Ros2Mapping`): ``tau_s`` is link side (a rotor-side sensor is
multiplied by the gear ratio), ``tau_cmd`` rotor side (a link-side command is divided by it).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from .ros2_mapping import Ros2Mapping

__all__ = ["PAIR_REASONS", "PairedSample", "StreamPairer"]

PAIR_REASONS = ("no_velocity", "no_effort", "joint_missing", "non_finite", "stamp_backwards", "no_command")
# commands kept to pair states with: at 1 kHz, half a second of them
_COMMANDS_KEPT = 512


@dataclass(frozen=True)
class PairedSample:
    """One module's sample, as ``SampleMsg`` carries it: ``t`` [s], ``q`` [rad], ``qd`` [rad/s], ``tau_cmd`` [Nm,
    rotor side], ``tau_s`` [Nm, link side]; ``seq`` its state's sequence number (rmw_zenoh's attachment), else the
    module's count of samples sent (1, 2, ...)."""

    module: int
    t: float
    seq: int
    q: float
    qd: float
    tau_cmd: float
    tau_s: float


@dataclass
class _Pending:
    stamp: float  # the sample's time [s]
    at: float  # the time it is paired by [s]
    arrived: float  # the caller's clock when it came [s]
    seq: int | None  # its publisher's sequence number, when known
    values: dict[int, tuple[float, float, float]]  # module -> (q, qd, tau_s), link side, checked


@dataclass
class StreamPairer:
    """Joint states and commands in, paired samples out (the module docstring has the rule).

    Args:
        mapping: the robot file's ``ros2:`` block.
        gear_ratios: each mapped module's gear ratio [-] (the robot file's).

    ``rejected[module][reason]`` counts what it refused (:data:`PAIR_REASONS`); :meth:`take_refused` what is new.
    """

    mapping: Ros2Mapping
    gear_ratios: Mapping[int, float]
    rejected: dict[int, dict[str, int]] = field(default_factory=dict)
    refused: list[tuple[int, str]] = field(default_factory=list)
    _pending: deque[_Pending] = field(default_factory=deque)
    _commands: list[tuple[float, dict[int, float]]] = field(default_factory=list)  # (stamp, module -> rotor side)
    _last_t: dict[int, float] = field(default_factory=dict)
    _seq: dict[int, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = sorted(set(self.mapping.joints) - set(self.gear_ratios))
        if missing:
            raise ValueError(f"no gear ratio for mapped module(s) {missing}")
        self.rejected = {m: dict.fromkeys(PAIR_REASONS, 0) for m in self.mapping.joints}
        self._module_of = self.mapping.module_of()

    def _count(self, module: int, reason: str) -> None:
        self.rejected[module][reason] += 1
        self.refused.append((module, reason))

    def take_refused(self) -> list[tuple[int, str]]:
        """What it refused since this was last called, ``(module, reason)`` each time (``rejected`` keeps the
        totals): so that a caller counting them elsewhere looks only at what is new."""
        out, self.refused = self.refused, []
        return out

    # ---------------------------------------------------------------- in
    def on_state(
        self,
        stamp: float,
        name: Sequence[str],
        position: Sequence[float],
        velocity: Sequence[float],
        effort: Sequence[float],
        arrived: float,
        at: float | None = None,
        seq: int | None = None,
    ) -> list[PairedSample]:
        """A ``JointState`` stamped ``stamp`` [s], come at ``arrived`` (the caller's clock [s]); the samples it
        completes (its own, when its command has come already; none otherwise yet).

        ``at``: the time to pair it by [s] (default ``stamp``): with commands that carry no header, the clock
        theirs are stamped by (rmw_zenoh's source timestamp, a bag's log time), the sample keeping ``stamp``.
        ``seq``: its publisher's sequence number (rmw_zenoh's attachment): the samples' ``seq``, so that a state
        lost on the way shows as one skipped.
        """
        index = {n: k for k, n in enumerate(name)}
        values: dict[int, tuple[float, float, float]] = {}
        for module, joint in self.mapping.joints.items():
            k = index.get(joint)
            if k is None:
                self._count(module, "joint_missing")
                continue
            if len(velocity) <= k:
                self._count(module, "no_velocity")
                continue
            if len(effort) <= k:
                self._count(module, "no_effort")
                continue
            q = position[k] if len(position) > k else math.nan
            qd, tau = velocity[k], effort[k]
            if not (math.isfinite(qd) and math.isfinite(tau)):
                self._count(module, "non_finite")
                continue
            last = self._last_t.get(module)
            if last is not None and stamp <= last:
                self._count(module, "stamp_backwards")
                continue
            self._last_t[module] = stamp
            # tau_s, link side: a rotor-side sensor times the gear ratio
            tau_s = tau * self.gear_ratios[module] if self.mapping.tau_s_side == "rotor" else tau
            values[module] = (q if math.isfinite(q) else 0.0, qd, tau_s)
        if values:
            self._pending.append(_Pending(stamp, stamp if at is None else at, arrived, seq, values))
        return self._release(arrived)

    def on_command(self, stamp: float, commands: Mapping[str, float], arrived: float) -> list[PairedSample]:
        """Commands by joint name stamped ``stamp`` [s] (a ``Float64MultiArray`` in its controller's joint order is
        :meth:`command_array`'s), come at ``arrived`` [s]; the samples it completes."""
        rotor: dict[int, float] = {}
        for joint, value in commands.items():
            module = self._module_of.get(joint)
            if module is None:
                continue
            if not math.isfinite(value):
                self._count(module, "non_finite")
                continue
            # tau_cmd, rotor side: a link-side command divided by the gear ratio
            rotor[module] = value / self.gear_ratios[module] if self.mapping.tau_cmd_side == "link" else value
        at = bisect.bisect_right(self._commands, stamp, key=lambda c: c[0])
        self._commands.insert(at, (stamp, rotor))
        if len(self._commands) > _COMMANDS_KEPT:
            del self._commands[: len(self._commands) - _COMMANDS_KEPT]
        return self._release(arrived)

    def command_array(self, stamp: float, data: Sequence[float], arrived: float) -> list[PairedSample]:
        """A ``Float64MultiArray`` of commands in the mapping's ``commands.joints`` order (a short one: the joints
        past its end have no command in it)."""
        joints = self.mapping.commands.joints
        return self.on_command(stamp, {j: data[k] for k, j in enumerate(joints) if k < len(data)}, arrived)

    def expire(self, now: float) -> list[PairedSample]:
        """Time passes: states that waited ``command_timeout`` for their command go, counted ``no_command``."""
        return self._release(now)

    # ---------------------------------------------------------------- out
    def _release(self, now: float) -> list[PairedSample]:
        out: list[PairedSample] = []
        tol = self.mapping.pair_tolerance
        newest = self._commands[-1][0] if self._commands else -math.inf
        while self._pending:
            state = self._pending[0]
            command = self._after(state.at)
            if command is None:
                if newest <= state.at + tol and now - state.arrived < self.mapping.command_timeout:
                    break  # its command may still come
                command = self._before(state.at)
            self._pending.popleft()
            out += self._pair(state, command)
        return out

    def _after(self, stamp: float) -> dict[int, float] | None:
        """The first command stamped in ``[stamp, stamp + tolerance]``: computed from this state."""
        k = bisect.bisect_left(self._commands, stamp, key=lambda c: c[0])
        if k < len(self._commands) and self._commands[k][0] <= stamp + self.mapping.pair_tolerance:
            return self._commands[k][1]
        return None

    def _before(self, stamp: float) -> dict[int, float] | None:
        """The last command stamped in ``[stamp - tolerance, stamp)``: held from the state before, or ``None``."""
        k = bisect.bisect_left(self._commands, stamp, key=lambda c: c[0])
        if k > 0 and self._commands[k - 1][0] >= stamp - self.mapping.pair_tolerance:
            return self._commands[k - 1][1]
        return None

    def _pair(self, state: _Pending, command: dict[int, float] | None) -> list[PairedSample]:
        out = []
        for module, (q, qd, tau_s) in state.values.items():
            if command is None:
                self._count(module, "no_command")
                continue
            tau_cmd = command.get(module)
            if tau_cmd is None:
                self._count(module, "joint_missing")
                continue
            self._seq[module] = self._seq.get(module, 0) + 1 if state.seq is None else state.seq
            out.append(PairedSample(module, state.stamp, self._seq[module], q, qd, tau_cmd, tau_s))
        return out
