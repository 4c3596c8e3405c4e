"""Vectorized form of :class:`~module_agent.core.detector.FaultDetector`.

:class:`BatchFaultDetector` steps ``N`` independent detectors at once, one sample
each per step, with numpy arrays of shape ``(N,)``. Each detector has its own module
model and settings. The arithmetic is that of the per-sample step (same equations,
same discretization, see :mod:`module_agent.core.detector`); a test holds the two
forms to 1e-12.

State layout: the seven first-order filters of eq (18), (22), (23), (32) are the rows
of one ``(7, N)`` array so that the exact first-order-hold update is three array
operations for all of them:

    row 0: tau_f = f * tau_cmd                       (input tau_cmd)
    row 1: z, dz/dt = -beta z - alpha beta qd        (input -beta qd)
    rows 2-5: Y_f = f * Y                            (input Y, eq (11))
    row 6: k_f = f * (tau_s/gamma + Phi sat(qd))     (eq (9), (32))
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrr_contract.errors import NonFiniteSampleError, SampleOrderError, SampleRangeError

from .filters import foh_coefficients_array
from .params import DetectorParams, ModuleModel

__all__ = ["BatchFaultDetector"]

F64 = NDArray[np.float64]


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
        n = len(models)
        if n == 0:
            raise ValueError("at least one detector is needed")
        plist = [params] * n if isinstance(params, DetectorParams) else list(params)
        if len(plist) != n:
            raise ValueError(f"{len(plist)} parameter sets for {n} models")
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
        self._eps = col([p.epsilon for p in plist])
        self._t_c = col([p.t_c for p in plist])
        self._rho_c = col([p.rho_c for p in plist])
        self._dead = np.array([p.threshold == "dead_zone" for p in plist])
        self._lim = col([p.max_abs_input for p in plist])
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
        self._S = np.zeros((7, n))
        self._U = np.zeros((7, n))
        self._Unew = np.zeros((7, n))
        self.reset()

    def reset(self) -> None:
        """Forget all samples; every ``theta_hat`` returns to its ``theta_hat(0)``."""
        n = self.n
        self.theta = self._theta0.copy()  # (4, N)
        self._S[:] = 0.0
        self._U[:] = 0.0
        self._t0 = np.full(n, np.nan)
        self._t_prev = np.full(n, np.nan)
        self.n_samples = 0
        self.e = np.zeros(n)
        self.threshold = np.where(self._dead, self._eps, self._rho_c)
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
        return self._S[2:6].T.copy()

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
        E = np.exp(-theta[3] * q2)
        # eq (11): inputs Y = [qd, g(tau_s) sat, Psi, -Fs_hat qd^2 Psi], Psi = exp(-Ftau_hat qd^2) sat
        Psi = E * s
        Unew[0] = tau_cmd
        np.multiply(-self._beta, qd, out=Unew[1])
        Unew[2] = qd
        Unew[3] = (1.0 + self._g1 * a_s + self._g2 * a_s * a_s) * s
        Unew[4] = Psi
        Unew[5] = -theta[2] * q2 * Psi
        # eq (9), (32): tau_s/gamma + Phi sat(qd), Phi = Fs_hat Ftau_hat qd^2 exp(-Ftau_hat qd^2)
        Unew[6] = tau_s * self._inv_gamma + theta[2] * theta[3] * q2 * E * s

        S = self._S
        if self.n_samples == 0:
            self._t0 = t.copy()
            S[:] = 0.0
            # eq (22): z(0) = -alpha qd(0) carries the -f(t) M qd(0) term
            S[1] = -self._alpha * qd
            self._U, self._Unew = Unew, self._U
            self._t_prev = t.copy()
            self.n_samples = 1
            self.e = np.zeros(self.n)
            self.tau_f_hat = np.zeros(self.n)
            self.threshold = np.where(self._dead, self._eps, self._rho_c)
            self.fault = np.zeros(self.n, dtype=bool)
            self.sigma_s = np.zeros(self.n)
            self.t_elapsed = np.zeros(self.n)
            first: NDArray[np.bool_] = self.fault.copy()
            return first

        h = t - self._t_prev
        a, bp, bn = foh_coefficients_array(self._alpha, self._beta, h)
        # eq (18), (22), (23), (32): exact first-order hold for all seven filters
        S *= a
        S += bp * self._U
        S += bn * Unew
        # eq (32): tau_f_hat = M (z + alpha qd) + Y_f theta_hat + k_f
        Yf = S[2:6]
        tau_f_hat = self._M * (S[1] + self._alpha * qd) + (Yf * theta).sum(axis=0) + S[6]
        # eq (25)
        e = S[0] - tau_f_hat
        abs_e = np.abs(e)
        t_el = t - self._t0
        # eq (53) dead zone until t_c, then rho_c; eq (31) when fixed
        thr = np.where(self._dead & (t_el <= self._t_c), abs_e + self._eps, self._rho_c)

        # eq (34): switching sigma
        norm = np.sqrt((theta * theta).sum(axis=0))
        sig = np.clip(self._sigma0 * (norm / self._M0 - 1.0), 0.0, self._sigma0)
        # eq (33), gradient part, linearly implicit (see the per-sample step)
        GY = self._Gd * Yf if self._G_diag else _matvec(self._G_rows, Yf)
        w = h * e / (1.0 + h * (Yf * GY).sum(axis=0))
        theta += GY * w
        # eq (33), leakage part, implicit: theta <- (I + h sigma_s Gamma)^-1 theta
        if sig.any():
            hs = h * sig
            if self._G_diag:
                theta /= 1.0 + hs * self._Gd
            else:
                # V diag(1 / (1 + hs lambda)) V^T theta, summed in the per-sample form's order
                V = self._G_V
                c = _matvec(V.transpose(1, 0, 2), theta) / (1.0 + hs * self._G_lam)
                # only where sigma_s > 0: V V^T theta is theta only up to rounding
                theta[:] = np.where(sig > 0.0, _matvec(V, c), theta)

        self._U, self._Unew = Unew, self._U
        self._t_prev = t.copy()
        self.n_samples += 1
        self.e = e
        self.tau_f_hat = tau_f_hat
        self.threshold = thr
        fault: NDArray[np.bool_] = abs_e > thr
        self.fault = fault
        self.sigma_s = sig
        self.t_elapsed = t_el
        return fault

    def run(self, t: ArrayLike, qd: ArrayLike, tau_s: ArrayLike, tau_cmd: ArrayLike) -> dict[str, NDArray[np.float64]]:
        """Step through ``T`` samples per detector, arrays of shape ``(T, N)``.

        Returns:
            ``e``, ``threshold``, ``fault``, ``tau_f``, ``tau_f_hat`` of shape ``(T, N)``
            and ``theta_hat`` of shape ``(T, N, 4)``, one row per step.
        """
        cols = [np.asarray(x, dtype=np.float64) for x in (t, qd, tau_s, tau_cmd)]
        T = cols[0].shape[0]
        if any(c.shape != (T, self.n) for c in cols):
            raise ValueError(f"run() needs four arrays of shape (T, {self.n})")
        out: dict[str, NDArray[np.float64]] = {
            name: np.empty((T, self.n)) for name in ("e", "threshold", "fault", "tau_f", "tau_f_hat")
        }
        out["theta_hat"] = np.empty((T, self.n, 4))
        for k in range(T):
            self.step(cols[0][k], cols[1][k], cols[2][k], cols[3][k])
            out["e"][k] = self.e
            out["threshold"][k] = self.threshold
            out["fault"][k] = self.fault
            out["tau_f"][k] = self._S[0]
            out["tau_f_hat"][k] = self.tau_f_hat
            out["theta_hat"][k] = self.theta.T
        return out

    def _check(self, t: F64, qd: F64, tau_s: F64, tau_cmd: F64) -> None:
        n = self.n
        for name, x in (("t", t), ("qd", qd), ("tau_s", tau_s), ("tau_cmd", tau_cmd)):
            if x.shape != (n,):
                raise ValueError(f"{name} has shape {x.shape}, expected ({n},)")
        if not (
            np.isfinite(t).all() and np.isfinite(qd).all() and np.isfinite(tau_s).all() and np.isfinite(tau_cmd).all()
        ):
            raise NonFiniteSampleError("non-finite value in a batch sample")
        lim = self._lim
        if (np.abs(qd) > lim).any() or (np.abs(tau_s) > lim).any() or (np.abs(tau_cmd) > lim).any():
            raise SampleRangeError("batch sample value beyond max_abs_input")
        if self.n_samples and not (t > self._t_prev).all():
            bad = int(np.flatnonzero(~(t > self._t_prev))[0])
            raise SampleOrderError(f"detector {bad}: t={t[bad]!r} is not after {self._t_prev[bad]!r}")


def _matvec(A: F64, x: F64) -> F64:
    """``y[i] = A[i, 0] x[0] + A[i, 1] x[1] + A[i, 2] x[2] + A[i, 3] x[3]`` per detector, ``A`` (4, 4, N).

    Written out so the additions happen in the same order as the per-sample form's.
    """
    return np.stack([A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2] + A[i, 3] * x[3] for i in range(4)])
