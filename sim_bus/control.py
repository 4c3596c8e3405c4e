"""Per-module controller, desired motion and actuator faults of the simulated robot.

Each module's controller uses only its own measurements, as on a real MRR: the
decentralized joint-torque-sensing law of the paper's ref. [17],

    tau = M (qdd_d - kd (qd - qd_d) - kp (q - q_d)) + tau_s / gamma + F_hat(qd_d, tau_s)

with the friction feedforward ``F_hat`` of eq (4) at the robot file's (nominal)
parameters, evaluated at the desired velocity (its sign does not chatter at standstill
the way the measured velocity's does).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mrr_contract.config import ModuleConfig
from mrr_contract.errors import ConfigError
from mrr_contract.scenario import ControllerConfig, FaultConfig, TrajectoryConfig

__all__ = ["ActuatorFaults", "DesiredMotion", "JointTorqueController", "default_trajectory"]

# default desired motions, module i takes entry (i - 1) mod len: |qd_d| up to ~2.5 rad/s
_DEFAULTS = (
    TrajectoryConfig(amplitudes=[0.8, 0.3, 0.1], frequencies=[1.3, 3.1, 7.0], phases=[0.0, 1.0, 2.0]),
    TrajectoryConfig(amplitudes=[0.7, 0.35, 0.08], frequencies=[1.7, 3.7, 8.3], phases=[0.5, 2.2, 0.3]),
    TrajectoryConfig(amplitudes=[0.6, 0.3, 0.1], frequencies=[1.1, 2.9, 6.1], phases=[1.5, 0.4, 2.7]),
)


def default_trajectory(module_id: int) -> TrajectoryConfig:
    """The built-in desired motion of a module with no trajectory in its scenario."""
    return _DEFAULTS[(module_id - 1) % len(_DEFAULTS)]


class DesiredMotion:
    """``q_d``, ``qd_d``, ``qdd_d`` of a sum of sines, on Python floats."""

    def __init__(self, cfg: TrajectoryConfig) -> None:
        phases = cfg.phases or [0.0] * len(cfg.amplitudes)
        self._terms = list(zip(cfg.amplitudes, cfg.frequencies, phases, strict=True))
        self._offset = cfg.offset

    def __call__(self, t: float) -> tuple[float, float, float]:
        q, qd, qdd = self._offset, 0.0, 0.0
        for A, w, p in self._terms:
            s, c = math.sin(w * t + p), math.cos(w * t + p)
            q += A * s
            qd += A * w * c
            qdd -= A * w * w * s
        return q, qd, qdd


@dataclass
class JointTorqueController:
    """One module's controller; sees only that module's measurements."""

    module: ModuleConfig
    desired: DesiredMotion
    gains: ControllerConfig

    def __post_init__(self) -> None:
        self._M = self.module.rotor_inertia * self.module.gear_ratio
        f = self.module.friction
        self._theta = f.theta
        self._g = (f.g1, f.g2)

    def command(self, t: float, q: float, qd: float, tau_s: float) -> float:
        """Motor torque command, rotor side [Nm], from this module's measurements at ``t``."""
        q_d, qd_d, qdd_d = self.desired(t)
        g = self.gains
        tau = self._M * (qdd_d - g.kd * (qd - qd_d) - g.kp * (q - q_d)) + tau_s / self.module.gear_ratio
        if g.friction_feedforward:
            B, Fc, Fs, Ftau = self._theta
            s = 1.0 if qd_d > 0.0 else (-1.0 if qd_d < 0.0 else 0.0)
            a = abs(tau_s)
            tau += (
                B * qd_d + ((1.0 + self._g[0] * a + self._g[1] * a * a) * Fc + Fs * math.exp(-Ftau * qd_d * qd_d)) * s
            )
        return tau


class ActuatorFaults:
    """The faults of a scenario: what each module's actuator delivers for a command."""

    def __init__(self, faults: Sequence[FaultConfig], module_ids: Sequence[int], source: str = "scenario") -> None:
        problems = [
            (f"faults.{k}.module", f"is {f.module}; the robot has modules {list(module_ids)}")
            for k, f in enumerate(faults)
            if f.module not in module_ids
        ]
        if problems:
            raise ConfigError(source, problems)
        self._by_index = [[f for f in faults if f.module == mid] for mid in module_ids]

    def applied(self, t: float, commands: Sequence[float]) -> list[float]:
        """Actuator output torques [Nm] at ``t`` for the controllers' ``commands``."""
        out = list(commands)
        for i, faults in enumerate(self._by_index):
            for f in faults:
                if t < f.onset or (f.end is not None and t >= f.end):
                    continue
                if f.kind == "free_swing":
                    out[i] = 0.0
                elif f.kind == "ramp":
                    out[i] -= f.rate * (t - f.onset)
                else:
                    assert f.level is not None
                    out[i] = min(max(out[i], -f.level), f.level)
        return out
