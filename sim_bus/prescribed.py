"""Sample logs of the paper's two-link robot along a prescribed motion (inverse dynamics).

Given joint trajectories ``q_i(t)`` (sums of sines), the link-side torques come from
the rigid-body dynamics of a planar two-link arm in a horizontal plane, and the
motor torque command from the paper's motor-side model, eq (1)-(2) with an actuator
fault term as in eq (14):

    tau_s = H(q) qdd + C(q, qd) qd                                  (link side)
    tau_1 = M_1 qdd_1 + F_1(qd_1, tau_s1) + tau_s1 / gamma_1 + zeta_1(t)
    tau_2 = M_2 qdd_2 + I_m2 z_m2^T z_1 qdd_1 + F_2(qd_2, tau_s2) + tau_s2 / gamma_2 + zeta_2(t)

so the log satisfies the paper's model exactly (up to the optional sensor noise),
coupling ``delta_2`` included. Faults are additive (``zeta`` of eq (14)): a step of
given size or a ramp of given rate from an onset time. A fault that changes the motion
(free-swinging, saturation) needs the closed-loop plant of ``sim_bus`` proper; this
generator is for detector tests, calibration on known data and the bundled example.

The rotors' reaction on the links is neglected on the link side (``I_m`` is ~1e-5
of the links' inertia here).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mrr_contract.config import RobotConfig
from mrr_contract.friction import friction_torque
from mrr_contract.logs import SampleLog

from .trajectory import DEFAULT_TRAJECTORIES, SineTrajectory

__all__ = [
    "AdditiveFault",
    "PlanarLink",
    "PrescribedMotion",
    "synthesize_robot_log",
    "synthesize_two_link",
]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PlanarLink:
    """A light link of the horizontal-plane arm: mass [kg], length [m], centre of mass from the joint [m]."""

    mass: float
    length: float
    com: float

    @property
    def inertia(self) -> float:
        """Inertia about the centre of mass of a slender rod [kg m^2]."""
        return self.mass * self.length**2 / 12.0


DEFAULT_LINKS = (PlanarLink(0.6, 0.30, 0.15), PlanarLink(0.4, 0.25, 0.125))


@dataclass(frozen=True)
class AdditiveFault:
    """Actuator fault ``zeta(t)`` of eq (14) on one module.

    Attributes:
        module: module id.
        kind: ``"step"`` (``zeta = size``) or ``"ramp"`` (``zeta = size (t - onset)``).
        onset: ``T_f`` [s].
        size: [Nm] for a step, [Nm/s] for a ramp.
        end: time the fault stops [s], or ``None``.
    """

    module: int
    kind: Literal["step", "ramp"]
    onset: float
    size: float
    end: float | None = None

    def zeta(self, t: F64) -> F64:
        """``zeta(t)`` [Nm]."""
        on = (t >= self.onset) & ((t < self.end) if self.end is not None else True)
        base = np.full_like(t, self.size) if self.kind == "step" else self.size * (t - self.onset)
        return np.where(on, base, 0.0)


@dataclass(frozen=True)
class PrescribedMotion:
    """Parameters of :func:`synthesize_two_link` (all with defaults)."""

    duration: float = 32.0  # [s]
    rate: float = 1000.0  # [Hz]
    trajectories: tuple[SineTrajectory, SineTrajectory] = (DEFAULT_TRAJECTORIES[0], DEFAULT_TRAJECTORIES[1])
    links: tuple[PlanarLink, PlanarLink] = DEFAULT_LINKS
    faults: tuple[AdditiveFault, ...] = ()
    velocity_noise: float = 0.0  # std [rad/s]
    torque_noise: float = 0.0  # std [Nm]
    seed: int = 0


def synthesize_two_link(
    rotor_inertia: Sequence[float],
    gear_ratio: Sequence[float],
    theta: Sequence[Sequence[float]],
    g: Sequence[Sequence[float]],
    axes: Sequence[Sequence[float]] = ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0)),
    motion: PrescribedMotion | None = None,
) -> SampleLog:
    """A two-module sample log, rows interleaved (module 1, module 2 per instant).

    Args:
        rotor_inertia: ``I_m`` per module [kg m^2].
        gear_ratio: ``gamma`` per module.
        theta: true ``(B, Fc, Fs, Ftau)`` per module.
        g: true ``(g1, g2)`` per module.
        axes: joint axes; the arm is planar, so both must be parallel (``z_m2^T z_1 = +-1``).
        motion: trajectory, links, faults, noise.
    """
    mo = motion or PrescribedMotion()
    z1 = np.asarray(axes[0], dtype=float)
    z2 = np.asarray(axes[1], dtype=float)
    z1 /= np.linalg.norm(z1)
    z2 /= np.linalg.norm(z2)
    coupling = float(z2 @ z1)
    if not math.isclose(abs(coupling), 1.0, abs_tol=1e-9):
        raise ValueError("the prescribed-motion generator models a planar arm: the two joint axes must be parallel")
    n = round(mo.duration * mo.rate) + 1
    t = np.arange(n) / mo.rate
    (q1, qd1, qdd1), (q2, qd2, qdd2) = (tr.evaluate(t) for tr in mo.trajectories)

    # planar two-link rigid-body dynamics, horizontal plane (no gravity)
    L1, L2 = mo.links
    c2, s2 = np.cos(q2), np.sin(q2)
    H11 = (
        L1.inertia
        + L2.inertia
        + L1.mass * L1.com**2
        + L2.mass * (L1.length**2 + L2.com**2 + 2 * L1.length * L2.com * c2)
    )
    H12 = L2.inertia + L2.mass * (L2.com**2 + L1.length * L2.com * c2)
    H22 = L2.inertia + L2.mass * L2.com**2
    hc = L2.mass * L1.length * L2.com * s2
    tau_s1 = H11 * qdd1 + H12 * qdd2 - hc * (2.0 * qd1 * qd2 + qd2 * qd2)
    tau_s2 = H12 * qdd1 + H22 * qdd2 + hc * qd1 * qd1

    qd = (qd1, qd2)
    qdd = (qdd1, qdd2)
    tau_s = (tau_s1, tau_s2)
    tau = []
    for i in range(2):
        M = rotor_inertia[i] * gear_ratio[i]
        # eq (1)-(2): motor side, with the coupling delta_2 = I_m2 z_m2^T z_1 qdd_1 of eq (13)
        delta = rotor_inertia[1] * coupling * qdd1 if i == 1 else 0.0
        F = friction_torque(qd[i], tau_s[i], theta[i], g[i][0], g[i][1])
        tau_i = M * qdd[i] + F + delta + tau_s[i] / gear_ratio[i]
        for fault in mo.faults:
            if fault.module == i + 1:
                # eq (14): the actuator delivers tau - zeta, so the command carries + zeta
                tau_i = tau_i + fault.zeta(t)
        tau.append(tau_i)

    rng = np.random.default_rng(mo.seed)
    qd_meas = [qd[i] + mo.velocity_noise * rng.standard_normal(n) for i in range(2)]
    ts_meas = [tau_s[i] + mo.torque_noise * rng.standard_normal(n) for i in range(2)]

    def interleave(a: F64, b: F64) -> F64:
        return np.column_stack([a, b]).ravel()

    return SampleLog(
        path="<prescribed motion>",
        t=interleave(t, t),
        module=np.tile(np.array([1, 2], dtype=np.int64), n),
        q=interleave(q1, q2),
        qd=interleave(qd_meas[0], qd_meas[1]),
        tau_cmd=interleave(tau[0], tau[1]),
        tau_s=interleave(ts_meas[0], ts_meas[1]),
    )


def synthesize_robot_log(robot: RobotConfig, motion: PrescribedMotion | None = None) -> SampleLog:
    """:func:`synthesize_two_link` for a two-module robot file, its friction taken as the truth."""
    if len(robot.modules) != 2 or [m.id for m in robot.modules] != [1, 2]:
        raise ValueError(f"robot {robot.name!r}: the prescribed-motion generator needs exactly modules 1 and 2")
    ms = robot.modules
    return synthesize_two_link(
        rotor_inertia=[m.rotor_inertia for m in ms],
        gear_ratio=[m.gear_ratio for m in ms],
        theta=[m.friction.theta for m in ms],
        g=[(m.friction.g1, m.friction.g2) for m in ms],
        axes=[m.unit_axis for m in ms],
        motion=motion,
    )
