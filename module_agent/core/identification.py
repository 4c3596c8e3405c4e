"""Identification of one module's friction (and inertia) from its own signals, on the detector's filtered model.

The paper's motor-side model, eq (1)-(6), filtered by eq (19)'s ``f(t) = alpha exp(-beta t)`` as eq (22)-(23),
(32) do, reads without acceleration::

    tau_f - f * (tau_s / gamma) = M (alpha qd - beta f * qd + d(t)) + B f * qd + Fc f * (g(tau_s) sgn qd)
                                   + Fs f * (exp(-Ftau qd^2) sgn qd) + e,        d(t) = -alpha qd(0) exp(-beta t)

linear in ``(M, B, Fc, Fs)`` for a given ``Ftau``. :func:`identify` finds ``Ftau`` on a grid (the linear
parameters by least squares at each point), then refines all of them by Gauss-Newton, with:

- **instrumental variables** (Janot, Vandanjon, Gautier, IEEE TCST 2014, "IDIM-IV"): the regressor holds the
  noisy velocity (inside ``sgn`` and ``exp``), which biases least squares; the instruments are the same columns
  built on the velocity the model itself gives for the recorded command and load (:func:`simulate_velocity`),
  which shares the measured regressor's motion but not its noise. Iterated with the estimate.
- **SIMEX for the load terms** (Cook and Stefanski, JASA 1994): eq (6)'s ``|tau_s|`` and ``tau_s^2`` hold the
  torque sensor's noise, which raises them on average along ``sgn qd`` (Fc's own column), an error in the
  variables the instruments do not remove; noise added at several levels and the estimates extrapolated back
  to none (:func:`_simex_load`).
- **the held command's curvature**: within a sample the drive holds the command and the velocity curves, which
  the filtered model's straight line between samples misses; the fit's ``M`` is ``B^2 h^2 / (12 M)`` high,
  reported corrected (:func:`held_input_inertia`).
- **a covariance for coloured residuals**: the filtered residual is correlated over ``1/beta`` and longer, so
  ``s^2 (Z'J)^-1`` would claim far too much. The sandwich ``(Z'J)^-1 S (J'Z)^-1`` with ``S`` Newey-West's
  estimate of ``Var(Z'e)`` (Bartlett kernel, Andrews' AR(1) plug-in bandwidth, 1991) is used instead.
- **an excitation check**: a parameter whose standard error would exceed a share of its value, or whose column
  the others explain (variance inflation), is refused with the reason, held at its nominal value, and the rest
  is fitted again; so are Coulomb and Stribeck terms when the velocity never reverses, and the Stribeck pair
  when the motion never visits the velocities where it acts.

:func:`validate` evaluates an identification on signals it did not see: the residual's size, how far it is
from the filtered white noise the model predicts (its integrated autocorrelation time against that of
filtered white noise) and a structural term for eq (30)'s bound. Only numpy; units as the detector's:
torques on the rotor side [Nm], velocities at the joint [rad/s].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .filters import foh_coefficients_array

__all__ = [
    "Identification",
    "IdentificationKernels",
    "IdentificationSettings",
    "ModuleSignals",
    "Nominal",
    "PARAMETERS",
    "ParameterEstimate",
    "Validation",
    "filter_foh",
    "foh_recurrence",
    "hac_covariance",
    "held_input_inertia",
    "identify",
    "integrated_autocorrelation",
    "kernels_in_use",
    "model_velocity",
    "simulate_velocity",
    "validate",
    "velocity_noise",
]

F64 = NDArray[np.float64]
# the parameters, in the order of the Jacobian's columns: M = I_m gamma [kg m^2], B [Nm s/rad], Fc, Fs [Nm],
# Ftau [s^2/rad^2], and the load dependence of eq (6) as G1 = Fc g1 [-], G2 = Fc g2 [1/Nm] (linear, as Fc is)
PARAMETERS = ("M", "B", "Fc", "Fs", "Ftau", "G1", "G2")
# those the model is linear in (all but Ftau)
LINEAR = ("M", "B", "Fc", "Fs", "G1", "G2")
_Z95 = 1.959963984540054


@dataclass(frozen=True)
class ModuleSignals:
    """One stretch of one module's samples, in time order (a log of it, or one of its runs).

    Attributes:
        t: sample times [s], increasing (any spacing: the filters are exact for it).
        qd: joint velocity [rad/s]; tau_s: joint torque sensor [Nm, link side]; tau_cmd: command [Nm, rotor side].
        source: where they come from (for messages).
    """

    t: F64
    qd: F64
    tau_s: F64
    tau_cmd: F64
    source: str = ""


@dataclass(frozen=True)
class Nominal:
    """What the robot file says of the module: the starting point, and the value of any parameter refused.

    Attributes:
        M: ``I_m gamma`` [kg m^2]; gear_ratio: ``gamma``; B, Fc, Fs, Ftau, g1, g2: eq (4)-(6)'s.
    """

    M: float
    gear_ratio: float
    B: float
    Fc: float
    Fs: float
    Ftau: float
    g1: float
    g2: float

    @property
    def G1(self) -> float:
        """``Fc g1`` [-]: eq (6)'s first-order load term, linear in the filtered model."""
        return self.Fc * self.g1

    @property
    def G2(self) -> float:
        """``Fc g2`` [1/Nm]."""
        return self.Fc * self.g2

    def value(self, name: str) -> float:
        return float(getattr(self, name))


