"""Per-module controller of the simulated robot.

Each module's controller uses only its own measurements, as on a real MRR: the
decentralized joint-torque-sensing law of the paper's ref. [17],

    tau = M (qdd_d - kd (qd - qd_d) - kp (q - q_d)) + c_L tau_s / gamma + c_F F_hat(qd_d, tau_s)

with the friction feedforward ``F_hat`` of eq (4) at the robot file's (nominal)
parameters, evaluated at the desired velocity (its sign does not chatter at standstill
the way the measured velocity's does), ``c_F`` its share (``feedforward_scale``) and ``c_L`` the
share of the measured load fed forward (``load_feedforward``, 1 in the paper's law).

How the loop copes with a plant that is not its model (:mod:`sim_bus.truth`): it relies on the
feedforward, its PD part being weak against Table I's friction (``M kp`` = 1.5 Nm/rad at the rotor,
against Coulomb terms of 0.1-0.3 Nm). An actuator that delivers ``k > 1`` times its command feeds the
load back with the gain ``k c_L - 1``; ``c_L`` below ``1 / k`` keeps that negative. Table I's Coulomb
friction grows with the load 7 times as fast as the load's own reaction (``Fc dg/dtau_s`` against
``1 / gamma``): an error of its Coulomb part makes the drive lock while it brakes its load, so for such
actuators the study keeps that part's drift small (its config's header says how small).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrr_contract.config import ModuleConfig
from mrr_contract.friction import friction, friction_torque
from mrr_contract.scenario import ControllerConfig

from .trajectory import SineTrajectory

__all__ = ["BatchController", "JointTorqueController"]

F64 = NDArray[np.float64]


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
        tau = (
            self._M * (qdd_d - g.kd * (qd - qd_d) - g.kp * (q - q_d))
            + g.load_feedforward * tau_s / self.module.gear_ratio
        )
        if g.friction_feedforward:
            # eq (4) at the desired velocity and the measured load, the configured share of it
            tau += g.feedforward_scale * friction(qd_d, tau_s, self._theta, self._g1, self._g2)
        return tau


class BatchController:
    """:class:`JointTorqueController`'s law for ``R`` runs of ``n`` modules at once (arrays ``(R, n)``), each run
    its own gains, every run the robot file's (nominal) actuator and friction."""

    def __init__(self, modules: Sequence[ModuleConfig], gains: Sequence[ControllerConfig]) -> None:
        self._M = np.array([m.rotor_inertia * m.gear_ratio for m in modules])
        self._gamma = np.array([float(m.gear_ratio) for m in modules])
        self._theta = np.array([m.friction.theta for m in modules]).T  # (4, n)
        self._g1 = np.array([m.friction.g1 for m in modules])
        self._g2 = np.array([m.friction.g2 for m in modules])
        self._kp = np.array([[g.kp] for g in gains])
        self._kd = np.array([[g.kd] for g in gains])
        self._ff = np.array([[g.feedforward_scale if g.friction_feedforward else 0.0] for g in gains])
        self._load = np.array([[g.load_feedforward] for g in gains])

    def command(self, q: F64, qd: F64, tau_s: F64, q_d: F64, qd_d: F64, qdd_d: F64) -> F64:
        """Motor torque commands [Nm, rotor side] from each module's measurements and desired motion."""
        # tau = M (qdd_d - kd (qd - qd_d) - kp (q - q_d)) + c_L tau_s / gamma + c_F F_hat(qd_d, tau_s)
        tau = self._M * (qdd_d - self._kd * (qd - qd_d) - self._kp * (q - q_d)) + self._load * tau_s / self._gamma
        out: F64 = tau + self._ff * friction_torque(qd_d, tau_s, self._theta, self._g1, self._g2)
        return out
