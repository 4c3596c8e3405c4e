"""Which residuals a module publishes: every one, or one per ``every`` samples, a flag's change at once.

One job of :class:`~module_agent.monitor.ModuleMonitor` (``--residual-every N``): of each window of N accepted
samples the residual of largest ``|e|`` goes out, and a sample whose flag differs from the last one sent goes out
at once and starts a new window, so that a flag is never late.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mrr_contract.wire import encode_residual

from ..core import Detector

__all__ = ["ResidualThinning", "residual_row"]


@dataclass
class ResidualThinning:
    """One residual per ``every`` samples (1: every residual)."""

    every: int = 1
    window_n: int = 0  # the window's samples so far
    peak: float = -1.0  # their largest |e| (-1: none yet)
    best: tuple[Any, ...] | None = None  # encode_residual's arguments for that sample
    last_flag: bool = False  # the flag of the last residual sent (every > 1)

    def offer(self, module: int, det: Detector, t: float, seq: int, flag: bool) -> bytes | None:
        """The residual of the sample ``det`` just took, encoded, when one is due (else ``None``)."""
        if self.every == 1:
            return encode_residual(*_fields(module, det, t, seq, flag))
        if flag != self.last_flag:
            # a flag rising or falling is news: out now, and a new window from the next sample
            self.last_flag = flag
            self.window_n, self.peak, self.best = 0, -1.0, None
            return encode_residual(*_fields(module, det, t, seq, flag))
        a = abs(det.e)
        if a > self.peak:  # the fields taken only for a new peak: this runs on every sample
            self.peak = a
            self.best = _fields(module, det, t, seq, flag)
        self.window_n += 1
        if self.window_n < self.every or self.best is None:
            return None
        best = self.best
        self.window_n, self.peak, self.best = 0, -1.0, None
        return encode_residual(*best)


def residual_row(det: Detector, t: float, seq: int, flag: bool) -> tuple[Any, ...]:
    """The residual of the sample ``det`` just took, as :func:`~mrr_contract.wire.encode_residual` takes it after
    the module: a :class:`~module_agent.monitor.batching.ResidualBatch`'s row."""
    return (t, seq, det.e, det.threshold, flag, det.tau_f, det.tau_f_hat, det.theta_hat)


def _fields(module: int, det: Detector, t: float, seq: int, flag: bool) -> tuple[Any, ...]:
    """``encode_residual``'s arguments for the sample ``det`` just took."""
    return (module, *residual_row(det, t, seq, flag))
