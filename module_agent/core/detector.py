"""Per-sample fault detector of one joint module (paper Section III).

One :class:`FaultDetector` runs per module, fed only that module's own samples
``(t, qd, tau_s, tau_cmd)``: no acceleration, no state of any other module.

Per sample ``k`` at time ``t_k`` (interval ``h = t_k - t_{k-1}``):

1. Regressor ``Y`` and ``Phi`` of eq (9)-(11), linearized at the current estimate
   ``theta_hat`` (so ``Y theta_hat + Phi sat(qd)`` is the full nonlinear friction of
   eq (4) at the estimate), with the linearization point's ``Ftau`` taken as
   ``max(Ftau_hat, 0)`` so that ``exp(-Ftau qd^2)`` stays bounded.
2. Filters of eq (18)-(19), discretized exactly with a first-order hold
   (:mod:`module_agent.core.filters`):

   - ``tau_f = f * tau``                                  eq (18)
   - ``Y_f = f * Y``, ``k_f = f * (tau_s/gamma + Phi sat(qd))``     eq (23), (32)
   - the inertial part of eq (32) uses eq (22), ``fdot = -beta f``:
     ``fdot * M qd + f(0) M qd - f(t) M qd(0) = M (alpha qd - beta q_f + d)`` with
     ``q_f = f * qd`` (which is ``Y_f[0]``, eq (11)) and ``d = -alpha qd(0) exp(-beta t)``,
     so no acceleration is needed.

3. ``tau_f_hat = M (alpha qd - beta Y_f[0] + d) + Y_f theta_hat + k_f``   eq (32)
4. ``e = tau_f - tau_f_hat``                                         eq (25)
5. threshold ``rho(t)`` and flag ``|e| > rho``: eq (53) (dead zone: ``|e| + epsilon``
   until ``t_c``, then ``rho_c``) or eq (31) (fixed ``rho_c``).
6. adaptive law eq (33) with switching sigma-modification eq (34), integrated over
   ``h`` by a linearly implicit Euler step: the gradient part solves
   ``Delta = h Gamma Y_f^T (e - Y_f Delta)``, i.e.
   ``Delta = h Gamma Y_f^T e / (1 + h Y_f Gamma Y_f^T)`` (Sherman-Morrison), and the
   leakage part applies ``(I + h sigma_s Gamma)^{-1}``. For the paper's gains at 1 kHz
   ``h Y_f Gamma Y_f^T`` is 1e-5 to 1e-3 (joint torques of 0.1 to 3 Nm), so this is
   forward Euler to that relative order, yet it stays stable for any interval and any
   input magnitude.

Every intermediate is an attribute after :meth:`FaultDetector.step`: ``e``,
``threshold``, ``fault``, ``tau_f``, ``tau_f_hat``, ``theta_hat``, ``Y_f``.
"""

from __future__ import annotations

import math
from typing import NoReturn

import numpy as np

from mrr_contract.errors import DetectorStateError, NonFiniteSampleError, SampleOrderError, SampleRangeError

from .filters import H_RTOL, foh_coefficients
from .friction import EXP_FLOOR
from .params import DetectorParams, ModuleModel

__all__ = ["FaultDetector"]

_exp = math.exp
_sqrt = math.sqrt
_isfinite = math.isfinite


