"""The dashboard in a real browser (Debian's chromium, driven by Playwright) during a live ``mrr demo``.

The demo runs every service on loopback and starts its dashboard as the operator; the test starts a
second one as the ``dashboard`` user on the demo's router. It checks what a person would look at:
the module rows, a plot that moves, the third module coming and going, module 1 turning ERROR at the
fault with its event in the history, no reset button on the dashboard user's page (and its request
refused), and the operator's reset recorded. The operator's page is saved as a screenshot
(``dashboard.png`` in the test's folder; copied into ``$MRR_SCREENSHOTS`` when that is set).

``./run test`` installs Debian's chromium when it is missing and it can (root, apt-get), and then sets
``MRR_REQUIRE_BROWSER``: from there a browser that cannot be driven fails the test. Without a browser
(no root, no apt) the test skips and says why.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mrr_cli.processes import ProcessGroup, free_port, wait_for_port
from tests.integration.conftest import wait_until

pytestmark = pytest.mark.integration

CHROMIUM = os.environ.get("MRR_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
# the demo's timeline for the test [s of simulated time]
# (module 3's 10 s leave room for its agent's start on a loaded machine; the checks below read lasting signs; the
# 16 s after the fault hold the operator's reset, which needs the services up: on a loaded machine the checks
# before it took more than 10 s, and the page, rightly, had its buttons disabled once the demo stopped them)
PLUG_AT, UNPLUG_AT, FAULT_AT, DURATION = 4.0, 14.0, 18.0, 34.0


def _no_browser(why: str) -> None:
    """Skip, saying why; fail instead where a browser is required (``./run test`` sets it once it has one)."""
    if os.environ.get("MRR_REQUIRE_BROWSER"):
        pytest.fail(f"MRR_REQUIRE_BROWSER is set, but {why}")
    pytest.skip(why)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if CHROMIUM is None:
        _no_browser(
            "no chromium here: `./run test` installs Debian's chromium when it runs as root with apt-get; "
            "otherwise `apt-get install chromium` (or set MRR_CHROMIUM to a Chromium binary)"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _no_browser("playwright is not installed (it is in the test extra: pip install -e '.[test]')")
    # as root Chromium runs only without its sandbox
    args = ["--no-sandbox"] if os.geteuid() == 0 else []
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=args)
        try:
            yield b
        finally:
            b.close()


class Demo:
    """``mrr demo`` as a child process; its output read on a thread (the addresses come from it)."""

    def __init__(self, tmp: Path) -> None:
        argv = [
            sys.executable,
            "-m",
            "mrr_cli",
            "demo",
            "--duration",
            str(DURATION),
            "--plug-at",
            str(PLUG_AT),
            "--unplug-at",
            str(UNPLUG_AT),
            "--fault-at",
            str(FAULT_AT),
            "--logs",
            str(tmp),
        ]
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def find(self, pattern: str, timeout: float) -> re.Match[str]:
        def found() -> re.Match[str] | None:
            for line in list(self.lines):
                if m := re.search(pattern, line):
                    return m
            if self.proc.poll() is not None:
                raise AssertionError(f"the demo ended ({self.proc.returncode}):\n" + "\n".join(self.lines))
            return None

        match: re.Match[str] = wait_until(found, timeout, interval=0.1)
        return match

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, 15)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, 9)
                self.proc.wait(timeout=10)
        self._reader.join(timeout=5)


def test_the_dashboard_shows_the_live_demo_and_only_the_operator_resets(browser, tmp_path) -> None:
    demo = Demo(tmp_path)
    viewers = ProcessGroup(tmp_path)
    try:
        endpoint = demo.find(r"router on (tcp/127\.0\.0\.1:\d+)", 60).group(1)
        url = demo.find(r"dashboard on (http://127\.0\.0\.1:\d+/)", 60).group(1)
        # a second dashboard on the demo's router, as the dashboard user: it looks, it does not act
        port = free_port()
        viewers.mrr("viewer", "dashboard", "--connect", endpoint, "--port", str(port), "--role", "dashboard")
        wait_for_port(port, 30)

        op = browser.new_page(viewport={"width": 1400, "height": 1000})
        errors: list[str] = []
        op.on("pageerror", lambda exc: errors.append(str(exc)))
        op.goto(url)
        viewer = browser.new_page(viewport={"width": 1400, "height": 1000})
        viewer.on("pageerror", lambda exc: errors.append(str(exc)))
        viewer.goto(f"http://127.0.0.1:{port}/")

        # the chain: modules 1 and 2, present; the role shown
        for m in (1, 2):
            op.wait_for_selector(f'#modules tr[data-module="{m}"][data-present="true"]', timeout=40_000)
            op.wait_for_selector(f'#chain .link[data-module="{m}"]', timeout=5_000)
        assert op.inner_text("#role") == "as operator" and viewer.inner_text("#role") == "as dashboard"
        assert op.is_visible("#operator") and not viewer.is_visible("#operator")

        # a plot that updates: module 1's newest point moves on with the samples
        op.wait_for_selector('#plot-1[data-points]:not([data-points="0"])', timeout=20_000)
        first = float(op.get_attribute("#plot-1", "data-last-t") or "nan")
        time.sleep(1.5)
        later = float(op.get_attribute("#plot-1", "data-last-t") or "nan")
        assert later > first + 0.5, (first, later)
        assert int(op.get_attribute("#plot-1", "data-points") or 0) > 50
        assert op.locator("#plot-1 canvas").count() == 2  # e against the threshold, tau_f against tau_f_hat

        # the third module is plugged: its row and its plot appear; then it is unplugged: removed, not an error
        op.wait_for_selector('#events tr[data-kind="joined"][data-module="3"]', timeout=40_000)
        op.wait_for_selector('#modules tr[data-module="3"]', timeout=10_000)
        op.wait_for_selector('#plot-3[data-points]:not([data-points="0"])', timeout=20_000)
        op.wait_for_selector('#modules tr[data-module="3"][data-state="removed"]', timeout=40_000)
        assert op.get_attribute('#modules tr[data-module="3"]', "data-level") == "OK"
        assert op.inner_text('#modules tr[data-module="3"] td.agent') == "removed"
        op.wait_for_selector('#events tr[data-kind="removed"][data-module="3"]', timeout=10_000)

        # the fault: module 1 turns ERROR, its event is in the history (newest first), its diagnosis comes
        op.wait_for_selector('#modules tr[data-module="1"][data-level="ERROR"]', timeout=40_000)
        op.wait_for_selector('#events tr[data-kind="fault"][data-module="1"]', timeout=10_000)
        op.wait_for_selector('#events tr[data-kind="diagnosis"][data-module="1"]', timeout=20_000)
        # (the event comes on the live stream; the view with the diagnosis at the next health, within 0.5 s)
        op.wait_for_function(
            """() => document.querySelector('#modules tr[data-module="1"] td.diagnosis')
                       .textContent.startsWith('primary: ramp since')""",
            timeout=5_000,
        )
        assert op.inner_text("#overall") == "ERROR"
        # the events in sample time, as the plots: the fault's is its module's last sample when recorded, just
        # after its detection time; the wall clock on hover
        fault_row = '#events tr[data-kind="fault"][data-module="1"] td.t'
        detected = float(op.inner_text('#modules tr[data-module="1"] td.detected'))
        assert detected <= float(op.inner_text(fault_row)) < detected + 1.0
        assert "(wall clock)" in (op.get_attribute(fault_row, "title") or "")
        # the header's clock is the plots' right edge, drawn in the same update
        clock, edge = op.evaluate(
            """() => [document.getElementById('simtime').textContent,
                      Math.max(...[...document.querySelectorAll('#plots .plot')].map(p => Number(p.dataset.lastT)))]"""
        )
        assert clock == f"t = {edge:.2f} s", (clock, edge)
        seqs = [int(s) for s in op.locator("#events tbody tr").evaluate_all("rows => rows.map(r => r.dataset.seq)")]
        assert seqs == sorted(seqs, reverse=True) and len(seqs) >= 6

        # the dashboard user's page: the same ERROR, no reset button, and its request is refused
        viewer.wait_for_selector('#modules tr[data-module="1"][data-level="ERROR"]', timeout=10_000)
        assert viewer.locator("button.reset").count() == 0
        status = viewer.evaluate(
            """() => fetch('/api/reset', {method: 'POST', headers: {'Content-Type': 'application/json',
               'X-MRR-Request': '1'}, body: JSON.stringify({module: 1})}).then(r => r.status)"""
        )
        assert status == 403

        shot = tmp_path / "dashboard.png"
        op.screenshot(path=str(shot), full_page=True)
        if os.environ.get("MRR_SCREENSHOTS"):
            Path(os.environ["MRR_SCREENSHOTS"]).mkdir(parents=True, exist_ok=True)
            shutil.copy(shot, Path(os.environ["MRR_SCREENSHOTS"]) / "dashboard.png")
        assert shot.stat().st_size > 10_000

        # the operator's reset: a click, the agent's answer, the supervisor's reset event
        op.click('#modules tr[data-module="1"] button.reset')
        op.wait_for_selector('#action-result[data-ok="true"]', timeout=10_000)
        assert op.inner_text("#action-result") == "reset of module 1: done"
        op.wait_for_selector('#events tr[data-kind="reset"][data-module="1"]', timeout=10_000)
        viewer.wait_for_selector('#events tr[data-kind="reset"][data-module="1"]', timeout=10_000)
        assert errors == []

        demo.proc.wait(timeout=90)
        demo._reader.join(timeout=5)
        assert demo.proc.returncode == 0, "\n".join(demo.lines)
        assert any("detected on module 1, primary" in line for line in demo.lines), "\n".join(demo.lines)

        # the services are gone: the page says so, and the operator's buttons wait for the connection
        op.wait_for_selector('#connection[data-state="lost"]', timeout=20_000)
        for button in ("#inject", "#plug", "#unplug"):
            assert op.is_disabled(button), button
        assert all(op.locator("button.reset").evaluate_all("bs => bs.map(b => b.disabled)"))
        gone = tmp_path / "dashboard-disconnected.png"
        op.screenshot(path=str(gone), full_page=True)
        if os.environ.get("MRR_SCREENSHOTS"):
            shutil.copy(gone, Path(os.environ["MRR_SCREENSHOTS"]) / gone.name)
    finally:
        viewers.stop_all()
        demo.stop()
