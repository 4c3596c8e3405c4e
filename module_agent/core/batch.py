"""Vectorized form of :class:`~module_agent.core.detector.FaultDetector`.

:class:`BatchFaultDetector` steps ``N`` independent detectors at once, one sample
each per step, with numpy arrays of shape ``(N,)``. Each detector has its own module
model and settings. The arithmetic is that of the per-sample step (same equations,
same discretization, see :mod:`module_agent.core.detector`); a test holds the two
forms to 1e-12.

State layout: the six first-order filters of eq (18), (23), (32) are the rows of one
``(6, N)`` array so that the exact first-order-hold update is a few array operations
for all of them:

    row 0: tau_f = f * tau_cmd                       (input tau_cmd)
    rows 1-4: Y_f = f * Y                            (input Y, eq (11); row 1 is f * qd)
    row 5: k_f = f * (tau_s/gamma + Phi sat(qd))     (eq (9), (32))

and the inertial part of eq (32) is ``M (alpha qd - beta Y_f[0] + d)`` with
``d = -alpha qd(0) exp(-beta t)`` (eq (22)).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrr_contract.errors import DetectorStateError, NonFiniteSampleError, SampleOrderError, SampleRangeError

from .filters import H_RTOL, foh_coefficients_array
from .friction import EXP_FLOOR
from .params import DetectorParams, ModuleModel
from .threshold import rho_array

__all__ = ["BatchFaultDetector", "RUN_OUTPUTS", "check_run_inputs", "check_step_shapes", "params_per_detector"]

F64 = NDArray[np.float64]


# what BatchFaultDetector.run (and the compiled batch form's) can keep, one row per step
RUN_OUTPUTS = ("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat", "bound")


def check_step_shapes(n: int, t: F64, qd: F64, tau_s: F64, tau_cmd: F64) -> None:
    """One sample per detector: each input of shape ``(n,)``.

    Raises:
        ValueError: naming the input of another shape.
    """
    for name, x in (("t", t), ("qd", qd), ("tau_s", tau_s), ("tau_cmd", tau_cmd)):
        if x.shape != (n,):
            raise ValueError(f"{name} has shape {x.shape}, expected ({n},)")


def check_run_inputs(n: int, cols: Sequence[F64], outputs: Sequence[str]) -> int:
    """``run()``'s four inputs of one shape ``(T, n)`` and outputs among :data:`RUN_OUTPUTS`; returns ``T``.

    Raises:
        ValueError: another shape, or an unknown output.
    """
    T = cols[0].shape[0]
    if any(c.shape != (T, n) for c in cols):
        raise ValueError(f"run() needs four arrays of shape (T, {n})")
    unknown = sorted(set(outputs) - set(RUN_OUTPUTS))
    if unknown:
        raise ValueError(f"unknown output(s) {unknown}; choose from {list(RUN_OUTPUTS)}")
    return int(T)


def params_per_detector(
    models: Sequence[ModuleModel], params: Sequence[DetectorParams] | DetectorParams
) -> list[DetectorParams]:
    """One parameter set per model (``params`` itself for all, when it is one).

    Raises:
        ValueError: no model, or as many parameter sets as models not given.
    """
    n = len(models)
    if n == 0:
        raise ValueError("at least one detector is needed")
    plist = [params] * n if isinstance(params, DetectorParams) else list(params)
    if len(plist) != n:
        raise ValueError(f"{len(plist)} parameter sets for {n} models")
    return plist


class BatchFaultDetector:
    """``N`` independent detectors stepped together.

    Args:
        models: one :class:`ModuleModel` per detector.
        params: one :class:`DetectorParams` per detector, or a single one for all.

    Attributes after each :meth:`step` (arrays of shape ``(N,)`` unless noted):
        e, threshold, fault, tau_f, tau_f_hat, sigma_s, t_elapsed;
        theta_hat ``(N, 4)`` and Y_f ``(N, 4)`` as properties (copies).
    """

    def __init__(self, models: Sequence[ModuleModel], params: Sequence[DetectorParams] | DetectorParams) -> None:
        plist = params_per_detector(models, params)
        n = len(plist)
        self.n = n
        self.models = list(models)
        self.params = plist

        def col(values: Sequence[float]) -> F64:
            return np.asarray(values, dtype=np.float64)

        self._M = col([m.M for m in models])
        self._inv_gamma = col([1.0 / m.gear_ratio for m in models])
        self._g1 = col([m.g1 for m in models])
        self._g2 = col([m.g2 for m in models])
        self._alpha = col([p.alpha for p in plist])
        self._beta = col([p.beta for p in plist])
        self._sigma0 = col([p.sigma0 for p in plist])
        self._M0 = col([p.M0 for p in plist])
        thresholds = [p.thresholds for p in plist]
        self._eps = col([th.epsilon for th in thresholds])
        self._rho_c = col([th.rho_c for th in thresholds])
        # eq (53)'s dead zone until t_c; eq (31)'s fixed threshold never (-inf)
        self._until = col([th.until for th in thresholds])
        self._rho0 = col([th.initial for th in thresholds])
        # no adaptation (the fixed-model baseline) where 0; eq (30)'s bound weights where uncertainty > 0
        self._adapt = col([1.0 if p.adaptation else 0.0 for p in plist])
        self._all_adapt = all(p.adaptation for p in plist)
        self._W = np.array([p.bound_weights for p in plist], dtype=np.float64).T.copy()  # (4, N)
        self._bounded = any(p.bounded for p in plist)
        self._B0 = col([p.bound_offset for p in plist])
        self._lim = col([p.max_abs_input for p in plist])
        self._lim_min = float(self._lim.min())
        G = np.array([p.Gamma for p in plist], dtype=np.float64)  # (N, 4, 4)
        self._G_diag = all(p.Gamma_is_diagonal for p in plist)
        self._Gd = np.ascontiguousarray(np.diagonal(G, axis1=1, axis2=2).T)  # (4, N)
        self._G = G
        # one eigh per detector, as the per-sample form does, so both use bitwise the same V
        eig = [np.linalg.eigh(g) for g in G]
        self._G_lam = np.array([lam for lam, _ in eig]).T.copy()  # (4, N)
        self._G_V = np.array([V for _, V in eig]).transpose(1, 2, 0).copy()  # (4, 4, N): V[i, j, n]
        self._G_rows = G.transpose(1, 2, 0).copy()  # (4, 4, N)
        self._theta0 = np.array([p.theta_hat0 for p in plist], dtype=np.float64).T.copy()  # (4, N)
        self._M0_sq = self._M0 * self._M0
        self._M_alpha = self._M * self._alpha
        self._M_beta = self._M * self._beta
        self._Md = np.zeros(n)
        self._tmp = np.zeros((6, n))
        self._GY = np.zeros((4, n))
        self._h_cached: F64 | None = None
        self._coef: tuple[F64, F64, F64] = (np.zeros(n), np.zeros(n), np.zeros(n))
        self._S = np.zeros((6, n))
        self._S_next = np.zeros((6, n))
        self._theta_next = np.zeros((4, n))
        self._U = np.zeros((6, n))
        self._Unew = np.zeros((6, n))
        self.reset()

    def reset(self) -> None:
        """Forget all samples; every ``theta_hat`` returns to its ``theta_hat(0)``."""
        n = self.n
        self.theta = self._theta0.copy()  # (4, N)
        self._S[:] = 0.0
        self._U[:] = 0.0
        self._t0 = np.full(n, np.nan)
        self._t_prev = np.full(n, np.nan)
        self._Md = np.zeros(n)
        self._h_cached = None
        self.n_samples = 0
        self.e = np.zeros(n)
        self.bound = np.zeros(n)
        self.threshold = self._rho0.copy()
        self.fault = np.zeros(n, dtype=bool)
        self.tau_f_hat = np.zeros(n)
        self.sigma_s = np.zeros(n)
        self.t_elapsed = np.zeros(n)

    @property
    def tau_f(self) -> F64:
        """Filtered torque command of eq (18) [Nm]."""
        out: F64 = self._S[0].copy()
        return out

    @property
    def theta_hat(self) -> F64:
        """Current estimates ``(B, Fc, Fs, Ftau)``, shape ``(N, 4)``."""
        return self.theta.T.copy()

    @property
    def Y_f(self) -> F64:
        """Filtered regressors of eq (23), shape ``(N, 4)``."""
        return self._S[1:5].T.copy()

    # absurd inputs overflow quietly and are refused by the finiteness check, not warned about
    @np.errstate(over="ignore", invalid="ignore")
    def step(self, t: ArrayLike, qd: ArrayLike, tau_s: ArrayLike, tau_cmd: ArrayLike) -> NDArray[np.bool_]:
        """Process one sample per detector; return the fault flags ``D(e)``, shape ``(N,)``.

        Args:
            t: sample times [s], each after that detector's previous one.
            qd: joint velocities [rad/s].
            tau_s: joint torque sensor readings [Nm].
            tau_cmd: motor torque commands [Nm].

        Raises:
            NonFiniteSampleError, SampleRangeError, SampleOrderError: as the per-sample
            step, if any detector's sample is bad; then no detector's state changes.
        """
        t = np.asarray(t, dtype=np.float64)
        qd = np.asarray(qd, dtype=np.float64)
        tau_s = np.asarray(tau_s, dtype=np.float64)
        tau_cmd = np.asarray(tau_cmd, dtype=np.float64)
        self._check(t, qd, tau_s, tau_cmd)

        theta = self.theta
        Unew = self._Unew
        # eq (5): sat(qd)
        s = np.sign(qd)
        a_s = np.abs(tau_s)
        q2 = qd * qd
        # linearization point's Ftau kept >= 0, as in the per-sample form
        ft = np.maximum(theta[3], 0.0)
        # exp(EXP_FLOOR) stands for 0, as in the per-sample form (keeps the filters out of subnormals)
        E = -ft * q2
        np.maximum(E, EXP_FLOOR, out=E)
        np.exp(E, out=E)
        # eq (11): inputs Y = [qd, g(tau_s) sat, Psi, -Fs_hat qd^2 Psi], Psi = exp(-Ftau_hat qd^2) sat
        Unew[0] = tau_cmd
        Unew[1] = qd
        Unew[2] = (1.0 + a_s * (self._g1 + self._g2 * a_s)) * s
        Psi = np.multiply(E, s, out=Unew[3])
        Y3 = np.multiply(-theta[2] * q2, Psi, out=Unew[4])
        # eq (9), (32): tau_s/gamma + Phi sat(qd), Phi = Fs_hat Ftau_hat qd^2 exp(-Ftau_hat qd^2) = -Ftau_hat Y3
        Unew[5] = tau_s * self._inv_gamma - ft * Y3

        S = self._S
        if self.n_samples == 0:
            self._t0 = t.copy()
            S[:] = 0.0
            # eq (22): the -f(t) M qd(0) term, d(t) = -alpha qd(0) exp(-beta t)
            self._Md = -self._alpha * qd * self._M
            self._U, self._Unew = Unew, self._U
            self._t_prev = t.copy()
            self.n_samples = 1
            self.e = np.zeros(self.n)
            self.bound = np.zeros(self.n)
            self.tau_f_hat = np.zeros(self.n)
            self.threshold = self._rho0.copy()
            self.fault = np.zeros(self.n, dtype=bool)
            self.sigma_s = np.zeros(self.n)
            self.t_elapsed = np.zeros(self.n)
            first: NDArray[np.bool_] = self.fault.copy()
            return first

        h = t - self._t_prev
        # each detector reuses its coefficients while its interval stays within 1e-9 relative of the
        # one they were computed for, as the per-sample form does (evenly spaced samples: always)
        hc = self._h_cached
        if hc is None:
            self._coef = tuple(c.copy() for c in foh_coefficients_array(self._alpha, self._beta, h))  # type: ignore[assignment]
            self._h_cached = h.copy()
        else:
            stale = np.abs(h - hc) > H_RTOL * h
            if stale.any():
                for old, new in zip(self._coef, foh_coefficients_array(self._alpha, self._beta, h), strict=True):
                    np.copyto(old, new, where=stale)
                np.copyto(hc, h, where=stale)
        a, bp, bn = self._coef
        # eq (18), (23), (32): exact first-order hold for all six filters, into the spare buffer so
        # that a refused step changes nothing
        tmp = self._tmp
        S = self._S_next
        np.multiply(self._S, a, out=S)
        np.multiply(bp, self._U, out=tmp)
        S += tmp
        np.multiply(bn, Unew, out=tmp)
        S += tmp
        # eq (22): -f(t) M qd(0) decays with the filter's pole
        Md = self._Md * a
        # eq (32): tau_f_hat = M alpha qd - M beta f*qd + M d + Y_f theta_hat + k_f
        Yf = S[1:5]
        tau_f_hat = self._M_alpha * qd - self._M_beta * S[1] + Md + _dot4(Yf, theta) + S[5]
        # eq (25)
        e = S[0] - tau_f_hat
        abs_e = np.abs(e)
        t_el = t - self._t0
        # eq (30): the bound on |Y_f theta_tilde| where the uncertainty is given
        bound = self._B0 + _dot4(np.abs(Yf), self._W) if self._bounded else np.zeros(self.n)
        # eq (53) dead zone until t_c, then rho_c; eq (31) when fixed
        thr = rho_array(abs_e, t_el, self._eps, self._until, self._rho_c, bound)

        # eq (34): switching sigma, sigma0 (|theta|/M0 - 1) clipped to [0, sigma0]; 0 while |theta| <= M0
        norm2 = _dot4(theta, theta)
        if (norm2 > self._M0_sq).any():
            sig = self._sigma0 * (np.sqrt(norm2) / self._M0 - 1.0)
            np.maximum(sig, 0.0, out=sig)
            np.minimum(sig, self._sigma0, out=sig)
        else:
            sig = np.zeros(self.n)
        if not self._all_adapt:
            sig *= self._adapt
        # eq (33), gradient part, linearly implicit (see the per-sample step); none where there is no adaptation
        GY = np.multiply(self._Gd, Yf, out=self._GY) if self._G_diag else _matvec(self._G_rows, Yf)
        w = h * e / (1.0 + h * _dot4(Yf, GY))
        if not self._all_adapt:
            w *= self._adapt
        theta_new = np.multiply(GY, w, out=self._theta_next)
        theta_new += theta
        # eq (33), leakage part, implicit: theta <- (I + h sigma_s Gamma)^-1 theta
        if sig.any():
            hs = h * sig
            if self._G_diag:
                theta_new /= 1.0 + hs * self._Gd
            else:
                # V diag(1 / (1 + hs lambda)) V^T theta, summed in the per-sample form's order
                V = self._G_V
                c = _matvec(V.transpose(1, 0, 2), theta_new) / (1.0 + hs * self._G_lam)
                # only where sigma_s > 0: V V^T theta is theta only up to rounding
                theta_new[:] = np.where(sig > 0.0, _matvec(V, c), theta_new)
        # whatever the settings, the state stays finite: a step that would break it is refused
        # (one sum each in the usual case; per detector only to name the offender)
        if not (np.isfinite(float(e.sum())) and np.isfinite(float(theta_new.sum()))):
            bad = ~(np.isfinite(e) & np.isfinite(theta_new.sum(axis=0)))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise DetectorStateError(f"detector {k}: sample at t={float(t[k])!r} would make its state non-finite")

        self._S, self._S_next = S, self._S
        self.theta, self._theta_next = theta_new, theta
        self._Md = Md
        self._U, self._Unew = Unew, self._U
        self._t_prev = t.copy()
        self.n_samples += 1
        self.e = e
        self.bound = bound
        self.tau_f_hat = tau_f_hat
        self.threshold = thr
        fault: NDArray[np.bool_] = abs_e > thr
        self.fault = fault
        self.sigma_s = sig
        self.t_elapsed = t_el
        return fault

    def run(
        self,
        t: ArrayLike,
        qd: ArrayLike,
        tau_s: ArrayLike,
        tau_cmd: ArrayLike,
        *,
        outputs: Sequence[str] = ("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat"),
    ) -> dict[str, NDArray[np.float64]]:
        """Step through ``T`` samples per detector, arrays of shape ``(T, N)``.

        Args:
            outputs: which of ``e``, ``threshold``, ``fault``, ``tau_f``, ``tau_f_hat``, ``bound`` (each
                ``(T, N)``) and ``theta_hat`` (``(T, N, 4)``) to keep, one row per step.
        """
        cols = [np.asarray(x, dtype=np.float64) for x in (t, qd, tau_s, tau_cmd)]
        T = check_run_inputs(self.n, cols, outputs)
        out = {name: np.empty((T, self.n, 4) if name == "theta_hat" else (T, self.n)) for name in outputs}
        current: dict[str, Callable[[], F64]] = {
            "e": lambda: self.e,
            "threshold": lambda: self.threshold,
            "fault": lambda: self.fault.astype(np.float64),
            "tau_f": lambda: self._S[0],
            "tau_f_hat": lambda: self.tau_f_hat,
            "theta_hat": lambda: self.theta.T,
            "bound": lambda: self.bound,
        }
        taken = [(out[name], current[name]) for name in outputs]
        for k in range(T):
            self.step(cols[0][k], cols[1][k], cols[2][k], cols[3][k])
            for array, value in taken:
                array[k] = value()
        return out

    def _check(self, t: F64, qd: F64, tau_s: F64, tau_cmd: F64) -> None:
        check_step_shapes(self.n, t, qd, tau_s, tau_cmd)
        # fast path, one BLAS dot per signal: x.x is NaN or inf if any entry is, and x.x <= lim^2
        # bounds every |x| by lim; the intervals must be > 0 and finite. Anything else gets the
        # exact per-entry checks below
        lim2 = self._lim_min * self._lim_min
        if float(qd @ qd) <= lim2 and float(tau_s @ tau_s) <= lim2 and float(tau_cmd @ tau_cmd) <= lim2:
            if self.n_samples == 0:
                if np.isfinite(float(t @ t)):
                    return
            else:
                h = t - self._t_prev
                if float(h.min()) > 0.0 and float(h.max()) < np.inf:
                    return
        if not (
            np.isfinite(t).all() and np.isfinite(qd).all() and np.isfinite(tau_s).all() and np.isfinite(tau_cmd).all()
        ):
            raise NonFiniteSampleError("non-finite value in a batch sample")
        lim = self._lim
        if (np.abs(qd) > lim).any() or (np.abs(tau_s) > lim).any() or (np.abs(tau_cmd) > lim).any():
            raise SampleRangeError("batch sample value beyond max_abs_input")
        if self.n_samples and not (t > self._t_prev).all():
            bad = int(np.flatnonzero(~(t > self._t_prev))[0])
            raise SampleOrderError(f"detector {bad}: t={float(t[bad])!r} is not after {float(self._t_prev[bad])!r}")


def _dot4(a: F64, b: F64) -> F64:
    """Column-wise ``a[0] b[0] + a[1] b[1] + a[2] b[2] + a[3] b[3]`` of two (4, N) arrays, in one pass."""
    out: F64 = np.einsum("ij,ij->j", a, b)
    return out


def _matvec(A: F64, x: F64) -> F64:
    """``y[i] = A[i, 0] x[0] + A[i, 1] x[1] + A[i, 2] x[2] + A[i, 3] x[3]`` per detector, ``A`` (4, 4, N).

    Written out so the additions happen in the same order as the per-sample form's.
    """
    return np.stack([A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2] + A[i, 3] * x[3] for i in range(4)])
