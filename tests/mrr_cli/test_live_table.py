"""The demo's view: plain lines when piped, one table redrawn in place in a terminal."""

from __future__ import annotations

import io

import pytest

from mrr_cli.live_table import LiveView
from mrr_contract.wire import ModuleView, SupervisorHealth


def status(message: str = "fault flagged at t=29.088 s; diagnosis pending") -> SupervisorHealth:
    return SupervisorHealth(
        robot="paper_two_link",
        level=2,
        message=f"module 1: {message}",
        stamp=0.0,
        modules=[
            ModuleView(
                module=1,
                level=2,
                state="fault",
                message=message,
                present=True,
                expected=True,
                fault_latched=True,
                detection_time=29.088,
            ),
            ModuleView(
                module=3, level=0, state="removed", message="unplugged on purpose", present=False, expected=False
            ),
        ],
    )


def test_piped_the_view_is_a_line_a_second_and_each_faults_line_once(capsys: pytest.CaptureFixture[str]) -> None:
    view = LiveView(live=False)
    view.show(29.45, status())
    view.show(30.46, status())
    view.show(31.5, status("ramp since 28.992 s, zeta about -1.08 Nm (flagged at 29.088 s)"))
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "t= 29.45 s  ERROR | [1] ERROR fault      @29.088  [3] OK    removed   "
    assert lines[1] == "           module 1 ERROR fault flagged at t=29.088 s; diagnosis pending"
    assert lines[2].startswith("t= 30.46 s") and lines[3].startswith("t= 31.50 s")
    assert lines[4] == "           module 1 ERROR ramp since 28.992 s, zeta about -1.08 Nm (flagged at 29.088 s)"
    assert len(lines) == 5


def test_in_a_terminal_one_table_shows_levels_agents_and_what_is_known() -> None:
    from rich.console import Console

    view = LiveView(live=True)
    table = view._table(29.45, status())
    out = io.StringIO()
    Console(file=out, width=140, color_system=None).print(table)
    text = out.getvalue()
    assert "t =  29.45 s  ERROR  module 1: fault flagged" in text
    rows = [line for line in text.splitlines() if line.startswith("│")]
    assert "1 │ ERROR │ fault" in rows[0] and "present" in rows[0] and "29.088" in rows[0]
    assert "3 │ OK    │ removed │ removed" in rows[1] and "unplugged on purpose" in rows[1]


def test_an_agents_message_is_shown_as_it_is_never_read_as_markup() -> None:
    from rich.console import Console

    table = LiveView(live=True)._table(1.0, status("bias [/bold] [red]not a style[/red]"))
    out = io.StringIO()
    Console(file=out, width=200, color_system=None).print(table)
    assert "bias [/bold] [red]not a style[/red]" in out.getvalue()
