"""Multi-process fixtures: real `mrr` processes and real Zenoh sessions on 127.0.0.1.

Each test gets a free port and its own router; multicast scouting is off and every
endpoint explicit; processes start with subprocess in their own process group and are
all terminated (then killed) at the end; test-side sessions are always closed.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.sessions: list[Any] = []

    def session(self) -> Any:
        """A bare Zenoh session of the test itself (a third-party publisher), closed by :meth:`stop_all`."""
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        s = zenoh.open(conf)
        self.sessions.append(s)
        return s

    def start(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        log = open(self.tmp / f"{name}.log", "ab")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(
            [sys.executable, "-m", "mrr_cli", *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own process group, cleaned up as a whole
        )
        self.procs[name] = proc
        return proc

    def router(self) -> None:
        self.start("router", "router", "--listen", self.endpoint)

        # listening: clients (which need a router at open) can start
        def up() -> bool:
            with socket.socket() as s:
                s.settimeout(0.2)
                return s.connect_ex(("127.0.0.1", self.port)) == 0

        wait_until(up, 15)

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

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        proc = self.procs.pop(name)
        os.killpg(proc.pid, sig)
        proc.wait(timeout=10)

    def cli(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "mrr_cli", *args, "--connect", self.endpoint],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )

    def status(self) -> dict[str, Any] | None:
        out = self.cli("status", "--json", "--timeout", "2")
        return json.loads(out.stdout) if out.returncode == 0 else None

    def events(self) -> list[dict[str, Any]]:
        out = self.cli("events", "--json", "--timeout", "2")
        return json.loads(out.stdout) if out.returncode == 0 else []

    def stop_all(self) -> None:
        for s in self.sessions:
            s.close()
        self.sessions.clear()
        for proc in self.procs.values():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        self.procs.clear()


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
