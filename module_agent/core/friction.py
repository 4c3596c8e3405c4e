"""The detector's linearization of the friction model, eq (7)-(11).

The model itself, eq (4)-(6), is :mod:`mrr_contract.friction` (shared with the plant); this is
the regressor the detector adapts its estimate along. Functions accept Python floats or numpy
arrays, elementwise; units as in :mod:`mrr_contract.friction`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from mrr_contract.friction import load_factor

__all__ = ["EXP_FLOOR", "regressor"]

# exp(EXP_FLOOR) ~ 1e-261 stands for exp(-Ftau qd^2) when that is smaller: smaller values would turn
# subnormal in the filters, which costs ~100x per operation on x86 (and changes nothing at this scale)
EXP_FLOOR = -600.0

FloatOrArray = TypeVar("FloatOrArray", float, NDArray[np.float64])


def regressor(
    qd: FloatOrArray,
    tau_s: FloatOrArray,
    theta_nominal: NDArray[np.float64] | Sequence[float],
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
    Phi: FloatOrArray = Fs_n * Ftau_n * q2 * E
    return Y, Phi
