"""Actuator faults and limits of the simulated robot (paper Section IV): what each module's actuator delivers.

The kinds are :data:`mrr_contract.kinds.FAULT_KINDS`; each has its output here (a test holds the two
lists equal), from an onset and until an optional end:

- ``free_swing``: the actuator's output torque is 0;
- ``ramp``: the output drifts from the command as ``rate (t - onset)``;
- ``saturation``: the output is clipped to ``+-level``;
- ``bias``: the output is the command less ``size``;
- ``gain_loss``: the output is ``gain`` times the command.

Whatever the fault, no actuator delivers more than its robot file's ``torque_limit``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from mrr_contract.errors import ConfigError
from mrr_contract.kinds import FaultKind
from mrr_contract.scenario import FaultConfig

__all__ = ["ActuatorFaults", "OUTPUT"]


def _saturated(f: FaultConfig, _t: float, u: float) -> float:
    assert f.level is not None  # the scenario's validation asks for it
    return min(max(u, -f.level), f.level)


# the actuator's output torque [Nm] under each fault, for its command u [Nm] at time t [s]
OUTPUT: dict[FaultKind, Callable[[FaultConfig, float, float], float]] = {
    "free_swing": lambda _f, _t, _u: 0.0,
    "ramp": lambda f, t, u: u - f.rate * (t - f.onset),
    "saturation": _saturated,
    "bias": lambda f, _t, u: u - f.size,
    "gain_loss": lambda f, _t, u: f.gain * u,
}


class ActuatorFaults:
    """The faults of a scenario and the actuators' limits: what each module's actuator delivers for a command.

    Args:
        limits: each module's ``torque_limit`` [Nm, rotor side], ``None`` for none (default: no limits).
    """

    def __init__(
        self,
        faults: Sequence[FaultConfig],
        module_ids: Sequence[int],
        source: str = "scenario",
        limits: Sequence[float | None] | None = None,
    ) -> None:
        problems = [
            (f"faults.{k}.module", f"is {f.module}; the robot has modules {list(module_ids)}")
            for k, f in enumerate(faults)
            if f.module not in module_ids
        ]
        if problems:
            raise ConfigError(source, problems)
        self._by_index = [[f for f in faults if f.module == mid] for mid in module_ids]
        self._limits = [(i, lim) for i, lim in enumerate(limits or []) if lim is not None]

    def applied(self, t: float, commands: Sequence[float]) -> list[float]:
        """Actuator output torques [Nm] at ``t`` for the controllers' ``commands``."""
        out = list(commands)
        for i, faults in enumerate(self._by_index):
            for f in faults:
                if f.onset <= t and (f.end is None or t < f.end):
                    out[i] = OUTPUT[f.kind](f, t, out[i])
        for i, lim in self._limits:
            out[i] = min(max(out[i], -lim), lim)
        return out
