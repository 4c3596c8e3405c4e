"""Excitation trajectories for identifying a module's friction: Fourier series optimized per joint.

Swevers, Ganseman, Tukel, De Schutter, Van Brussel, "Optimal robot excitation and identification", IEEE
T-RA 13(5), 1997: each joint's motion is a finite Fourier series of one base frequency ``w_f``,

    q_i(t) = q_i0 + sum_l (a_il / (w_f l)) sin(w_f l t) - (b_il / (w_f l)) cos(w_f l t),

periodic (a record of whole periods averages noise out and has no leakage), its coefficients chosen to make
the regressor well conditioned. Here the regressor is the module's own model, eq (1)-(4) (what
:mod:`module_agent.core.identification` fits): ``[qdd, qd, sgn qd, exp(-Ftau qd^2) sgn qd,
-qd^2 exp(-Ftau qd^2) sgn qd]`` at the robot file's ``Ftau``, each column scaled to unit RMS, evaluated on
the desired motion over one period. Its condition number is minimized by Nelder-Mead from random starts.

Choices of this project's own, said where they apply:

- each joint has harmonics of its own (joint ``k`` of ``n``: ``l = k + 1, k + 1 + n, ...``): one module's
  motion then does not correlate with another's over a period, and their coupling (eq (13): the module's
  modelling error) does not bias its estimate;
- the series starts at rest (``qd(0) = qdd(0) = 0``: ``sum a_l = 0``, ``sum l b_l = 0``), so a controller
  can take it from standstill;
- the limits hold by scaling: a shape is scaled to touch the tightest of the joint range, velocity and
  acceleration bounds (and a rotor-side torque estimate, inertia and friction, against ``torque_limit``).

Only numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["ExcitationLimits", "FourierSeries", "condition_of", "design_joint", "harmonics_of", "nelder_mead"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class FourierSeries:
    """One joint's excitation: ``q(t) = offset + sum_l A_l sin(w_l t + phi_l)`` with ``w_l = l w_f``.

    Attributes:
        base: ``w_f`` [rad/s]; harmonics: the ``l``; a, b: Swevers' coefficients [rad/s]; offset [rad].
    """

    base: float
    harmonics: tuple[int, ...]
    a: tuple[float, ...]
    b: tuple[float, ...]
    offset: float

    def evaluate(self, t: F64) -> tuple[F64, F64, F64]:
        """``(q, qd, qdd)`` at times ``t`` [s]."""
        q = np.full_like(t, self.offset, dtype=np.float64)
        qd = np.zeros_like(q)
        qdd = np.zeros_like(q)
        for harmonic, a, b in zip(self.harmonics, self.a, self.b, strict=True):
            w = self.base * harmonic
            s, c = np.sin(w * t), np.cos(w * t)
            # q = a / w sin - b / w cos, qd = a cos + b sin, qdd = -a w sin + b w cos
            q += (a * s - b * c) / w
            qd += a * c + b * s
            qdd += w * (b * c - a * s)
        return q, qd, qdd

    def sines(self) -> tuple[list[float], list[float], list[float]]:
        """The same as ``(amplitudes [rad], frequencies [rad/s], phases [rad])`` of a sum of sines:
        ``a / w sin(w t) - b / w cos(w t) = A sin(w t + phi)``, ``A = sqrt(a^2 + b^2) / w``, ``phi = atan2(-b, a)``."""
        amps, freqs, phases = [], [], []
        for harmonic, a, b in zip(self.harmonics, self.a, self.b, strict=True):
            w = self.base * harmonic
            amps.append(math.hypot(a, b) / w)
            freqs.append(w)
            phases.append(math.atan2(-b, a))
        return amps, freqs, phases


@dataclass(frozen=True)
class ExcitationLimits:
    """What one joint's excitation must stay within.

    Attributes:
        lower, upper: the joint's travel [rad]; max_velocity [rad/s], max_acceleration [rad/s^2]; torque_limit
        [Nm, rotor side] (None: none) with the module's ``M`` [kg m^2] and friction ``B``, ``Fc``, ``Fs`` for its
        estimate (the load, which the module's model does not know, is left out).
    """

    lower: float
    upper: float
    max_velocity: float
    max_acceleration: float
    torque_limit: float | None = None
    M: float = 0.0
    B: float = 0.0
    Fc: float = 0.0
    Fs: float = 0.0


def harmonics_of(joint: int, joints: int, count: int) -> tuple[int, ...]:
    """Joint ``joint`` (0-based) of ``joints``: harmonics ``joint + 1 + k joints`` for ``k < count``."""
    return tuple(joint + 1 + k * joints for k in range(count))


def _start_at_rest(x: F64, harmonics: tuple[int, ...]) -> F64:
    """Project ``(a, b)`` onto ``sum a = 0``, ``sum l b = 0`` (the series starts with ``qd = qdd = 0``)."""
    H = len(harmonics)
    a, b = x[:H].copy(), x[H:].copy()
    a -= a.mean()
    ls = np.asarray(harmonics, dtype=np.float64)
    b -= ls * (ls @ b) / (ls @ ls)
    return np.concatenate([a, b])


def _scaled(x: F64, base: float, harmonics: tuple[int, ...], lim: ExcitationLimits, t: F64) -> FourierSeries | None:
    H = len(harmonics)
    x = _start_at_rest(x, harmonics)
    shape = FourierSeries(base, harmonics, tuple(x[:H]), tuple(x[H:]), 0.0)
    q, qd, qdd = shape.evaluate(t)
    half = 0.5 * (lim.upper - lim.lower)
    span = 0.5 * (q.max() - q.min())
    peak = max(span / half, np.abs(qd).max() / lim.max_velocity, np.abs(qdd).max() / lim.max_acceleration)
    if not peak > 0.0 or not math.isfinite(peak):
        return None
    k = 1.0 / peak
    if lim.torque_limit is not None:
        # inertia and friction on the rotor side, the load left out, within 80 % of the limit:
        # k max|M qdd + B qd| + Fc + Fs <= 0.8 limit
        room = 0.8 * lim.torque_limit - (lim.Fc + lim.Fs)
        moving = np.abs(lim.M * qdd + lim.B * qd).max()
        if room <= 0.0:
            return None
        if moving > 0.0:
            k = min(k, room / moving)
    centre = 0.5 * (lim.upper + lim.lower) - k * 0.5 * (q.max() + q.min())
    return FourierSeries(base, harmonics, tuple(k * x[:H]), tuple(k * x[H:]), float(centre))


def condition_of(series: FourierSeries, t: F64, Ftau: float) -> float:
    """The condition number of the module's scaled regressor along ``series`` (see the module's docstring)."""
    _, qd, qdd = series.evaluate(t)
    sg = np.sign(qd)
    E = np.exp(-Ftau * qd * qd)
    A = np.column_stack([qdd, qd, sg, E * sg, -qd * qd * E * sg])
    scale = np.sqrt(np.mean(A * A, axis=0))
    if np.any(scale == 0.0):
        return math.inf
    sv = np.linalg.svd(A / scale, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf


def nelder_mead(f: Callable[[F64], float], x0: F64, step: float, iterations: int) -> tuple[F64, float]:
    """Nelder and Mead's simplex search (standard coefficients 1, 2, 0.5, 0.5): a minimum of ``f`` near ``x0``."""
    n = x0.size
    simplex = [x0] + [x0 + step * np.eye(n)[k] for k in range(n)]
    values = [f(x) for x in simplex]
    for _ in range(iterations):
        order = np.argsort(values)
        simplex = [simplex[k] for k in order]
        values = [values[k] for k in order]
        centroid = np.mean(simplex[:-1], axis=0)
        worst = simplex[-1]
        xr = centroid + (centroid - worst)
        fr = f(xr)
        if fr < values[0]:
            xe = centroid + 2.0 * (centroid - worst)
            fe = f(xe)
            simplex[-1], values[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = xr, fr
        else:
            xc = centroid + 0.5 * (worst - centroid)
            fc = f(xc)
            if fc < values[-1]:
                simplex[-1], values[-1] = xc, fc
            else:
                best = simplex[0]
                simplex = [best] + [best + 0.5 * (x - best) for x in simplex[1:]]
                values = [values[0]] + [f(x) for x in simplex[1:]]
    k = int(np.argmin(values))
    return simplex[k], values[k]


def design_joint(
    lim: ExcitationLimits,
    Ftau: float,
    base: float,
    harmonics: tuple[int, ...],
    rng: np.random.Generator,
    starts: int = 12,
    iterations: int = 300,
    points: int = 2000,
) -> tuple[FourierSeries, float]:
    """The series of ``harmonics`` of ``base`` [rad/s] with the smallest regressor condition within ``lim``.

    Returns the series and its condition number.

    Raises:
        ValueError: no start gave a series within the limits.
    """
    period = 2.0 * math.pi / base
    t = np.linspace(0.0, period, points, endpoint=False)
    H = len(harmonics)

    def cost(x: F64) -> float:
        s = _scaled(x, base, harmonics, lim, t)
        return math.inf if s is None else condition_of(s, t, Ftau)

    best_x, best = None, math.inf
    for _ in range(starts):
        x0 = rng.standard_normal(2 * H)
        x, value = nelder_mead(cost, x0, 0.5, iterations)
        if value < best:
            best_x, best = x, value
    if best_x is None or not math.isfinite(best):
        raise ValueError("no excitation within the limits was found (are they all > 0?)")
    # the limits checked on a grid 20 times finer than the search's: a peak between its points is not missed
    fine = np.linspace(0.0, period, 20 * points, endpoint=False)
    series = _scaled(best_x, base, harmonics, lim, fine)
    assert series is not None
    return series, condition_of(series, fine, Ftau)
