"""The acceleration-based residual of eq (17), the baseline the paper's filtering avoids.

Eq (17) compares the command with the model's torque at the measured motion,

    r = tau - M qdd - F(qd, tau_s) - tau_s / gamma                                   eq (17)

which needs the joint acceleration. Here it is the velocity differentiated over each interval and
low-passed at ``derivative_cutoff`` (a dirty derivative, as a module without an accelerometer would
do), the friction is eq (4) at ``theta_hat(0)`` (no adaptation), and ``r`` passes through the
paper's filter ``f`` of eq (19), so that its residual is on the paper's scale and against the same
thresholds (eq (53) or (31), :mod:`module_agent.core.threshold`). The point of comparison: the
differentiated velocity's noise and phase lag land in ``e`` where eq (18)-(22) keep them out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrr_contract.errors import DetectorStateError
from mrr_contract.friction import friction, friction_torque

from .detector import _raise_bad_sample
from .filters import H_RTOL, foh_coefficients, foh_coefficients_array
from .params import DetectorParams, ModuleModel

__all__ = ["AccelerationDetector", "acceleration_residuals"]

_isfinite = math.isfinite
_exp = math.exp


class AccelerationDetector:
    """Eq (17) with the acceleration from differentiated velocity, filtered by ``f`` of eq (19).

    Members as :class:`~module_agent.core.protocol.Detector`; ``tau_f`` is the filtered command,
    ``tau_f_hat = tau_f - e`` the filtered model torque, ``theta_hat`` the fixed ``theta_hat(0)``.
    """

    def __init__(self, model: ModuleModel, params: DetectorParams) -> None:
        self.model = model
        self.params = params
        self.thresholds = params.thresholds
        self._eps, self._until, self._rho_c = self.thresholds.epsilon, self.thresholds.until, self.thresholds.rho_c
        self._theta = params.theta_hat0
        self._wc = params.derivative_cutoff
        self._lim = params.max_abs_input
        self.theta_hat: tuple[float, ...] = tuple(params.theta_hat0)
        self._h_cached = -1.0
        self._coef = (0.0, 0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        """Forget all samples."""
        self.n_samples = 0
        self.t_elapsed = 0.0
        self.e = 0.0
        self.bound = 0.0
        self.threshold = self.thresholds.initial
        self.fault = False
        self.tau_f = 0.0
        self.tau_f_hat = 0.0
        self._t0 = math.nan
        self._t_prev = -math.inf
        self._qd_prev = 0.0
        self._qdd = 0.0  # the low-passed derivative of qd [rad/s^2]
        self._r_prev = 0.0  # eq (17)'s residual at the previous sample [Nm]
        self._tau_prev = 0.0

    @property
    def converging(self) -> bool:
        """True while the dead zone still tracks ``|e|`` (before ``t_c``)."""
        return self.thresholds.converging(self.t_elapsed, self.n_samples)

    _STATE = (
        "n_samples", "t_elapsed", "e", "bound", "threshold", "fault", "tau_f", "tau_f_hat",
        "_t0", "_t_prev", "_qd_prev", "_qdd", "_r_prev", "_tau_prev", "_h_cached",
    )  # fmt: skip

    def snapshot(self) -> dict[str, object]:
        """Everything that evolves with the samples (plain floats; the filter's coefficients as a list)."""
        out: dict[str, object] = {name: getattr(self, name) for name in self._STATE}
        out["_coef"] = list(self._coef)
        return out

    def restore(self, state: dict[str, object]) -> None:
        """Continue from a :meth:`snapshot`; ``ValueError`` and no change if it does not fit."""
        missing = [k for k in (*self._STATE, "_coef") if k not in state]
        if missing:
            raise ValueError(f"detector state lacks {missing}")
        coef = state["_coef"]
        if not (isinstance(coef, list) and len(coef) == 3 and all(isinstance(x, float | int) for x in coef)):
            raise ValueError("detector state '_coef': expected 3 numbers")
        values: dict[str, object] = {"_coef": tuple(float(x) for x in coef)}
        for name in self._STATE:
            v = state[name]
            if name == "fault":
                values[name] = bool(v)
                continue
            if isinstance(v, bool) or not isinstance(v, float | int):
                raise ValueError(f"detector state {name!r}: expected a number, got {v!r}")
            values[name] = int(v) if name == "n_samples" else float(v)
        for name, v in values.items():
            setattr(self, name, v)

    def _reject(self, t: float, qd: float, tau_s: float, tau_cmd: float) -> NoReturn:
        _raise_bad_sample(self._lim, self._t_prev, t, qd, tau_s, tau_cmd)

    def step(self, t: float, qd: float, tau_s: float, tau_cmd: float) -> bool:
        """One sample (as :meth:`Detector.step`): its flag. Raises ``SampleError`` and changes nothing if refused."""
        lim = self._lim
        if not (
            -lim <= qd <= lim and -lim <= tau_s <= lim and -lim <= tau_cmd <= lim and t > self._t_prev and _isfinite(t)
        ):
            self._reject(t, qd, tau_s, tau_cmd)
        m = self.model
        F = friction(qd, tau_s, self._theta, m.g1, m.g2)
        if self.n_samples == 0:
            # eq (17) at the first sample, with no acceleration known yet
            self._t0 = t
            self._t_prev = t
            self._qd_prev = qd
            self._qdd = 0.0
            self._r_prev = tau_cmd - F - tau_s / m.gear_ratio
            self._tau_prev = tau_cmd
            self.n_samples = 1
            self.e = self.tau_f = self.tau_f_hat = 0.0
            self.threshold = self.thresholds.initial
            self.fault = False
            return False
        h = t - self._t_prev
        if abs(h - self._h_cached) <= H_RTOL * h:
            a, bp, bn = self._coef
        else:
            a, bp, bn = foh_coefficients(self.params.alpha, self.params.beta, h)
            self._h_cached, self._coef = h, (a, bp, bn)
        # the dirty derivative: qdd_hat low-passed at wc, from the velocity's change over the interval
        c = _exp(-self._wc * h)
        qdd = c * self._qdd + (1.0 - c) * (qd - self._qd_prev) / h
        # eq (17): r = tau - M qdd_hat - F(qd, tau_s) - tau_s / gamma
        r = tau_cmd - m.M * qdd - F - tau_s / m.gear_ratio
        # eq (18)-(19): the same filter f on r, and on the command for tau_f
        e = a * self.e + bp * self._r_prev + bn * r
        tau_f = a * self.tau_f + bp * self._tau_prev + bn * tau_cmd
        if not (_isfinite(e) and _isfinite(tau_f)):
            raise DetectorStateError(
                f"sample refused at t={t!r}: it would make the detector's state non-finite "
                f"(qd={qd!r} tau_s={tau_s!r} tau_cmd={tau_cmd!r})"
            )
        t_el = t - self._t0
        abs_e = e if e >= 0.0 else -e
        # eq (53) or (31), as Threshold.rho
        thr = abs_e + self._eps if t_el <= self._until else self._rho_c
        self._qdd, self._qd_prev, self._r_prev, self._tau_prev, self._t_prev = qdd, qd, r, tau_cmd, t
        self.e, self.tau_f, self.tau_f_hat, self.threshold = e, tau_f, tau_f - e, thr
        self.t_elapsed = t_el
        self.n_samples += 1
        fault: bool = abs_e > thr
        self.fault = fault
        return fault


def acceleration_residuals(
    models: Sequence[ModuleModel],
    params: Sequence[DetectorParams],
    t: ArrayLike,
    qd: ArrayLike,
    tau_s: ArrayLike,
    tau_cmd: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The vectorized form of :class:`AccelerationDetector`: ``N`` detectors over ``T`` samples each.

    Args:
        models, params: one per detector (column).
        t, qd, tau_s, tau_cmd: ``(T, N)`` arrays, each column in time order (``t`` increasing).

    Returns:
        ``(e, tau_f)``, ``(T, N)``: the residual and the filtered command at every sample, as the
        per-sample form's ``e`` and ``tau_f`` after each step (a test holds the two to rounding).
        The thresholds of eq (31) / (53) apply to ``|e|`` as :func:`~module_agent.core.threshold.rho_array`.
    """
    cols = [np.asarray(x, dtype=np.float64) for x in (t, qd, tau_s, tau_cmd)]
    T, N = cols[0].shape
    if len(models) != N or len(params) != N or any(c.shape != (T, N) for c in cols):
        raise ValueError(f"acceleration_residuals needs {len(models)} models and params and four (T, N) arrays")
    t_a, qd_a, ts_a, cmd_a = cols
    M = np.array([m.M for m in models])
    inv_gamma = np.array([1.0 / m.gear_ratio for m in models])
    g1, g2 = np.array([m.g1 for m in models]), np.array([m.g2 for m in models])
    theta = np.array([p.theta_hat0 for p in params]).T  # (4, N)
    alpha, beta = np.array([p.alpha for p in params]), np.array([p.beta for p in params])
    wc = np.array([p.derivative_cutoff for p in params])
    e_out, tau_f_out = np.zeros((T, N)), np.zeros((T, N))
    if T == 0:
        return e_out, tau_f_out
    # eq (17) without the acceleration term at every sample: tau - F(qd, tau_s) - tau_s / gamma
    base = cmd_a - friction_torque(qd_a, ts_a, theta, g1, g2) - ts_a * inv_gamma
    qdd = np.zeros(N)
    e = np.zeros(N)
    tau_f = np.zeros(N)
    r_prev = base[0]
    for k in range(1, T):
        h = t_a[k] - t_a[k - 1]
        a, bp, bn = foh_coefficients_array(alpha, beta, h)
        # the dirty derivative: qdd_hat low-passed at wc
        c = np.exp(-wc * h)
        qdd = c * qdd + (1.0 - c) * (qd_a[k] - qd_a[k - 1]) / h
        # eq (17): r = tau - M qdd_hat - F(qd, tau_s) - tau_s / gamma
        r = base[k] - M * qdd
        # eq (18)-(19): the filter f on r and on the command
        e = a * e + bp * r_prev + bn * r
        tau_f = a * tau_f + bp * cmd_a[k - 1] + bn * cmd_a[k]
        e_out[k], tau_f_out[k] = e, tau_f
        r_prev = r
    return e_out, tau_f_out
