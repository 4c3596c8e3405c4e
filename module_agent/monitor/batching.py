"""Every residual, N to a message: one job of :class:`~module_agent.monitor.ModuleMonitor` (``--residual-batch N``).

Each accepted sample's residual joins the batch; the batch goes out (a :class:`~mrr_contract.wire.ResidualBatchMsg`)
when it holds N, and at once when a sample's flag differs from the sample's before, that sample last, so that a
flag is never late. :meth:`ResidualBatch.flush` sends what it holds (the agent's heartbeat, and its close): a
stream that stops leaves no residual behind for long.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mrr_contract.wire import RESIDUAL_BATCH_MAX, encode_residual_batch

__all__ = ["ResidualBatch"]


@dataclass
class ResidualBatch:
    """The residuals not yet sent, up to ``size`` (>= 2)."""

    size: int
    rows: list[tuple[Any, ...]] = field(default_factory=list)  # each encode_residual's arguments after the module
    last_flag: bool = False  # the flag of the last residual taken

    def __post_init__(self) -> None:
        if not 2 <= self.size <= RESIDUAL_BATCH_MAX:
            raise ValueError(f"residual_batch: {self.size}; a batch holds 2 to {RESIDUAL_BATCH_MAX} residuals")

    def offer(self, module: int, row: tuple[Any, ...]) -> bytes | None:
        """Take one sample's residual ``row`` (``t, seq, e, threshold, fault, tau_f, tau_f_hat, theta_hat``); the
        batch encoded when it is due (else ``None``)."""
        rows = self.rows
        rows.append(row)
        flag = row[4]
        if flag != self.last_flag:
            # a flag rising or falling is news: the batch goes out with it
            self.last_flag = flag
            return self.flush(module)
        return self.flush(module) if len(rows) >= self.size else None

    def flush(self, module: int) -> bytes | None:
        """What the batch holds, encoded (``None`` when empty); it starts again empty."""
        if not self.rows:
            return None
        out = encode_residual_batch(module, self.rows)
        self.rows = []
        return out
