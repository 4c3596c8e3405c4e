"""Plain parameter records for the detector core (no pydantic: the core imports only numpy).

The validated, user-facing configuration lives in ``mrr_contract.config``; the
module agent converts it into these records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .threshold import Threshold, ThresholdMode

__all__ = ["DetectorParams", "ModuleModel"]


@dataclass(frozen=True, slots=True)
class ModuleModel:
    """What a module's detector knows of its own actuator.

    Attributes:
        rotor_inertia: ``I_m`` [kg m^2].
        gear_ratio: ``gamma`` [-]; ``tau_s / gamma`` is the sensed torque on the rotor side.
        g1: load-dependence of the Coulomb friction, eq (6) [1/Nm].
        g2: load-dependence of the Coulomb friction, eq (6) [1/Nm^2].
    """

    rotor_inertia: float
    gear_ratio: float
    g1: float
    g2: float

    def __post_init__(self) -> None:
        _require(self.rotor_inertia > 0, "rotor_inertia must be > 0")
        _require(self.gear_ratio > 0, "gear_ratio must be > 0")
        _require(self.g1 >= 0 and self.g2 >= 0, "g1 and g2 must be >= 0")

    @property
    def M(self) -> float:
        """``M = I_m gamma`` of eq (12) [kg m^2]."""
        return self.rotor_inertia * self.gear_ratio


@dataclass(frozen=True, slots=True)
class DetectorParams:
    """Settings of one module's detector (paper Section III-IV).

    Attributes:
        theta_hat0: initial estimate ``(B, Fc, Fs, Ftau)`` of eq (33).
        alpha: filter gain of eq (19) [1/s].
        beta: filter pole of eq (19) [1/s].
        Gamma: adaptive gain of eq (33), symmetric positive definite 4x4 (row tuples).
        sigma0: switching sigma-modification gain of eq (34) [-].
        M0: switching sigma-modification bound of eq (34), above ``|theta|``.
        epsilon: dead-zone offset of eq (53) before ``t_c`` [Nm].
        t_c: convergence time of eq (53), measured from the detector's first sample [s].
        rho_c: threshold of eq (53) after ``t_c`` (or of eq (31) when ``threshold == "fixed"``) [Nm].
        threshold: ``"dead_zone"`` (eq (53)) or ``"fixed"`` (eq (31) with ``rho = rho_c``).
        max_abs_input: samples with any value beyond this magnitude are rejected; this
            keeps every intermediate finite (``qd^2`` and ``g(tau_s)`` cannot overflow).
        adaptation: adapt ``theta_hat`` by eq (33)-(34); off, the model stays at ``theta_hat0``
            (the baseline "fixed model", Gamma = 0).
        uncertainty: eq (30)'s bound: after ``t_c`` the threshold is ``rho_c + sum_j |Y_f,j|
            uncertainty |theta_hat0_j|``, the most ``|Y_f theta_tilde|`` can be when each parameter is
            within that fraction of ``theta_hat0`` (0: no bound, the paper's threshold).
        uncertainty_abs: eq (30)'s bound with each parameter's own half-width instead (``(dB, dFc, dFs, dFtau)``,
            their units; e.g. k standard errors of an identification), which replaces ``uncertainty``'s.
        bound_offset: a structural term added to the bound [Nm] (what the model's form misses, e.g. an
            identification's validation residual).
        derivative_cutoff: for eq (17)'s acceleration-based residual, the cutoff of the velocity's
            differentiation [rad/s] (not used by the paper's detector).
    """

    theta_hat0: tuple[float, float, float, float]
    alpha: float = 1.0
    beta: float = 10.0
    Gamma: tuple[tuple[float, ...], ...] = field(
        default=((3.5, 0.0, 0.0, 0.0), (0.0, 2.0, 0.0, 0.0), (0.0, 0.0, 2.25, 0.0), (0.0, 0.0, 0.0, 3.0))
    )
    sigma0: float = 0.1
    M0: float = 150.0
    epsilon: float = 1e-3
    t_c: float = 10.0
    rho_c: float = 1e-2
    threshold: ThresholdMode = "dead_zone"
    max_abs_input: float = 1e6
    adaptation: bool = True
    uncertainty: float = 0.0
    derivative_cutoff: float = 100.0
    uncertainty_abs: tuple[float, float, float, float] | None = None
    bound_offset: float = 0.0

    def __post_init__(self) -> None:
        _require(len(self.theta_hat0) == 4, "theta_hat0 must have 4 entries (B, Fc, Fs, Ftau)")
        _require(all(math.isfinite(v) for v in self.theta_hat0), "theta_hat0 must be finite")
        _require(self.alpha > 0 and self.beta > 0, "alpha and beta must be > 0")
        _require(self.sigma0 > 0 and self.M0 > 0, "sigma0 and M0 must be > 0")
        _require(self.epsilon > 0, "epsilon must be > 0")
        _require(self.t_c >= 0, "t_c must be >= 0")
        _require(self.rho_c > 0, "rho_c must be > 0")
        _require(self.threshold in ("dead_zone", "fixed"), "threshold must be 'dead_zone' or 'fixed'")
        _require(self.max_abs_input > 0, "max_abs_input must be > 0")
        _require(self.uncertainty >= 0, "uncertainty must be >= 0")
        _require(
            self.uncertainty_abs is None
            or (len(self.uncertainty_abs) == 4 and all(v >= 0 and math.isfinite(v) for v in self.uncertainty_abs)),
            "uncertainty_abs must be 4 finite values >= 0",
        )
        _require(self.bound_offset >= 0 and math.isfinite(self.bound_offset), "bound_offset must be finite and >= 0")
        _require(self.derivative_cutoff > 0, "derivative_cutoff must be > 0")
        G = np.asarray(self.Gamma, dtype=float)
        _require(G.shape == (4, 4), "Gamma must be 4x4")
        _require(bool(np.allclose(G, G.T, rtol=0.0, atol=1e-12)), "Gamma must be symmetric")
        _require(bool(np.all(np.linalg.eigvalsh(G) > 0)), "Gamma must be positive definite")

    @property
    def thresholds(self) -> Threshold:
        """The threshold rule of these settings, eq (53) or (31)."""
        return Threshold(self.threshold, self.epsilon, self.t_c, self.rho_c)

    @property
    def bounded(self) -> bool:
        """The threshold has eq (30)'s bound (a fraction, half-widths of their own, or a structural term)."""
        return self.uncertainty > 0.0 or self.uncertainty_abs is not None or self.bound_offset > 0.0

    @property
    def bound_weights(self) -> tuple[float, float, float, float]:
        """``uncertainty |theta_hat0_j|`` (or ``uncertainty_abs``): eq (30)'s bound is ``sum_j |Y_f,j|`` times these
        [Nm per regressor unit], plus ``bound_offset``."""
        if self.uncertainty_abs is not None:
            a0, a1, a2, a3 = (float(v) for v in self.uncertainty_abs)
            return (a0, a1, a2, a3)
        u = self.uncertainty
        w0, w1, w2, w3 = (u * abs(v) for v in self.theta_hat0)
        return (w0, w1, w2, w3)

    @property
    def Gamma_is_diagonal(self) -> bool:
        """True when ``Gamma`` has no off-diagonal entries (the paper's case; a faster path)."""
        G = np.asarray(self.Gamma, dtype=float)
        return bool(np.all(np.diag(np.diag(G)) == G))


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)