@dataclass(frozen=True)
class IdentificationSettings:
    """How :func:`identify` works.

    Attributes:
        alpha, beta: the filter of eq (19) [1/s] (the detector's, so that residuals are in its units).
        inertia: identify ``M`` too (else it is held at the robot file's).
        load: identify eq (6)'s load dependence too, as ``G1 = Fc g1``, ``G2 = Fc g2`` (else ``g1``, ``g2`` are
            the robot file's).
        ftau_range: the grid's bounds for ``Ftau`` [s^2/rad^2] (log-spaced, ``ftau_points`` of them).
        instruments: IDIM-IV's instrumental variables (else least squares with the measured velocity).
        iterations: Gauss-Newton (and instrument) iterations after the grid.
        max_relative_error: a parameter whose standard error exceeds this share of its value is refused.
        max_inflation: a parameter whose column the others explain this well (variance inflation) is refused.
        stribeck_share: the share of samples below ``3 vs`` (``vs = 1 / sqrt(Ftau)``, the robot file's) the
            Stribeck pair needs, else both are refused.
        skip: the filters' start-up skipped [s] (the residual of the first samples holds the initial condition).
        slow_velocity: rows whose filter window (``settle / beta`` [s]) holds a sample slower than this [rad/s]
            are left out of the fit (None: 5 times the velocity's noise, read off the log; 0: none, and no
            reversal either), as are rows within ``3 / beta`` after a reversal: near standstill eq (4)'s ``sgn``
            is the noise's, and a drive that sticks holds what eq (4) cannot say (:func:`_away_from_standstill`).
            ``settle = 8``: such a sample's weight in the filter has fallen to ``e^-8``.
        lag_span: Newey-West's fewest lags, in filter time constants (``lag_span / beta`` [s]).
        held_command: filter the command as held over each interval (what a drive does with it), not as linear
            between samples as the detector does (that half-sample shift reads as inertia: +3 % on M).
        simex_levels, simex_replicates, simex_seed: SIMEX's added noise (multiples of the torque sensor's
            variance), draws (each used at every level, with both signs; 0: no correction) and their seed, for
            the load terms' error in the variables (:func:`_simex_load`).
        simex_ftau: SIMEX re-solves ``Ftau`` too, through its linearized column (else it is held at the fit's:
            the Stribeck pair then keeps the noise's share: module 2's ``Ftau`` mean z -1.10 over the
            benchmark's 100 plants, -0.07 re-solved).
    """

    alpha: float = 1.0
    beta: float = 10.0
    inertia: bool = True
    load: bool = True
    ftau_range: tuple[float, float] = (1.0, 1e4)
    ftau_points: int = 41
    instruments: bool = True
    iterations: int = 6
    max_relative_error: float = 0.25
    max_inflation: float = 1e3
    stribeck_share: float = 0.01
    skip: float = 0.5
    held_command: bool = True
    slow_velocity: float | None = None
    settle: float = 8.0
    lag_span: float = 10.0
    simex_levels: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
    simex_replicates: int = 4
    simex_seed: int = 0
    simex_ftau: bool = True


