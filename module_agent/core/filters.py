"""Exact discretization of the first-order filter of eq (18)-(19).

The convolution ``y = f * u`` with ``f(t) = alpha exp(-beta t)`` is the solution of
``dy/dt = -beta y + alpha u``, ``y(0) = 0``. Over an interval ``h = t_k - t_{k-1}``
with the input taken linear between the two samples (first-order hold), the exact
solution is

    y_k = a y_{k-1} + b_prev u_{k-1} + b_new u_k,      a = exp(-beta h),

with ``b_prev``, ``b_new`` below. It is exact for inputs that are linear between
samples, whatever ``h`` is, so samples need not be evenly spaced; for smooth inputs
the error per unit time is O(h^2).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["H_RTOL", "foh_coefficients", "foh_coefficients_array"]

# intervals equal to this relative tolerance share coefficients: timestamps written with 15 digits
# carry more noise than that, and the coefficients are smooth in h
H_RTOL = 1e-9

# Below this beta*h the closed forms lose digits to cancellation (~1e-13 relative at the
# switch); the 4-term series is exact there to its first neglected term, x^4/144 ~ 7e-15.
_SERIES_BELOW = 1e-3


def foh_coefficients(alpha: float, beta: float, h: float) -> tuple[float, float, float]:
    """First-order-hold coefficients ``(a, b_prev, b_new)`` of ``dy/dt = -beta y + alpha u``.

    Args:
        alpha: filter gain [1/s].
        beta: filter pole [1/s].
        h: sample interval [s], > 0.
    """
    x = beta * h
    a = math.exp(-x)
    if x < _SERIES_BELOW:
        # series of (1 - a - x a)/x^2 and of [(1 - a)/x - (1 - a - x a)/x^2]
        c_prev = 0.5 - x / 3.0 + x * x / 8.0 - x * x * x / 30.0
        c_new = 0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0
    else:
        one_minus_a = -math.expm1(-x)
        c_prev = (one_minus_a - x * a) / (x * x)
        c_new = one_minus_a / x - c_prev
    return a, alpha * h * c_prev, alpha * h * c_new


def foh_coefficients_array(
    alpha: NDArray[np.float64], beta: NDArray[np.float64], h: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Vectorized :func:`foh_coefficients`, elementwise over equally shaped arrays."""
    x = beta * h
    a = np.exp(-x)
    small = x < _SERIES_BELOW
    if small.any():
        # closed forms on the other entries; small ones get a harmless stand-in
        xs = np.where(small, 1.0, x)
        x2 = x * x
        c_prev = np.where(
            small, 0.5 - x / 3.0 + x2 / 8.0 - x2 * x / 30.0, (-np.expm1(-xs) - xs * np.exp(-xs)) / (xs * xs)
        )
        c_new = np.where(small, 0.5 - x / 6.0 + x2 / 24.0 - x2 * x / 120.0, -np.expm1(-xs) / xs - c_prev)
    else:
        c_prev = (-np.expm1(-x) - x * a) / (x * x)
        c_new = -np.expm1(-x) / x - c_prev
    ah = alpha * h
    return a, ah * c_prev, ah * c_new
