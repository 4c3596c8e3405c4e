"""The thresholds of eq (31) and (53), shared by every detector and the tools that score them.

A residual ``e`` [Nm] is flagged when ``|e| > rho``:

- eq (53), the dead zone: ``rho = |e| + epsilon`` until the convergence time ``t_c`` (so nothing
  is flagged while the estimate converges), then ``rho = rho_c``;
- eq (31), fixed: ``rho = rho_c`` from the first sample.

Both are one formula, ``rho = |e| + epsilon`` while ``t <= until`` else ``b + rho_c``, with
``until = t_c`` for the dead zone and ``-inf`` for the fixed threshold; ``t`` is the time since
the detector's first sample [s]. ``b >= 0`` is what a detector knows it cannot explain from its own
signals at that sample (eq (30)'s bound on ``|Y_f theta_tilde|``; 0 for the paper's scheme), so a
calibration sets ``rho_c`` on ``|e| - b``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["Threshold", "ThresholdMode", "rho_array"]

ThresholdMode = Literal["dead_zone", "fixed"]


@dataclass(frozen=True, slots=True)
class Threshold:
    """``rho(t)`` of eq (53) or (31).

    Attributes:
        mode: ``"dead_zone"`` (eq (53)) or ``"fixed"`` (eq (31)).
        epsilon: dead-zone offset before ``t_c`` [Nm].
        t_c: convergence time, from the detector's first sample [s] (unused when fixed).
        rho_c: threshold after ``t_c`` (or from the start, when fixed) [Nm].
    """

    mode: ThresholdMode
    epsilon: float
    t_c: float
    rho_c: float
    until: float = field(init=False)
    """The time [s] up to which the dead zone tracks ``|e|``: ``t_c``, or ``-inf`` when fixed."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "until", self.t_c if self.mode == "dead_zone" else -math.inf)

    @property
    def initial(self) -> float:
        """``rho`` before any sample [Nm]."""
        return self.epsilon if self.mode == "dead_zone" else self.rho_c

    @property
    def monitoring_from(self) -> float:
        """Time since the first sample [s] from which ``rho`` is ``rho_c``: ``t_c``, or 0 when fixed."""
        return self.t_c if self.mode == "dead_zone" else 0.0

    def rho(self, abs_e: float, t_elapsed: float, bound: float = 0.0) -> float:
        """``rho`` [Nm] at ``|e| = abs_e`` [Nm], ``t_elapsed`` [s] after the first sample, with ``bound`` [Nm]."""
        # eq (53): |e| + eps until t_c, then rho_c; eq (31): rho_c (plus eq (30)'s bound where there is one)
        return abs_e + self.epsilon if t_elapsed <= self.until else self.rho_c + bound

    def converging(self, t_elapsed: float, n_samples: int) -> bool:
        """Whether the dead zone still tracks ``|e|`` (no sample yet, or ``t <= t_c``)."""
        return self.mode == "dead_zone" and (n_samples == 0 or t_elapsed <= self.t_c)


def rho_array(
    abs_e: NDArray[np.float64],
    t_elapsed: NDArray[np.float64],
    epsilon: NDArray[np.float64],
    until: NDArray[np.float64],
    rho_c: NDArray[np.float64],
    bound: NDArray[np.float64] | float = 0.0,
) -> NDArray[np.float64]:
    """:meth:`Threshold.rho` elementwise, each entry with its own ``epsilon``, ``until``, ``rho_c``, ``bound``."""
    # eq (53) / (31), as in Threshold.rho
    out: NDArray[np.float64] = np.where(t_elapsed <= until, abs_e + epsilon, rho_c + bound)
    return out
