"""Joint friction model of the paper, eq (4)-(6), and its linearization, eq (7)-(11).

Functions here accept Python floats or numpy arrays (broadcasting elementwise). They
are the reference the detector's per-sample step and batch form are tested against,
and what the simulated plant uses for its true friction.

Units: ``qd`` joint velocity [rad/s], ``tau_s`` joint torque sensor (link side) [Nm],
friction torque on the rotor side [Nm]; ``B`` [Nm s/rad], ``Fc``, ``Fs`` [Nm],
``Ftau`` [s^2/rad^2] (Table I prints "Nm", see the paper notes), ``g1`` [1/Nm],
``g2`` [1/Nm^2].
"""

from __future__ import annotations

from typing import TypeVar, cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["friction_torque", "load_factor", "regressor", "sat"]

FloatOrArray = TypeVar("FloatOrArray", float, NDArray[np.float64])


def sat(qd: FloatOrArray) -> FloatOrArray:
    """Sign function of eq (5): 1 for qd > 0, 0 for qd = 0, -1 for qd < 0."""
    return cast(FloatOrArray, np.sign(qd))


def load_factor(tau_s: FloatOrArray, g1: float | NDArray[np.float64], g2: float | NDArray[np.float64]) -> FloatOrArray:
    """Payload-dependent Coulomb factor of eq (6): ``g = 1 + g1 |tau_s| + g2 tau_s^2`` [-]."""
    a = np.abs(tau_s)
    # eq (6)
    g: FloatOrArray = 1.0 + g1 * a + g2 * a * a
    return g


def friction_torque(
    qd: FloatOrArray,
    tau_s: FloatOrArray,
    theta: NDArray[np.float64] | tuple[float, float, float, float],
    g1: float | NDArray[np.float64],
    g2: float | NDArray[np.float64],
) -> FloatOrArray:
    """Nonlinear friction of eq (4) [Nm, rotor side].

    Args:
        qd: joint velocity [rad/s].
        tau_s: joint torque sensor reading [Nm].
        theta: ``(B, Fc, Fs, Ftau)``; arrays of shape (4, ...) broadcast against ``qd``.
        g1, g2: load-dependence coefficients of eq (6).
    """
    B, Fc, Fs, Ftau = theta
    s = np.sign(qd)
    # eq (4): F = B qd + (g(tau_s) Fc + Fs exp(-Ftau qd^2)) sat(qd)
    return B * qd + (load_factor(tau_s, g1, g2) * Fc + Fs * np.exp(-Ftau * qd * qd)) * s  # type: ignore[no-any-return]


def regressor(
    qd: FloatOrArray,
    tau_s: FloatOrArray,
    theta_nominal: NDArray[np.float64] | tuple[float, float, float, float],
    g1: float | NDArray[np.float64],
    g2: float | NDArray[np.float64],
) -> tuple[NDArray[np.float64], FloatOrArray]:
    """Regressor ``Y`` (1x4) of eq (11) and ``Phi`` of eq (9), linearized at ``theta_nominal``.

    With these, eq (10) reads ``F(qd, tau_s) ~= Y theta + Phi sat(qd)``, exact when
    ``theta == theta_nominal`` (the Stribeck term is expanded to first order in
    ``Ftau`` around the nominal value, eq (7)-(8) with ``qd^2`` for the misprinted
    ``qdd^2``).

    Returns:
        ``(Y, Phi)`` with ``Y`` stacked on the first axis (shape ``(4,) + shape(qd)``).
    """
    _, _, Fs_n, Ftau_n = theta_nominal
    s = np.sign(qd)
    q2 = qd * qd
    E = np.exp(-Ftau_n * q2)
    # eq (11): Psi = exp(-Ftau_hat qd^2) sat(qd)
    Psi = E * s
    # eq (11): Y = [qd, g(tau_s) sat(qd), Psi, -Fs_hat qd^2 Psi]
    Y = np.stack(np.broadcast_arrays(qd, load_factor(tau_s, g1, g2) * s, Psi, -Fs_n * q2 * Psi)).astype(np.float64)
    # eq (9): Phi = Fs_hat Ftau_hat qd^2 exp(-Ftau_hat qd^2)
    Phi = Fs_n * Ftau_n * q2 * E
    return Y, Phi
