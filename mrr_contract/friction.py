"""The joint friction model of eq (4)-(6): what a module's friction parameters in a robot file mean.

The model's friction: the detector's, the controllers' (their feed-forward), the prescribed-motion
generator's (an in-model oracle) and the detector's tests'. The simulated plant's true friction is not
this function but its own (:mod:`sim_bus.truth`, which never imports it: a test and an import contract
hold that), so that the plant's truth can leave the model's class. Imports only numpy, so the detector
core may use it.

Units: ``qd`` joint velocity [rad/s], ``tau_s`` joint torque sensor (link side) [Nm], friction
torque on the rotor side [Nm]; ``theta = (B, Fc, Fs, Ftau)`` with ``B`` [Nm s/rad], ``Fc``,
``Fs`` [Nm], ``Ftau`` [s^2/rad^2] (Table I prints "Nm", see the paper notes); ``g1`` [1/Nm],
``g2`` [1/Nm^2].

:func:`friction` takes Python floats (the plant and the controllers, per sample); the others
take floats or numpy arrays, elementwise. A test holds the two forms equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypeVar, cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["friction", "friction_torque", "load_factor", "sat"]

FloatOrArray = TypeVar("FloatOrArray", float, NDArray[np.float64])

_exp = math.exp


def friction(qd: float, tau_s: float, theta: Sequence[float], g1: float, g2: float) -> float:
    """Nonlinear friction of eq (4) at one velocity and load [Nm, rotor side], on Python floats.

    Args:
        qd: joint velocity [rad/s].
        tau_s: joint torque sensor reading [Nm].
        theta: ``(B, Fc, Fs, Ftau)``.
        g1, g2: load dependence of eq (6).
    """
    B, Fc, Fs, Ftau = theta
    # eq (5): sat(qd)
    s = 1.0 if qd > 0.0 else (-1.0 if qd < 0.0 else 0.0)
    a = tau_s if tau_s >= 0.0 else -tau_s
    # eq (4), (6): F = B qd + (g(tau_s) Fc + Fs exp(-Ftau qd^2)) sat(qd), g = 1 + g1 |tau_s| + g2 tau_s^2
    return B * qd + ((1.0 + g1 * a + g2 * a * a) * Fc + Fs * _exp(-Ftau * qd * qd)) * s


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
    theta: NDArray[np.float64] | Sequence[float],
    g1: float | NDArray[np.float64],
    g2: float | NDArray[np.float64],
) -> FloatOrArray:
    """Nonlinear friction of eq (4) [Nm, rotor side], elementwise over arrays.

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
