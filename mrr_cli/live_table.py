"""The demo's view of the supervisor: one table redrawn in place in a terminal (rich), a line a second otherwise.

In a terminal the table shows each module's level, state, agent, detection time and what is known
of its fault (role and diagnosis), under a title with the simulated time and the overall level;
other lines print above it. Piped or captured (tests, CI, ``| tee``), the view is the plain lines
of before: the overall line once a second and each latched fault's line when it says something new.
"""

from __future__ import annotations

import sys
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:
    from rich.live import Live
    from rich.table import Table

    from mrr_contract.wire import SupervisorHealth

__all__ = ["LiveView"]

STYLES = {"OK": "bold green", "WARN": "bold yellow", "ERROR": "bold red", "STALE": "bold bright_black"}


def _agent(present: bool, expected: bool, state: str) -> str:
    if state == "removed":
        return "removed"
    if present:
        return "present"
    return "missing" if expected else "gone"


class LiveView:
    """What the demo shows of the supervisor's view; ``live`` redraws one table in place (rich)."""

    def __init__(self, live: bool) -> None:
        self.live = live
        self._live: Live | None = None
        self._shown: dict[int, str] = {}

    def line(self, message: str, stream: IO[str] | None = None) -> None:
        """A line of text; above the table while it is shown."""
        if self._live is not None and stream in (None, sys.stdout):
            self._live.console.print(message, markup=False, highlight=False)
        else:
            print(message, file=stream or sys.stdout, flush=True)

    def show(self, t: float, status: SupervisorHealth) -> None:
        """The supervisor's view at simulated time ``t`` [s]."""
        from mrr_contract.wire import Level

        if not self.live:
            cells = "  ".join(
                f"[{v.module}] {Level(v.level).name:5s} {v.state:10s}"
                + (f" @{v.detection_time:.3f}" if v.detection_time else "")
                for v in status.modules
            )
            print(f"t={t:6.2f} s  {Level(status.level).name:5s} | {cells}", flush=True)
            for v in status.modules:
                # each latched fault's line, when it says something new (its diagnosis, its role)
                text = f"module {v.module} {Level(v.level).name} {v.message}"
                if v.fault_latched and self._shown.get(v.module) != text:
                    self._shown[v.module] = text
                    print(f"           {text}", flush=True)
            return
        table = self._table(t, status)
        if self._live is None:
            from rich.live import Live

            self._live = Live(table, refresh_per_second=4, transient=False)
            self._live.start()
        else:
            self._live.update(table)

    def _table(self, t: float, status: SupervisorHealth) -> Table:
        from rich.table import Table
        from rich.text import Text

        from mrr_contract.wire import Level

        overall = Level(status.level).name
        table = Table(
            title=Text.assemble(f"t = {t:6.2f} s  ", (overall, STYLES[overall]), f"  {status.message}"),
            title_justify="left",
            expand=True,
        )
        for name, kw in (
            ("module", {"justify": "right"}),
            ("level", {}),
            ("state", {}),
            ("agent", {}),
            ("detected at [s]", {"justify": "right"}),
            ("what is known", {"ratio": 1, "overflow": "fold"}),
        ):
            table.add_column(name, **kw)
        for v in status.modules:
            level = Level(v.level).name
            # the agents' words as text, never as rich markup (a "[/x]" in a message would raise)
            table.add_row(
                str(v.module),
                Text(level, style=STYLES[level]),
                Text(v.state),
                _agent(v.present, v.expected, v.state),
                f"{v.detection_time:.3f}" if v.detection_time is not None else "-",
                Text(v.message),
            )
        return table

    def stop(self) -> None:
        """Leave the last table on screen; lines print plainly from now on."""
        if self._live is not None:
            self._live.stop()
            self._live = None
