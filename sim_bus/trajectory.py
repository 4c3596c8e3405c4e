"""Desired joint motions: sums of sines, ``q(t) = offset + sum_k A_k sin(w_k t + phi_k)``.

One class for the live controllers (Python floats, one instant at a time) and the
prescribed-motion generator (numpy arrays, a whole run at once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrr_contract.scenario import TrajectoryConfig

__all__ = ["DEFAULT_TRAJECTORIES", "SineTrajectory", "default_trajectory"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SineTrajectory:
    """``q(t) = offset + sum_k A_k sin(w_k t + phi_k)`` [rad].

    Attributes:
        amplitudes: ``A_k`` [rad].
        frequencies: ``w_k`` [rad/s].
        phases: ``phi_k`` [rad].
        offset: [rad].
    """

    amplitudes: tuple[float, ...]
    frequencies: tuple[float, ...]
    phases: tuple[float, ...]
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not len(self.amplitudes) == len(self.frequencies) == len(self.phases):
            raise ValueError("amplitudes, frequencies and phases must have the same length")

    @classmethod
    def from_config(cls, cfg: TrajectoryConfig) -> SineTrajectory:
        """A scenario's trajectory (phases default to zeros)."""
        phases = cfg.phases or [0.0] * len(cfg.amplitudes)
        return cls(tuple(cfg.amplitudes), tuple(cfg.frequencies), tuple(phases), cfg.offset)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """``(q, qd, qdd)`` at one time ``t`` [s], on Python floats."""
        q, qd, qdd = self.offset, 0.0, 0.0
        for A, w, p in zip(self.amplitudes, self.frequencies, self.phases, strict=True):
            s, c = math.sin(w * t + p), math.cos(w * t + p)
            q += A * s
            qd += A * w * c
            qdd -= A * w * w * s
        return q, qd, qdd

    def evaluate(self, t: F64) -> tuple[F64, F64, F64]:
        """``(q, qd, qdd)`` at times ``t`` [s], arrays."""
        q = np.full_like(t, self.offset)
        qd = np.zeros_like(t)
        qdd = np.zeros_like(t)
        for A, w, p in zip(self.amplitudes, self.frequencies, self.phases, strict=True):
            s, c = np.sin(w * t + p), np.cos(w * t + p)
            q += A * s
            qd += A * w * c
            qdd -= A * w * w * s
        return q, qd, qdd


# the built-in desired motions, module i takes entry (i - 1) mod 3: |qd_d| up to ~2.5 rad/s
DEFAULT_TRAJECTORIES = (
    SineTrajectory((0.8, 0.3, 0.1), (1.3, 3.1, 7.0), (0.0, 1.0, 2.0)),
    SineTrajectory((0.7, 0.35, 0.08), (1.7, 3.7, 8.3), (0.5, 2.2, 0.3)),
    SineTrajectory((0.6, 0.3, 0.1), (1.1, 2.9, 6.1), (1.5, 0.4, 2.7)),
)


def default_trajectory(module_id: int) -> SineTrajectory:
    """The built-in desired motion of a module with no trajectory in its scenario."""
    return DEFAULT_TRAJECTORIES[(module_id - 1) % len(DEFAULT_TRAJECTORIES)]
