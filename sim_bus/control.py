"""Per-module controller of the simulated robot.

Each module's controller uses only its own measurements, as on a real MRR: the
decentralized joint-torque-sensing law of the paper's ref. [17],

    tau = M (qdd_d - kd (qd - qd_d) - kp (q - q_d)) + tau_s / gamma + F_hat(qd_d, tau_s)

with the friction feedforward ``F_hat`` of eq (4) at the robot file's (nominal)
parameters, evaluated at the desired velocity (its sign does not chatter at standstill
the way the measured velocity's does).
"""

from __future__ import annotations

from dataclasses import dataclass

from mrr_contract.config import ModuleConfig
from mrr_contract.friction import friction
from mrr_contract.scenario import ControllerConfig

from .trajectory import SineTrajectory

__all__ = ["JointTorqueController"]


@dataclass
class JointTorqueController:
    """One module's controller; sees only that module's measurements."""

    module: ModuleConfig
    desired: SineTrajectory
    gains: ControllerConfig

    def __post_init__(self) -> None:
        self._M = self.module.rotor_inertia * self.module.gear_ratio
        f = self.module.friction
        self._theta = f.theta
        self._g1, self._g2 = f.g1, f.g2

    def command(self, t: float, q: float, qd: float, tau_s: float) -> float:
        """Motor torque command, rotor side [Nm], from this module's measurements at ``t``."""
        q_d, qd_d, qdd_d = self.desired(t)
        g = self.gains
        tau = self._M * (qdd_d - g.kd * (qd - qd_d) - g.kp * (q - q_d)) + tau_s / self.module.gear_ratio
        if g.friction_feedforward:
            # eq (4) at the desired velocity and the measured load, the configured share of it
            tau += g.feedforward_scale * friction(qd_d, tau_s, self._theta, self._g1, self._g2)
        return tau
