"""Multi-process fixtures: real `mrr` processes and real Zenoh sessions on 127.0.0.1.

Each test gets a free port and its own router; multicast scouting is off and every
endpoint explicit; processes start with subprocess in their own process group and are
all terminated (then killed) at the end; test-side sessions are always closed.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from mrr_cli.processes import ProcessGroup, free_port, wait_for_port
from mrr_contract.client import AgentClient, NoAnswerError, SupervisorClient
from mrr_contract.wire import AgentStatus, HealthMsg


def wait_until(predicate: Callable[[], Any], timeout: float, interval: float = 0.05) -> Any:
    """Poll ``predicate`` until it returns something truthy; fail after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    last: Any = None
    while time.monotonic() < deadline:
        last = predicate()
        if last:
            return last
        time.sleep(interval)
    raise AssertionError(f"condition not met within {timeout} s (last value: {last!r})")


class Services:
    """Starts and stops `mrr` processes against one router on a free port."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.group = ProcessGroup(tmp)
        self.sessions: list[zenoh.Session] = []
        self._asker: tuple[str, zenoh.Session] | None = None
        self.client_args: list[str] = []  # added to every cli() call, e.g. ["--config", "dashboard.json5"]

    @property
    def procs(self) -> dict[str, subprocess.Popen[bytes]]:
        return self.group.procs

    def session_config(self, config: Path | None = None) -> zenoh.Config:
        """The ``zenoh.Config`` of a test session: bare, or a client file's (its user, password, certificates)."""
        from mrr_contract.zenoh_session import client_config

        return client_config(self.endpoint, config)

    def session(self, config: Path | None = None) -> zenoh.Session:
        """A Zenoh session of the test itself (a third-party client), closed by :meth:`stop_all`."""
        s = zenoh.open(self.session_config(config))
        self.sessions.append(s)
        return s

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """``mrr ARGS`` in its own process group, cleaned up as a whole."""
        return self.group.mrr(name, *args)

    def router(self, *extra: str) -> None:
        self.start("router", "router", "--listen", self.endpoint, *extra)
        # listening: clients (which need a router at open) can start
        wait_for_port(self.port, 15)

    def agent(self, module: int, *extra: str) -> subprocess.Popen[bytes]:
        return self.start(f"agent{module}", "agent", "--module", str(module), "--connect", self.endpoint, *extra)

    def supervisor(self, *extra: str) -> subprocess.Popen[bytes]:
        return self.start(
            "supervisor",
            "supervisor",
            "--connect",
            self.endpoint,
            "--events-file",
            str(self.tmp / "events.jsonl"),
            *extra,
        )

    def tail(self, *names: str, chars: int = 3000) -> str:
        """The last ``chars`` of each named process's log, headed by its name: for a failing assertion's message."""
        parts = []
        for name in names:
            path = self.tmp / f"{name}.log"
            text = path.read_text(errors="replace")[-chars:] if path.exists() else "(no log)"
            parts.append(f"--- {name}.log ---\n{text}")
        return "\n".join(parts)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        self.group.stop(name, sig)

    def cli(self, *args: str) -> subprocess.CompletedProcess[str]:
        """``mrr ARGS --connect <the router>`` (add ``--config FILE`` to ARGS for a secured router)."""
        return subprocess.run(
            [sys.executable, "-m", "mrr_cli", *args, *self.client_args, "--connect", self.endpoint],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )

    def status(self) -> dict[str, Any] | None:
        out = self.cli("status", "--json", "--timeout", "2")
        return json.loads(out.stdout) if out.returncode == 0 else None

    def _asking_session(self) -> zenoh.Session:
        """A test session of this router's for queries, opened once (again after the router moved)."""
        if self._asker is None or self._asker[0] != self.endpoint:
            self._asker = (self.endpoint, self.session())
        return self._asker[1]

    def agents(self, via: zenoh.Session | None = None) -> AgentClient:
        """The agents' client over ``via`` (default: :meth:`_asking_session`)."""
        return AgentClient(via if via is not None else self._asking_session(), timeout=2.0)

    def view(self) -> dict[str, Any] | None:
        """The supervisor's health as ``mrr status --json`` gives it, asked over the test's own session: no process
        to start, so a check of how soon something shows measures the services, not a CLI's start-up."""
        try:
            return SupervisorClient(self._asking_session(), timeout=2.0).health().model_dump(mode="json")
        except NoAnswerError:
            return None

    def agent_status(self, module: int, via: zenoh.Session | None = None) -> AgentStatus | None:
        """Agent ``module``'s status, or ``None`` if it did not answer."""
        try:
            return self.agents(via).status(module)
        except NoAnswerError:
            return None

    def agent_health(self, module: int, via: zenoh.Session | None = None) -> HealthMsg | None:
        """Agent ``module``'s health from its status reply, or ``None``."""
        status = self.agent_status(module, via)
        return status.health if status is not None else None

    def events(self) -> list[dict[str, Any]]:
        out = self.cli("events", "--json", "--timeout", "2")
        return json.loads(out.stdout) if out.returncode == 0 else []

    def stop_all(self) -> None:
        for s in self.sessions:
            s.close()
        self.sessions.clear()
        self._asker = None
        self.group.stop_all()


@pytest.fixture
def services(tmp_path: Path) -> Iterator[Services]:
    s = Services(tmp_path)
    try:
        yield s
    finally:
        s.stop_all()


def module_view(status: dict[str, Any] | None, module: int) -> dict[str, Any] | None:
    if not status:
        return None
    return next((m for m in status["modules"] if m["module"] == module), None)