@dataclass(frozen=True)
class ParameterEstimate:
    """One parameter's estimate: its value, standard error and 95 % interval, or why it was refused.

    Attributes:
        value: the estimate (the nominal value when refused); std_error: its standard error (0 when refused).
        nominal: the robot file's value; refused: the reason, or None.
    """

    name: str
    value: float
    std_error: float
    nominal: float
    refused: str | None = None

    @property
    def interval(self) -> tuple[float, float]:
        """The 95 % interval (normal, on the sandwich covariance)."""
        return (self.value - _Z95 * self.std_error, self.value + _Z95 * self.std_error)


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found for one module.

    Attributes:
        estimates: per parameter (every one of :data:`PARAMETERS`).
        covariance: of the free parameters, in :data:`PARAMETERS` order of ``free``.
        free: the parameters estimated (the others held).
        residual_rms: the fit's filtered residual [Nm]; residual_p999: its 99.9th percentile of ``|e|`` on every
            row (near standstill too: what a detector sees); samples, effective_samples: rows used and their worth
            once their correlation is counted (``samples / IAT``).
        iat_ratio: the residual's integrated autocorrelation time over that of filtered white noise (1: white).
        bandwidth: Newey-West's lags; condition: of the scaled Jacobian; method: what was done.
    """

    estimates: dict[str, ParameterEstimate]
    covariance: F64
    free: tuple[str, ...]
    residual_rms: float
    residual_p999: float
    samples: int
    effective_samples: float
    iat_ratio: float
    bandwidth: int
    condition: float
    method: str
    settings: IdentificationSettings = field(default_factory=IdentificationSettings)

    def theta(self) -> dict[str, float]:
        return {k: v.value for k, v in self.estimates.items()}

    def load_factors(self) -> dict[str, tuple[float, float]]:
        """``g1``, ``g2`` of eq (6) with their standard errors (delta method on ``G = Fc g``; 0 where G was held)."""
        est = self.estimates
        fc = est["Fc"].value
        out = {}
        for name, big in (("g1", "G1"), ("g2", "G2")):
            g = est[big].value / fc if fc > 0.0 else 0.0
            se = 0.0
            if big in self.free and fc > 0.0:
                i = self.free.index(big)
                var = self.covariance[i, i] / fc**2
                if "Fc" in self.free:
                    j = self.free.index("Fc")
                    # Var(G / Fc) ~ Var(G) / Fc^2 + G^2 Var(Fc) / Fc^4 - 2 G Cov(G, Fc) / Fc^3
                    var += est[big].value ** 2 * self.covariance[j, j] / fc**4
                    var -= 2.0 * est[big].value * self.covariance[i, j] / fc**3
                se = math.sqrt(max(var, 0.0))
            out[name] = (g, se)
        return out


@dataclass(frozen=True)
class Validation:
    """An identification on signals it did not see.

    Attributes:
        samples: rows; rms, p99, p999, max_abs: the filtered prediction error [Nm] (the detector's units);
        fit_rms: the identification's own residual [Nm], for comparison; iat_ratio: as
        :attr:`Identification.iat_ratio`, here; structural: eq (30)'s structural term [Nm]: ``p999``.
    """

    samples: int
    rms: float
    p99: float
    p999: float
    max_abs: float
    fit_rms: float
    iat_ratio: float

    @property
    def structural(self) -> float:
        return self.p999


# ---------------------------------------------------------------- filtering
def filter_foh(t: F64, U: F64, alpha: float, beta: float, hold: bool = False) -> F64:
    """``f * u`` for each column of ``U`` ``(N, p)`` (or one ``(N,)`` signal), exactly as the detector filters.

    The first-order hold of :mod:`module_agent.core.filters`, ``y_k = a_k y_{k-1} + bp_k u_{k-1} + bn_k u_k``,
    ``y_0 = 0``; in blocks: ``prod a = exp(-beta (t_k - t_b))``, so within a block
    ``y_k = exp(-beta (t_k - t_b)) (y_b + sum_j c_j exp(beta (t_j - t_b)))``, a cumulative sum (blocks short
    enough that ``exp(beta (t_j - t_b))`` stays below ``e^3``).
    """
    one = U.ndim == 1
    X = U[:, None] if one else U
    N = X.shape[0]
    if N < 2:
        Y = np.zeros_like(X, dtype=np.float64)
        return Y[:, 0] if one else Y
    h = np.diff(t)
    if hold:
        # the input held from t_{k-1} to t_k (a command): c_k = alpha (1 - a_k) / beta u_{k-1}
        C = (alpha * -np.expm1(-beta * h) / beta)[:, None] * X[:-1]
    else:
        _, bp, bn = foh_coefficients_array(np.full(N - 1, alpha), np.full(N - 1, beta), h)
        # c_k = bp_k u_{k-1} + bn_k u_k, k = 1..N-1
        C = bp[:, None] * X[:-1] + bn[:, None] * X[1:]
    Y = _KERNELS.recurrence(t, np.ascontiguousarray(C, dtype=np.float64), beta)
    return Y[:, 0] if one else Y


def foh_recurrence(t: F64, C: F64, beta: float) -> F64:
    """``Y_0 = 0``, ``Y_k = exp(-beta (t_k - t_{k-1})) Y_{k-1} + C_{k-1}`` for ``C`` ``(N - 1, p)``: ``Y`` ``(N, p)``.

    In blocks, as :func:`filter_foh`'s docstring says: a cumulative sum within each (numpy has no recursion).
    """
    N, p = t.size, C.shape[1]
    Y = np.zeros((N, p))
    span = 3.0 / beta
    k0 = 1
    y_prev = np.zeros(p)
    while k0 < N:
        t_b = t[k0 - 1]
        k1 = int(np.searchsorted(t, t_b + span, side="right"))
        k1 = min(max(k1, k0 + 1), N)
        grow = np.exp(beta * (t[k0:k1] - t_b))[:, None]
        Y[k0:k1] = (y_prev + np.cumsum(C[k0 - 1 : k1 - 1] * grow, axis=0)) / grow
        y_prev = Y[k1 - 1]
        k0 = k1
    return Y


def model_velocity(h: F64, drive: F64, coulomb: F64, v0: float, M: float, B: float, Fs: float, Ftau: float) -> F64:
    """:func:`simulate_velocity`'s loop: from ``v0`` [rad/s], each interval ``h`` [s] with its drive ``tau_cmd -
    tau_s / gamma`` [Nm] and Coulomb level ``Fc + G1 |tau_s| + G2 tau_s^2`` [Nm]; ``(N,)`` velocities."""
    out = [v0]
    v = v0
    exp = math.exp
    for hk, dr, fc in zip(h.tolist(), drive.tolist(), coulomb.tolist(), strict=False):
        static = fc + Fs * exp(-Ftau * v * v)
        if v == 0.0:
            if abs(dr) <= fc + Fs:
                out.append(0.0)
                continue
            s = 1.0 if dr > 0.0 else -1.0
        else:
            s = 1.0 if v > 0.0 else -1.0
        # M dv/dt = drive - static sgn v - B v, implicit in the viscous term
        nv = (M * v + hk * (dr - static * s)) / (M + hk * B)
        if v != 0.0 and nv * s < 0.0:
            nv = 0.0  # it stops within the interval
        v = nv
        out.append(v)
    return np.asarray(out)


@dataclass(frozen=True)
class IdentificationKernels:
    """The two loops identification spends its time in: :func:`foh_recurrence` and :func:`model_velocity`, or
    forms of them with the same arguments and results (``module_agent.compiled``'s, numba's, to rounding)."""

    recurrence: Callable[[F64, F64, float], F64] = foh_recurrence
    velocity: Callable[[F64, F64, F64, float, float, float, float, float], F64] = model_velocity


_KERNELS = IdentificationKernels()


@contextmanager
def kernels_in_use(kernels: IdentificationKernels | None) -> Iterator[None]:
    """Within the block, identification's loops are ``kernels``' (``None``: the numpy forms here)."""
    global _KERNELS  # noqa: PLW0603 - scoped: the forms in use for one identification, set back after it
    held = _KERNELS
    _KERNELS = kernels or IdentificationKernels()
    try:
        yield
    finally:
        _KERNELS = held


def _sign(x: F64) -> F64:
    return np.sign(x)


@dataclass(frozen=True)
class _Columns:
    """The filtered model's columns on one stretch (rows after the skip)."""

    known: F64  # tau_f - f * (tau_s / gamma)
    J: F64  # (N, 7): d/d(M, B, Fc, Fs, Ftau, G1, G2) of the prediction


def _columns(sig: ModuleSignals, v: F64, theta: dict[str, float], nom: Nominal, s: IdentificationSettings) -> _Columns:
    """The model's columns built on velocity ``v`` (the measured one, or the model's own for instruments)."""
    t, tau_s = sig.t, sig.tau_s
    a_s = np.abs(tau_s)
    sg = _sign(v)
    E = np.exp(-max(theta["Ftau"], 0.0) * v * v)
    raw = np.column_stack(
        [
            v,  # f * qd: B's column, and the inertial part's filter state
            sg,  # eq (6): Fc g(tau_s) sat(qd) = (Fc + G1 |tau_s| + G2 tau_s^2) sat(qd)
            E * sg,  # Psi
            -theta["Fs"] * v * v * E * sg,  # d/dFtau of Fs exp(-Ftau qd^2) sat(qd)
            a_s * sg,
            a_s * a_s * sg,
            tau_s / nom.gear_ratio,
        ]
    )
    Fi = filter_foh(t, raw, s.alpha, s.beta)
    # the command is held over each interval by the drive: filtered as held, not as linear between samples
    tau_f = filter_foh(t, sig.tau_cmd, s.alpha, s.beta, hold=s.held_command)
    # eq (22): f' * qd + f(0) qd - f(t) qd(0) = alpha qd - beta f * qd - alpha qd(0) exp(-beta t)
    inertial = s.alpha * v - s.beta * Fi[:, 0] - s.alpha * v[0] * np.exp(-s.beta * (t - t[0]))
    keep = _rows_kept(sig, s)
    J = np.column_stack([inertial, Fi[:, 0], Fi[:, 1], Fi[:, 2], Fi[:, 3], Fi[:, 4], Fi[:, 5]])[keep]
    known = (tau_f - Fi[:, 6])[keep]
    return _Columns(known=known, J=J)


def _rows_kept(sig: ModuleSignals, s: IdentificationSettings) -> NDArray[np.bool_]:
    """The rows a fit uses: after the filters' start-up, away from standstill."""
    out: NDArray[np.bool_] = (sig.t - sig.t[0] >= s.skip) & _away_from_standstill(sig.t, sig.qd, s)
    return out


def noise_level(x: F64) -> float:
    """A sensor's white noise [its unit], from the second differences of its samples (a smooth motion's are far
    smaller): ``std(x_{k+1} - 2 x_k + x_{k-1}) / sqrt(6)``, robustly (median absolute deviation)."""
    if x.size < 5:
        return 0.0
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def velocity_noise(qd: F64) -> float:
    """The velocity's noise [rad/s] (:func:`noise_level`)."""
    return noise_level(qd)


def _away_from_standstill(t: F64, qd: F64, s: IdentificationSettings) -> NDArray[np.bool_]:
    """Rows whose filter window (``settle / beta``) holds no sample slower than the slow velocity, and none of
    the last ``3 / beta`` a reversal between two samples: near standstill eq (4)'s ``sgn`` is the noise's, and
    a drive that sticks holds what eq (4) cannot say; a fast reversal leaves no slow sample (the likelier the
    lower the noise) and still reads as inertia (seen: M's z scattered 2.7 times its standard error on 8 plants
    of the bench, 0.9 times with the reversals left out)."""
    if s.slow_velocity == 0.0:
        return np.ones(t.size, dtype=bool)
    # five standard deviations: the noise flips sgn(qd) there once in a million samples
    v_low = s.slow_velocity if s.slow_velocity is not None else 5.0 * velocity_noise(qd)
    slow = np.abs(qd) <= v_low
    crossed = np.zeros(t.size, dtype=bool)
    crossed[1:] = np.signbit(qd[1:]) != np.signbit(qd[:-1])
    out: NDArray[np.bool_] = (_since(t, slow) > s.settle / s.beta) & (_since(t, crossed) > 3.0 / s.beta)
    return out


def _since(t: F64, marked: NDArray[np.bool_]) -> F64:
    """Each sample's time since the last marked one at or before it [s] (inf before the first)."""
    idx = np.where(marked, np.arange(t.size), -1)
    last = np.maximum.accumulate(idx)
    out: F64 = np.where(last >= 0, t - t[np.maximum(last, 0)], np.inf)
    return out


_LINEAR_COLUMNS = [PARAMETERS.index(k) for k in LINEAR]
# the fewest rows a fit takes (0.1 s at 1 kHz, many times the seven parameters; fewer rows tell little, and
# none leave the covariance nothing to sum)
MIN_ROWS = 100


def _free_columns(J: F64, free: Sequence[str], nom: Nominal) -> F64:
    """The Jacobian's columns of the free parameters. A load term held (``G1`` or ``G2`` not free) keeps the robot
    file's ``g``: it follows ``Fc`` (``G = Fc g``, :func:`_hold_load`), so ``Fc``'s column carries ``g`` times its."""
    out = J[:, [PARAMETERS.index(k) for k in free]].copy()
    if "Fc" in free:
        j = list(free).index("Fc")
        for name, g in (("G1", nom.g1), ("G2", nom.g2)):
            if name not in free and g:
                out[:, j] += g * J[:, PARAMETERS.index(name)]
    return out


def _hold_load(theta: dict[str, float], free: Sequence[str], nom: Nominal) -> None:
    """A held load term keeps the robot file's ``g``: ``G = Fc g`` at the current ``Fc``."""
    for name, g in (("G1", nom.g1), ("G2", nom.g2)):
        if name not in free:
            theta[name] = theta["Fc"] * g


def _predict(c: _Columns, theta: dict[str, float]) -> F64:
    # eq (32): M (alpha qd - beta f*qd + d) + B f*qd + f*((Fc + G1 |tau_s| + G2 tau_s^2) sat) + Fs f*Psi
    out: F64 = c.J[:, _LINEAR_COLUMNS] @ np.array([theta[k] for k in LINEAR])
    return out


# ---------------------------------------------------------------- the model's own velocity, for instruments
def simulate_velocity(sig: ModuleSignals, theta: dict[str, float], nom: Nominal) -> F64:
    """The velocity the module's model gives for the recorded command and load: ``M dv/dt = tau_cmd - tau_s /
    gamma - F(v, tau_s)``, from the measured first velocity, by an implicit-viscous step with stiction (a
    velocity that would cross zero stops there, and stays while the drive is below the static level).

    What IDIM-IV builds its instruments from: the measured motion, without the velocity sensor's noise.
    """
    t, tau_s, cmd = sig.t, sig.tau_s, sig.tau_cmd
    M, B, Fc, Fs, Ftau, G1, G2 = (max(theta[k], 0.0) for k in PARAMETERS)
    M = max(M, 1e-12)
    a_s = np.abs(tau_s)
    coulomb = np.ascontiguousarray(Fc + G1 * a_s + G2 * a_s * a_s, dtype=np.float64)
    drive = np.ascontiguousarray(cmd - tau_s / nom.gear_ratio, dtype=np.float64)
    return _KERNELS.velocity(np.diff(t), drive, coulomb, float(sig.qd[0]), M, B, Fs, Ftau)


# ---------------------------------------------------------------- statistics
def integrated_autocorrelation(x: F64, max_lag: int | None = None) -> float:
    """``1 + 2 sum_k rho_k`` over lags until the autocorrelation first falls below 0 (in samples)."""
    x = x - x.mean()
    n = x.size
    if n < 4 or not np.any(x):
        return 1.0
    m = max_lag or n // 2
    spec = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[: m + 1]
    rho = acf / acf[0]
    neg = np.flatnonzero(rho <= 0.0)
    end = int(neg[0]) if neg.size else m + 1
    return float(1.0 + 2.0 * rho[1:end].sum())


def _white_iat(beta: float, h: float) -> float:
    """The integrated autocorrelation time of white noise filtered by ``f`` (an AR(1) of pole ``exp(-beta h)``)."""
    a = math.exp(-beta * h)
    return (1.0 + a) / (1.0 - a)


def hac_covariance(u_segments: Sequence[F64], min_lags: int = 0) -> tuple[F64, int]:
    """Newey-West's estimate of ``Var(sum_t u_t)`` for rows ``u_t`` ``(N, p)`` of independent stretches, summed.

    Bartlett kernel; bandwidth by Andrews' (1991) AR(1) plug-in, one for all columns and stretches
    (``1.1447 (alpha(1) N)^(1/3)``), and at least ``min_lags``: an AR(1) fit sees the white part of a residual
    (the inertial term's velocity noise) and misses a slower correlation beside it. Returns the ``(p, p)``
    estimate and the bandwidth (lags).
    """
    num = den = 0.0
    n_total = 0
    for u in u_segments:
        n_total += u.shape[0]
        for c in range(u.shape[1]):
            x = u[:, c]
            x0, x1 = x[:-1], x[1:]
            denom = float(x0 @ x0)
            if denom <= 0.0:
                continue
            rho = min(float(x0 @ x1) / denom, 0.999)
            s2 = float(np.mean((x1 - rho * x0) ** 2))
            num += 4.0 * rho * rho * s2 * s2 / ((1.0 - rho) ** 6 * (1.0 + rho) ** 2)
            den += s2 * s2 / (1.0 - rho) ** 4
    alpha1 = num / den if den > 0.0 else 0.0
    L = int(min(max(math.ceil(1.1447 * (alpha1 * n_total) ** (1.0 / 3.0)), min_lags), max(1, n_total // 4)))
    p = u_segments[0].shape[1]
    G0 = np.zeros((p, p))
    T = np.zeros((p, p))
    w = 1.0 - np.arange(L + 1) / (L + 1.0)
    for u in u_segments:
        n = u.shape[0]
        lags = min(L, n - 1)
        spec = np.fft.rfft(u, 2 * n, axis=0)
        for i in range(p):
            # Gamma_l[i, j] = sum_t u_t,i u_{t-l},j for l = 0..lags, every j at once (zero-padded: no wrap)
            cc = np.fft.irfft(spec[:, i : i + 1] * np.conj(spec), 2 * n, axis=0)[: lags + 1]
            G0[i] += cc[0]
            T[i] += (w[1 : lags + 1, None] * cc[1:]).sum(axis=0)
    # S = Gamma_0 + sum_l w_l (Gamma_l + Gamma_l')
    S: F64 = G0 + T + T.T
    return S, L


# ---------------------------------------------------------------- identification
def _stribeck_visited(segments: Sequence[ModuleSignals], nom: Nominal, share: float) -> tuple[bool, float, float]:
    vs = 1.0 / math.sqrt(max(nom.Ftau, 1e-12))
    q = np.concatenate([np.abs(sg.qd) for sg in segments])
    got = float(np.mean(q < 3.0 * vs)) if q.size else 0.0
    return got >= share, got, 3.0 * vs


def _reversals(segments: Sequence[ModuleSignals]) -> int:
    count = 0
    for sg in segments:
        s = np.sign(sg.qd)
        s = s[s != 0]
        count += int(np.count_nonzero(s[1:] != s[:-1]))
    return count


def identify(
    segments: Sequence[ModuleSignals], nominal: Nominal, settings: IdentificationSettings | None = None
) -> Identification:
    """Identify ``(M, B, Fc, Fs, Ftau)`` of one module from its stretches of signals (see the module's docstring).

    Raises:
        ValueError: no stretch long enough to fit (after :attr:`IdentificationSettings.skip`).
    """
    s = settings or IdentificationSettings()
    segs = [sg for sg in segments if sg.t.size > 10 and sg.t[-1] - sg.t[0] > s.skip + 1.0 / s.beta]
    if not segs:
        raise ValueError(f"no stretch of samples longer than {s.skip + 1.0 / s.beta:.2f} s to identify from")
    rows = sum(int(np.count_nonzero(_rows_kept(sg, s))) for sg in segs)
    if rows < MIN_ROWS:
        raise ValueError(
            f"only {rows} samples are away from standstill and reversals (at least {MIN_ROWS} needed): a sample "
            f"within {s.settle / s.beta:.2g} s after one slower than the slow velocity, or {3.0 / s.beta:.2g} s "
            "after the velocity changes sign, is left out; record a motion that dwells less near zero velocity"
        )
    refused: dict[str, str] = {}
    if not s.inertia:
        refused["M"] = "held at the robot file's value (--no-inertia)"
    if not s.load:
        refused |= {k: "held at the robot file's g1, g2 (--no-load)" for k in ("G1", "G2")}
    reversals = _reversals(segs)
    if reversals < 4:
        reason = (
            f"the velocity reverses {reversals} time(s): the Coulomb and Stribeck parts cannot be told from an "
            "offset of the torque sensor or the command"
        )
        refused |= {"Fc": reason, "Fs": reason, "Ftau": reason, "G1": reason, "G2": reason}
    ok, share, v3 = _stribeck_visited(segs, nominal, s.stribeck_share)
    if not ok and "Fs" not in refused:
        reason = (
            f"only {100 * share:.2g} % of the samples are below {v3:.3g} rad/s (3 vs, where the Stribeck term "
            f"acts); {100 * s.stribeck_share:.2g} % are needed"
        )
        refused |= {"Fs": reason, "Ftau": reason}
    theta = {k: nominal.value(k) for k in PARAMETERS}
    for _ in range(len(PARAMETERS)):
        free = tuple(k for k in PARAMETERS if k not in refused)
        if not free:
            break
        theta, cols, Z = _fit(segs, theta, free, nominal, s)
        cov, L, resid = _covariance(cols, Z, theta, free, nominal, _min_lags(segs, s))
        worst = _excitation_problem(cols, theta, free, cov, nominal, s)
        if worst is None:
            break
        name, reason = worst
        refused[name] = reason
        if name == "Fs" and "Ftau" not in refused:
            refused["Ftau"] = "Fs is refused: without it Ftau has no effect"
        theta = {k: (nominal.value(k) if k in refused else v) for k, v in theta.items()}
    free = tuple(k for k in PARAMETERS if k not in refused)
    if free:
        theta, cols, Z = _fit(segs, theta, free, nominal, s)
        theta = _simex_load(segs, theta, free, cols, Z, nominal, s)
        cols = [_columns(sg, sg.qd, theta, nominal, s) for sg in segs]
        cov, L, resid = _covariance(cols, Z, theta, free, nominal, _min_lags(segs, s))
    else:
        cols = [_columns(sg, sg.qd, theta, nominal, s) for sg in segs]
        cov, L, resid = np.zeros((0, 0)), 0, np.concatenate([c.known - _predict(c, theta) for c in cols])
    se = dict(zip(free, np.sqrt(np.maximum(np.diag(cov), 0.0)).tolist(), strict=True)) if free else {}
    h = float(np.median(np.diff(segs[0].t)))
    reported = dict(theta)
    if "M" in free and s.held_command:
        reported["M"] = held_input_inertia(theta["M"], theta["B"], h)
    estimates = {
        k: ParameterEstimate(
            name=k,
            value=float(reported[k]),
            std_error=float(se.get(k, 0.0)),
            nominal=nominal.value(k),
            refused=refused.get(k),
        )
        for k in PARAMETERS
    }
    iat = integrated_autocorrelation(resid)
    Jall = np.vstack([c.J for c in cols])
    cond = _condition(_free_columns(Jall, free, nominal)) if free else math.inf
    return Identification(
        estimates=estimates,
        covariance=cov,
        free=free,
        residual_rms=float(np.sqrt(np.mean(resid * resid))) if resid.size else 0.0,
        residual_p999=_every_row_p999(segs, theta, nominal, s),
        samples=int(resid.size),
        effective_samples=float(resid.size / max(iat, 1.0)),
        iat_ratio=float(iat / _white_iat(s.beta, h)),
        bandwidth=L,
        condition=cond,
        method=("IDIM-IV (instruments from the model's own velocity)" if s.instruments else "least squares")
        + f", Ftau on a grid then Gauss-Newton; Newey-West covariance, {L} lags",
        settings=s,
    )


def held_input_inertia(M_fit: float, B: float, h: float) -> float:
    """The inertia ``M`` [kg m^2] behind the fitted ``M_fit`` of a drive whose command is held over each sample.

    Within an interval the command is constant, so the velocity curves as ``qd'' = -(B / M) qd'`` (the viscous
    part's share); the filtered model interpolates ``qd`` linearly between samples (eq (22)'s ``f * qd``), whose
    integral over the interval then misses ``-(h^3 / 12) qd''``, and ``B f * qd`` carries
    ``B^2 h^2 / (12 M)`` times the inertial column: the fit reads ``M_fit = M + B^2 h^2 / (12 M)`` (+0.042 % on
    the two-link arm's joint 1 at 1 kHz, ``B / M = 71 /s``: the noise-free plant's own offset, measured). Solved
    for ``M`` to first order.

    Args:
        M_fit: the fit's inertia [kg m^2]; B: its viscous friction [Nm s/rad]; h: the sample interval [s].
    """
    # M = M_fit - B^2 h^2 / (12 M_fit)
    return M_fit - B * B * h * h / (12.0 * M_fit) if M_fit > 0.0 else M_fit


def _simex_load(
    segs: Sequence[ModuleSignals],
    theta: dict[str, float],
    free: tuple[str, ...],
    base: Sequence[_Columns],
    Z: Sequence[F64],
    nom: Nominal,
    s: IdentificationSettings,
) -> dict[str, float]:
    """The parameters (the linear ones and Ftau) with the torque sensor's noise taken out of eq (6)'s load terms,
    by SIMEX (simulation-extrapolation: Cook and Stefanski, JASA 1994; Carroll et al., "Measurement Error in
    Nonlinear Models", 2006, ch. 5). ``base``: the fit's columns at ``theta``; ``Z``: its instruments.

    The plant's friction follows the true load ``tau``, the columns the measured ``tau + n``, and ``|tau + n|``
    exceeds ``|tau|`` on average (by up to ``0.8 sigma`` where ``tau`` is near 0; ``(tau + n)^2`` by ``sigma^2``).
    Those excesses lie along ``sgn qd``, Fc's own column, and the instruments (built on the same measured load)
    do not remove them. SIMEX adds more noise of the same kind (``lambda sigma^2``, ``sigma`` read off the log,
    :func:`noise_level`) to the load columns, re-solves the fit (instruments held; one Gauss-Newton step, Ftau
    through its column at ``theta``), averages over ``replicates`` draws, each used at every level and with both
    signs, and extrapolates each parameter's trend in ``lambda`` (a quadratic, the usual choice) back to
    ``lambda = -1``: no noise. Near standstill the noise's excess also lies along the Stribeck column
    (``exp(-Ftau qd^2) sgn qd`` is ``sgn qd`` there), so Fs and Ftau take a share of it: with Ftau held, Fs
    alone moved and Ftau kept it (module 2's mean z -1.10 over the benchmark's 100 plants; -0.07 re-solved).
    """
    # the parameters re-solved: the linear ones and, through its linearized column, Ftau
    solved = [k for k in free if k in LINEAR or (s.simex_ftau and k == "Ftau")]
    if not ({"G1", "G2"} & set(solved)) or s.simex_replicates <= 0:
        return theta
    zi = [free.index(k) for k in solved]
    rng = np.random.default_rng(s.simex_seed)
    sigmas = [noise_level(sg.tau_s) for sg in segs]
    if max(sigmas) <= 0.0:
        return theta
    keeps = [_rows_kept(sg, s) for sg in segs]
    signs = [_sign(sg.qd) for sg in segs]  # the regressor's sgn qd, on the measured velocity as in _columns
    at_theta = np.array([theta[k] for k in LINEAR])
    start = np.array([theta[k] for k in solved])

    def solve(cols: Sequence[F64]) -> F64:
        # one Gauss-Newton step from theta: exact in the linear parameters, to first order in Ftau (SIMEX's moves
        # are small: 0.1 % of Ftau on the benchmark's plants)
        A = np.zeros((len(solved), len(solved)))
        b = np.zeros(len(solved))
        for z, c, J in zip(Z, base, cols, strict=True):
            zl = z[:, zi]
            A += zl.T @ _free_columns(J, solved, nom)
            b += zl.T @ (c.known - J[:, _LINEAR_COLUMNS] @ at_theta)
        out: F64 = start + np.asarray(np.linalg.lstsq(A, b, rcond=None)[0], dtype=np.float64)
        return out

    def noised(lam: float, draws: Sequence[F64]) -> list[F64]:
        out = []
        for sg, c, keep, sigma, sgn, n in zip(segs, base, keeps, sigmas, signs, draws, strict=True):
            a = np.abs(sg.tau_s + math.sqrt(lam) * sigma * n)
            F = filter_foh(sg.t, np.column_stack([a * sgn, a * a * sgn]), s.alpha, s.beta)[keep]
            J = c.J.copy()
            J[:, 5:7] = F
            out.append(J)
        return out

    # each draw serves every level (scaled by sqrt(lambda)) and with both signs: the estimate's response odd in
    # the added noise, as large as the estimate's own standard error at lambda = 1, cancels in each pair
    # (antithetic variates), and what is left is the trend SIMEX reads (seen: the odd part alone moved B's
    # mean z by 1.3 over 8 plants with independent draws)
    levels = [0.0, *s.simex_levels]
    sums = [np.zeros(len(solved)) for _ in s.simex_levels]
    for _ in range(s.simex_replicates):
        draws = [rng.standard_normal(sg.tau_s.size) for sg in segs]
        flipped = [-n for n in draws]
        for i, lam in enumerate(s.simex_levels):
            sums[i] += 0.5 * (solve(noised(lam, draws)) + solve(noised(lam, flipped)))
    means = [solve([c.J for c in base])] + [m / s.simex_replicates for m in sums]
    # a quadratic in lambda through the levels' means, at lambda = -1
    coef = np.polyfit(np.asarray(levels), np.vstack(means), 2)
    at = coef[0] - coef[1] + coef[2]
    out = dict(theta)
    for k, v in zip(solved, at.tolist(), strict=True):
        out[k] = _physical(k, v, nom, s)
    _hold_load(out, free, nom)
    return out


def _every_row_p999(
    segs: Sequence[ModuleSignals], theta: dict[str, float], nom: Nominal, s: IdentificationSettings
) -> float:
    every = replace(s, slow_velocity=0.0)
    r = np.concatenate([c.known - _predict(c, theta) for c in (_columns(sg, sg.qd, theta, nom, every) for sg in segs)])
    return float(np.quantile(np.abs(r), 0.999)) if r.size else 0.0


def _min_lags(segs: Sequence[ModuleSignals], s: IdentificationSettings) -> int:
    """Newey-West's fewest lags: ``lag_span / beta`` seconds of samples (the filter's memory, and more)."""
    h = float(np.median(np.diff(segs[0].t)))
    return math.ceil(s.lag_span / (s.beta * h))


def _condition(J: F64) -> float:
    scale = np.sqrt(np.sum(J * J, axis=0))
    scale[scale == 0.0] = 1.0
    sv = np.linalg.svd(J / scale, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf


def _fit(
    segs: Sequence[ModuleSignals],
    theta: dict[str, float],
    free: tuple[str, ...],
    nom: Nominal,
    s: IdentificationSettings,
) -> tuple[dict[str, float], list[_Columns], list[F64]]:
    """Grid over Ftau (if free), then Gauss-Newton with instruments; returns theta, the columns and instruments.

    Each step is held within half of each parameter's size (a trust region: a model far from the data would
    otherwise jump to where its own simulated velocity sticks), and the parameters within their physical
    range (``M > 0``; ``B``, ``Fc``, ``Fs >= 0``; ``Ftau`` on the grid's range).
    """
    theta = dict(theta)
    _hold_load(theta, free, nom)
    if "Ftau" in free:
        theta["Ftau"] = _ftau_grid(segs, theta, free, nom, s)
    idx = [PARAMETERS.index(k) for k in free]
    size = {k: max(abs(theta[k]), _scale(k, segs, nom)) for k in free}
    cols: list[_Columns] = []
    Z: list[F64] = []
    for _ in range(max(1, s.iterations)):
        cols = [_columns(sg, sg.qd, theta, nom, s) for sg in segs]
        Z = _instruments(segs, cols, theta, nom, s, idx)
        ZJ = sum(
            (z.T @ _free_columns(c.J, free, nom) for z, c in zip(Z, cols, strict=True)), np.zeros((len(idx), len(idx)))
        )
        Zr = sum((z.T @ (c.known - _predict(c, theta)) for z, c in zip(Z, cols, strict=True)), np.zeros(len(idx)))
        step = np.linalg.lstsq(ZJ, Zr, rcond=None)[0]
        # the trust region: no parameter moves by more than half its size in one step
        worst = max(abs(d) / (0.5 * size[k]) for k, d in zip(free, step.tolist(), strict=True))
        if worst > 1.0:
            step = step / worst
        for k, d in zip(free, step.tolist(), strict=True):
            theta[k] = _physical(k, theta[k] + d, nom, s)
            size[k] = max(size[k], abs(theta[k]))
        _hold_load(theta, free, nom)
        rel = max(abs(d) / max(abs(theta[k]), 1e-12) for k, d in zip(free, step.tolist(), strict=True))
        if rel < 1e-9:
            break
    cols = [_columns(sg, sg.qd, theta, nom, s) for sg in segs]
    return theta, cols, _instruments(segs, cols, theta, nom, s, idx)


def _scale(name: str, segs: Sequence[ModuleSignals], nom: Nominal) -> float:
    """A parameter's size for the trust region: the robot file's, or where that is 0 what would matter (a load
    term giving Fc's worth at the largest load)."""
    base = abs(nom.value(name))
    if name in ("G1", "G2"):
        peak = max(float(np.abs(sg.tau_s).max()) for sg in segs) or 1.0
        base = max(base, nom.Fc / (peak if name == "G1" else peak * peak))
    elif name == "Fs":
        base = max(base, nom.Fc)
    return max(base, 1e-12)


def _physical(name: str, value: float, nom: Nominal, s: IdentificationSettings) -> float:
    if name == "Ftau":
        return min(max(value, s.ftau_range[0]), s.ftau_range[1])
    if name == "M":
        return max(value, 1e-3 * nom.M)
    return max(value, 0.0)


def _instruments(
    segs: Sequence[ModuleSignals],
    cols: Sequence[_Columns],
    theta: dict[str, float],
    nom: Nominal,
    s: IdentificationSettings,
    idx: list[int],
) -> list[F64]:
    """IDIM-IV's instruments, or the regressor itself (least squares) where they are worthless: a column the
    model's own velocity leaves (nearly) empty, as when the model sticks where the robot moved."""
    free = [PARAMETERS[i] for i in idx]
    plain = [_free_columns(c.J, free, nom) for c in cols]
    if not s.instruments:
        return plain
    Z = [_free_columns(_columns(sg, simulate_velocity(sg, theta, nom), theta, nom, s).J, free, nom) for sg in segs]
    for k, (z, j) in enumerate(zip(Z, plain, strict=True)):
        zn, jn = np.sqrt(np.sum(z * z, axis=0)), np.sqrt(np.sum(j * j, axis=0))
        # the instrument's column against the regressor's: correlated, and not a thousandth of its size
        corr = np.sum(z * j, axis=0) / np.maximum(zn * jn, 1e-300)
        if np.any(zn < 1e-3 * jn) or np.any(corr < 0.5):
            Z[k] = j
    return Z


def _ftau_grid(
    segs: Sequence[ModuleSignals],
    theta: dict[str, float],
    free: tuple[str, ...],
    nom: Nominal,
    s: IdentificationSettings,
) -> float:
    """The grid's Ftau of least residual, the linear parameters by least squares at each point."""
    lin = [k for k in free if k != "Ftau"]
    grid = np.exp(np.linspace(math.log(s.ftau_range[0]), math.log(s.ftau_range[1]), s.ftau_points))
    best, best_rss = theta["Ftau"], math.inf
    held = [k for k in LINEAR if k not in lin]
    for ftau in grid.tolist():
        th = {**theta, "Ftau": ftau}
        A_rows, y_rows = [], []
        for sg in segs:
            c = _columns(sg, sg.qd, th, nom, s)
            y = c.known - sum(
                (th[k] * c.J[:, PARAMETERS.index(k)] for k in held if k not in ("G1", "G2") or "Fc" not in lin),
                np.zeros(c.known.size),
            )
            A_rows.append(_free_columns(c.J, lin, nom))
            y_rows.append(y)
        A, y = np.vstack(A_rows), np.concatenate(y_rows)
        x, *_ = np.linalg.lstsq(A, y, rcond=None)
        rss = float(np.sum((y - A @ x) ** 2))
        if rss < best_rss:
            best, best_rss = ftau, rss
            for k, v in zip(lin, x.tolist(), strict=True):
                theta[k] = v
            _hold_load(theta, lin, nom)
    return float(best)


def _covariance(
    cols: Sequence[_Columns],
    Z: Sequence[F64],
    theta: dict[str, float],
    free: tuple[str, ...],
    nom: Nominal,
    min_lags: int = 0,
) -> tuple[F64, int, F64]:
    """The sandwich ``(Z'J)^-1 S (J'Z)^-1`` with Newey-West's ``S``; returns it, the lags and the residual."""
    idx = [PARAMETERS.index(k) for k in free]
    resid = [c.known - _predict(c, theta) for c in cols]
    ZJ = sum(
        (z.T @ _free_columns(c.J, free, nom) for z, c in zip(Z, cols, strict=True)), np.zeros((len(idx), len(idx)))
    )
    S, L = hac_covariance([z * r[:, None] for z, r in zip(Z, resid, strict=True)], min_lags)
    A = np.linalg.pinv(ZJ)
    cov: F64 = A @ S @ A.T
    return cov, L, np.concatenate(resid)


def _excitation_problem(
    cols: Sequence[_Columns],
    theta: dict[str, float],
    free: tuple[str, ...],
    cov: F64,
    nom: Nominal,
    s: IdentificationSettings,
) -> tuple[str, str] | None:
    """The parameter to refuse first (the one most collinear, else the least determined), with why; or None."""
    J = np.vstack([_free_columns(c.J, free, nom) for c in cols])
    scale = np.sqrt(np.sum(J * J, axis=0))
    # a parameter the fit drives to its physical bound, or whose column is empty (Ftau's, once Fs is 0)
    for j, name in enumerate(free):
        if name in ("B", "Fc", "Fs", "G1", "G2") and theta[name] <= 0.0:
            return name, "the fit drives it to 0, below which it is no friction: the log does not support it"
        if not scale[j] > 0.0:
            return name, "its column is empty on this log (for Ftau: Fs is 0): nothing here depends on it"
    C = (J / scale).T @ (J / scale)
    try:
        inflation = np.diag(np.linalg.inv(C))
    except np.linalg.LinAlgError:
        inflation = np.full(len(free), np.inf)
    k = int(np.argmax(inflation))
    if not inflation[k] <= s.max_inflation:
        # which other column explains it best
        others = [j for j in range(len(free)) if j != k]
        partner = ""
        if others:
            corr = [abs(C[k, j]) / math.sqrt(C[k, k] * C[j, j]) for j in others]
            partner = f" (most with {free[others[int(np.argmax(corr))]]})"
        return free[k], (
            f"collinear: the other parameters' columns explain its own{partner} (variance inflation "
            f"{inflation[k]:.3g} > {s.max_inflation:.3g}); the motion does not tell it apart"
        )
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # a standard error of 0 (or none) is no evidence: the covariance did not determine it
    rel = [
        se[j] / max(abs(theta[name]), 1e-300) if se[j] > 0.0 and math.isfinite(se[j]) else math.inf
        for j, name in enumerate(free)
    ]
    k = int(np.argmax(rel))
    if rel[k] > s.max_relative_error:
        return free[k], (
            f"not excited enough: its standard error would be {100 * rel[k]:.3g} % of its value "
            f"(> {100 * s.max_relative_error:.3g} %)"
        )
    return None


# ---------------------------------------------------------------- validation
def validate(
    segments: Sequence[ModuleSignals],
    nominal: Nominal,
    found: Identification,
    settings: IdentificationSettings | None = None,
) -> Validation:
    """The identified model on stretches it was not fitted on: its filtered prediction error [Nm]."""
    # every row after the start-up, near standstill too: what the detector will see
    s = replace(settings or found.settings, slow_velocity=0.0)
    theta = found.theta()
    resid = []
    for sg in segments:
        if sg.t.size > 10 and sg.t[-1] - sg.t[0] > s.skip + 1.0 / s.beta:
            c = _columns(sg, sg.qd, theta, nominal, s)
            resid.append(c.known - _predict(c, theta))
    if not resid:
        raise ValueError("no stretch long enough to validate on")
    r = np.concatenate(resid)
    a = np.abs(r)
    h = float(np.median(np.diff(segments[0].t)))
    return Validation(
        samples=int(r.size),
        rms=float(np.sqrt(np.mean(r * r))),
        p99=float(np.quantile(a, 0.99)),
        p999=float(np.quantile(a, 0.999)),
        max_abs=float(a.max()),
        fit_rms=found.residual_rms,
        iat_ratio=float(np.mean([integrated_autocorrelation(x) for x in resid]) / _white_iat(s.beta, h)),
    )