class FaultDetector:
    """The paper's detector for one module, stepped one sample at a time.

    Args:
        model: the module's own actuator model (``M``, ``gamma``, ``g1``, ``g2``).
        params: detector settings (filter, adaptation, threshold).

    Attributes after each :meth:`step` (units: torques [Nm] rotor side, filtered by
    ``f`` of eq (19)):
        e: prediction error of eq (25).
        threshold: ``rho(t)`` of eq (53) or eq (31).
        bound: eq (30)'s bound on ``|Y_f theta_tilde|`` in this threshold, with its structural term (0 unless
            ``params.bounded``).
        fault: ``|e| > threshold`` (not latched; latching is the agent's job).
        tau_f: filtered torque command, eq (18).
        tau_f_hat: filtered torque estimate, eq (32), with ``theta_hat`` before this step's update.
        theta_hat: estimate ``(B, Fc, Fs, Ftau)`` after this step's update, eq (33).
        Y_f: filtered regressor, eq (23).
        sigma_s: switching sigma of eq (34) used in this step's update.
        t_elapsed: time since the first sample [s].
        n_samples: samples accepted so far.
    """

    __slots__ = (
        "Y_f",
        "_G",
        "_G_diag",
        "_G_eig",
        "_Gd0",
        "_Gd1",
        "_Gd2",
        "_Gd3",
        "_M",
        "_M0",
        "_M_alpha",
        "_M_beta",
        "_adapt",
        "_alpha",
        "_b0",
        "_beta",
        "_bounded",
        "_coef",
        "_d",
        "_eps",
        "_g1",
        "_g2",
        "_h_cached",
        "_inv_gamma",
        "_lim",
        "_rho_c",
        "_sigma0",
        "_t0",
        "_t_prev",
        "_u",
        "_until",
        "_w",
        "bound",
        "e",
        "fault",
        "k_f",
        "model",
        "n_samples",
        "params",
        "sigma_s",
        "t_elapsed",
        "tau_f",
        "tau_f_hat",
        "theta_hat",
        "threshold",
        "thresholds",
    )

    def __init__(self, model: ModuleModel, params: DetectorParams) -> None:
        self.model = model
        self.params = params
        self._M = model.M
        self._M_alpha = model.M * params.alpha
        self._M_beta = model.M * params.beta
        self._inv_gamma = 1.0 / model.gear_ratio
        self._g1 = model.g1
        self._g2 = model.g2
        self._alpha = params.alpha
        self._beta = params.beta
        self._sigma0 = params.sigma0
        self._M0 = params.M0
        self.thresholds = params.thresholds
        # Threshold.rho's terms, for the per-sample path (a test holds the two equal)
        self._eps, self._until, self._rho_c = self.thresholds.epsilon, self.thresholds.until, self.thresholds.rho_c
        self._adapt = params.adaptation
        self._bounded = params.bounded
        self._w = params.bound_weights
        self._b0 = params.bound_offset
        self._lim = params.max_abs_input
        G = np.asarray(params.Gamma, dtype=float)
        self._G = tuple(tuple(float(v) for v in row) for row in G)
        self._G_diag = params.Gamma_is_diagonal
        self._Gd0, self._Gd1, self._Gd2, self._Gd3 = (float(v) for v in np.diag(G))
        lam, V = np.linalg.eigh(G)
        self._G_eig = (tuple(float(v) for v in lam), tuple(tuple(float(v) for v in row) for row in V))
        self._h_cached = -1.0
        self._coef = (0.0, 0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        """Forget all samples; ``theta_hat`` returns to ``theta_hat(0)``."""
        self.theta_hat: tuple[float, float, float, float] = tuple(float(v) for v in self.params.theta_hat0)  # type: ignore[assignment]
        self._t0 = math.nan
        self._t_prev = -math.inf
        self.n_samples = 0
        self.e = 0.0
        self.bound = 0.0
        self.threshold = self.thresholds.initial
        self.fault = False
        self.tau_f = 0.0
        self.tau_f_hat = 0.0
        self._d = 0.0
        self.k_f = 0.0
        self.Y_f: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.sigma_s = 0.0
        self.t_elapsed = 0.0
        # previous filter inputs (tau, qd = Y0, Y1, Y2, Y3, k) for the first-order hold
        self._u = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    _STATE = (
        "theta_hat", "_t0", "_t_prev", "n_samples", "e", "threshold", "fault", "tau_f", "tau_f_hat",
        "_d", "k_f", "Y_f", "sigma_s", "t_elapsed", "_u", "_h_cached", "_coef", "bound",
    )  # fmt: skip

    def snapshot(self) -> dict[str, object]:
        """Everything that evolves with the samples (plain floats and lists, JSON-safe with NaN/inf)."""
        out: dict[str, object] = {}
        for name in self._STATE:
            v = getattr(self, name)
            out[name] = list(v) if isinstance(v, tuple) else v
        return out

    def restore(self, state: dict[str, object]) -> None:
        """Continue from a :meth:`snapshot` (of a detector with the same model and parameters).

        Raises:
            ValueError: a field is missing or of the wrong shape; the detector is left as it was.
        """
        missing = [k for k in self._STATE if k not in state]
        if missing:
            raise ValueError(f"detector state lacks {missing}")
        values: dict[str, object] = {}
        for name in self._STATE:
            v = state[name]
            if name in ("theta_hat", "Y_f", "_u", "_coef"):
                if not isinstance(v, list) or not all(isinstance(x, float | int) for x in v):
                    raise ValueError(f"detector state {name!r}: expected a list of numbers")
                want = {"theta_hat": 4, "Y_f": 4, "_u": 6, "_coef": 3}[name]
                if len(v) != want:
                    raise ValueError(f"detector state {name!r}: expected {want} numbers, got {len(v)}")
                values[name] = tuple(float(x) for x in v)
            elif name == "n_samples":
                values[name] = int(v)  # type: ignore[call-overload]
            elif name == "fault":
                values[name] = bool(v)
            else:
                values[name] = float(v)  # type: ignore[arg-type]
        for name, v in values.items():
            setattr(self, name, v)

    def _reject(self, t: float, qd: float, tau_s: float, tau_cmd: float) -> NoReturn:
        _raise_bad_sample(self._lim, self._t_prev, t, qd, tau_s, tau_cmd)

    @property
    def converging(self) -> bool:
        """True while the dead zone still tracks ``|e|`` (``t <= t_c``, eq (53))."""
        return self.thresholds.converging(self.t_elapsed, self.n_samples)

    def step(self, t: float, qd: float, tau_s: float, tau_cmd: float) -> bool:
        """Process one sample of this module and return the fault flag ``D(e)``.

        Args:
            t: sample time [s]; must increase from sample to sample (any spacing).
            qd: joint velocity [rad/s].
            tau_s: joint torque sensor, link side [Nm].
            tau_cmd: motor torque command, rotor side [Nm].

        Raises:
            NonFiniteSampleError: a value is NaN or infinite.
            SampleRangeError: a value's magnitude exceeds ``params.max_abs_input``.
            SampleOrderError: ``t`` is not after the previous sample's time.
            DetectorStateError: the sample would make the state non-finite (absurd values
                for the settings).
            In all cases the detector's state is left unchanged.
        """
        lim = self._lim
        # one chain of comparisons for the usual case: each is False for NaN, and _t_prev starts at -inf
        if not (
            -lim <= qd <= lim and -lim <= tau_s <= lim and -lim <= tau_cmd <= lim and t > self._t_prev and _isfinite(t)
        ):
            self._reject(t, qd, tau_s, tau_cmd)
        n = self.n_samples

        alpha = self._alpha
        th0, th1, th2, th3 = self.theta_hat
        M = self._M

        # eq (5): sat(qd)
        s = 1.0 if qd > 0.0 else (-1.0 if qd < 0.0 else 0.0)
        a_s = tau_s if tau_s >= 0.0 else -tau_s
        q2 = qd * qd
        # the linearization point's Stribeck parameter, kept >= 0: a negative estimate would make
        # exp(-Ftau_hat qd^2) grow without bound (the estimate itself is not clipped)
        ft = th3 if th3 > 0.0 else 0.0
        # exp(EXP_FLOOR) stands for 0 (keeps the filters out of subnormals)
        x = -ft * q2
        E = _exp(x if x > EXP_FLOOR else EXP_FLOOR)
        # eq (11): Psi = exp(-Ftau_hat qd^2) sat(qd); Y = [qd, g(tau_s) sat, Psi, -Fs_hat qd^2 Psi]
        Psi = E * s
        Y1 = (1.0 + a_s * (self._g1 + self._g2 * a_s)) * s
        Y3 = -th2 * q2 * Psi
        # eq (9), (32): known part tau_s/gamma + Phi sat(qd), Phi = Fs_hat Ftau_hat qd^2 exp(-Ftau_hat qd^2),
        # and Phi sat(qd) = -Ftau_hat Y3
        k = tau_s * self._inv_gamma - ft * Y3

        if n == 0:
            self._t0 = t
            self.tau_f = 0.0
            self.k_f = 0.0
            self.Y_f = (0.0, 0.0, 0.0, 0.0)
            # eq (22): the -f(t) M qd(0) term, M d(t) = -M alpha qd(0) exp(-beta t)
            self._d = -alpha * qd * M
            self._u = (tau_cmd, qd, Y1, Psi, Y3, k)
            self._t_prev = t
            self.n_samples = 1
            self.t_elapsed = 0.0
            self.tau_f_hat = 0.0
            self.e = 0.0
            self.bound = 0.0
            self.threshold = self.thresholds.initial
            self.fault = False
            self.sigma_s = 0.0
            return False

        h = t - self._t_prev
        # intervals equal to H_RTOL relative share coefficients
        if abs(h - self._h_cached) <= H_RTOL * h:
            a, bp, bn = self._coef
        else:
            a, bp, bn = foh_coefficients(alpha, self._beta, h)
            self._h_cached = h
            self._coef = (a, bp, bn)
        u_tau, u_qd, u1, u2, u3, u_k = self._u
        Yf0, Yf1, Yf2, Yf3 = self.Y_f

        # eq (18): tau_f = f * tau
        tau_f = a * self.tau_f + bp * u_tau + bn * tau_cmd
        # eq (22): -f(t) M qd(0) decays with the filter's pole
        d = a * self._d
        # eq (23): Y_f = f * Y
        Yf0 = a * Yf0 + bp * u_qd + bn * qd
        Yf1 = a * Yf1 + bp * u1 + bn * Y1
        Yf2 = a * Yf2 + bp * u2 + bn * Psi
        Yf3 = a * Yf3 + bp * u3 + bn * Y3
        # eq (32): f * (tau_s/gamma + Phi sat)
        k_f = a * self.k_f + bp * u_k + bn * k
        # eq (32), (22): tau_f_hat = M alpha qd - M beta f*qd + M d + Y_f theta_hat + k_f, f*qd = Y_f[0]
        tau_f_hat = self._M_alpha * qd - self._M_beta * Yf0 + d + (Yf0 * th0 + Yf1 * th1 + Yf2 * th2 + Yf3 * th3) + k_f
        # eq (25): e = tau_f - tau_f_hat
        e = tau_f - tau_f_hat
        abs_e = e if e >= 0.0 else -e

        t_el = t - self._t0
        # eq (30): the most |Y_f theta_tilde| can be, each parameter within its uncertainty of theta_hat(0)
        if self._bounded:
            w0, w1, w2, w3 = self._w
            b = self._b0 + w0 * abs(Yf0) + w1 * abs(Yf1) + w2 * abs(Yf2) + w3 * abs(Yf3)
        else:
            b = 0.0
        # eq (53): rho = |e| + eps until t_c, then rho_c; eq (31) when fixed (until = -inf), plus the bound where
        # there is one: Threshold.rho, inlined
        thr = abs_e + self._eps if t_el <= self._until else self._rho_c + b

        sig = 0.0
        if self._adapt:
            # eq (34): switching sigma, 0 below M0, sigma0 above 2 M0, linear between
            norm = _sqrt(th0 * th0 + th1 * th1 + th2 * th2 + th3 * th3)
            sig = self._sigma0 * (norm / self._M0 - 1.0)
            sig = 0.0 if sig < 0.0 else (self._sigma0 if sig > self._sigma0 else sig)

            # eq (33), gradient part, linearly implicit: Delta = h Gamma Y_f^T e / (1 + h Y_f Gamma Y_f^T)
            if self._G_diag:
                GY0 = self._Gd0 * Yf0
                GY1 = self._Gd1 * Yf1
                GY2 = self._Gd2 * Yf2
                GY3 = self._Gd3 * Yf3
            else:
                G = self._G
                GY0 = G[0][0] * Yf0 + G[0][1] * Yf1 + G[0][2] * Yf2 + G[0][3] * Yf3
                GY1 = G[1][0] * Yf0 + G[1][1] * Yf1 + G[1][2] * Yf2 + G[1][3] * Yf3
                GY2 = G[2][0] * Yf0 + G[2][1] * Yf1 + G[2][2] * Yf2 + G[2][3] * Yf3
                GY3 = G[3][0] * Yf0 + G[3][1] * Yf1 + G[3][2] * Yf2 + G[3][3] * Yf3
            w = h * e / (1.0 + h * (Yf0 * GY0 + Yf1 * GY1 + Yf2 * GY2 + Yf3 * GY3))
            th0 += GY0 * w
            th1 += GY1 * w
            th2 += GY2 * w
            th3 += GY3 * w
            # eq (33), leakage part -Gamma sigma_s theta_hat, implicit: theta <- (I + h sigma_s Gamma)^-1 theta
            if sig > 0.0:
                hs = h * sig
                if self._G_diag:
                    th0 /= 1.0 + hs * self._Gd0
                    th1 /= 1.0 + hs * self._Gd1
                    th2 /= 1.0 + hs * self._Gd2
                    th3 /= 1.0 + hs * self._Gd3
                else:
                    th0, th1, th2, th3 = _leak_general(self._G_eig, hs, (th0, th1, th2, th3))
        # whatever the settings, the state stays finite: a sample that would break it is refused.
        # (e finite implies every filter state is: each enters e, times a nonzero factor or theta_hat)
        if not (_isfinite(e) and _isfinite(th0 + th1 + th2 + th3)):
            raise DetectorStateError(
                f"sample refused at t={t!r}: it would make the detector's state non-finite "
                f"(qd={qd!r} tau_s={tau_s!r} tau_cmd={tau_cmd!r}; check max_abs_input and the gains)"
            )

        self.tau_f = tau_f
        self._d = d
        self.Y_f = (Yf0, Yf1, Yf2, Yf3)
        self.k_f = k_f
        self.tau_f_hat = tau_f_hat
        self.e = e
        self.bound = b
        self.threshold = thr
        fault: bool = abs_e > thr
        self.fault = fault
        self.sigma_s = sig
        self.theta_hat = (th0, th1, th2, th3)
        self._u = (tau_cmd, qd, Y1, Psi, Y3, k)
        self._t_prev = t
        self.t_elapsed = t_el
        self.n_samples = n + 1
        return fault


def _raise_bad_sample(lim: float, t_prev: float, t: float, qd: float, tau_s: float, tau_cmd: float) -> NoReturn:
    if not (_isfinite(t) and _isfinite(qd) and _isfinite(tau_s) and _isfinite(tau_cmd)):
        raise NonFiniteSampleError(f"non-finite sample: t={t!r} qd={qd!r} tau_s={tau_s!r} tau_cmd={tau_cmd!r}")
    if not (-lim <= qd <= lim and -lim <= tau_s <= lim and -lim <= tau_cmd <= lim):
        raise SampleRangeError(f"sample beyond +-{lim:g}: qd={qd!r} tau_s={tau_s!r} tau_cmd={tau_cmd!r}")
    raise SampleOrderError(f"t={t!r} is not after the previous sample's t={t_prev!r}")


def _leak_general(
    eig: tuple[tuple[float, ...], tuple[tuple[float, ...], ...]],
    hs: float,
    th: tuple[float, float, float, float],
) -> tuple[float, float, float, float]:
    """``V diag(1 / (1 + hs lambda)) V^T th`` for ``Gamma = V diag(lambda) V^T``."""
    lam, V = eig
    c = [
        (V[0][j] * th[0] + V[1][j] * th[1] + V[2][j] * th[2] + V[3][j] * th[3]) / (1.0 + hs * lam[j]) for j in range(4)
    ]
    out = [V[i][0] * c[0] + V[i][1] * c[1] + V[i][2] * c[2] + V[i][3] * c[3] for i in range(4)]
    return out[0], out[1], out[2], out[3]
