"""Service processes on loopback: free ports, waiting for a listener, a group of child processes.

Shared by ``mrr demo``, the multi-process tests and the benchmarks. Each child runs in its own
process group (``start_new_session``), its output in ``<logdir>/<name>.log``, so a whole group is
signalled and cleaned up together; stopping is SIGTERM, then SIGKILL after a grace period.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO

__all__ = ["ProcessGroup", "free_port", "port_free", "port_open", "wait_for_port"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_free(port: int) -> bool:
    """Whether a listener could bind 127.0.0.1:``port`` now (address reuse on, as a router binds)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def port_open(port: int) -> bool:
    """Whether something listens on 127.0.0.1:``port``."""
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_for_port(port: int, timeout: float) -> None:
    """Return once 127.0.0.1:``port`` accepts connections; ``TimeoutError`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not port_open(port):
        if time.monotonic() > deadline:
            raise TimeoutError(f"nothing listened on port {port} within {timeout:g} s")
        time.sleep(0.1)


class ProcessGroup:
    """Named child processes, each in its own process group, logging to ``logdir/<name>.log``."""

    def __init__(self, logdir: Path, grace: float = 5.0) -> None:
        self.logdir = logdir
        self.grace = grace
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, IO[bytes]] = {}

    def start(self, name: str, *argv: str) -> subprocess.Popen[bytes]:
        """Start ``argv`` as ``name``."""
        log = open(self.logdir / f"{name}.log", "ab")  # noqa: SIM115 - closed when the process is stopped
        proc = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs[name], self._logs[name] = proc, log
        return proc

    def mrr(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """Start ``mrr ARGS`` (this interpreter's) as ``name``."""
        return self.start(name, sys.executable, "-m", "mrr_cli", *args)

    def send(self, name: str, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.procs[name].pid, sig)

    def _reap(self, name: str) -> None:
        proc = self.procs.pop(name)
        try:
            proc.wait(timeout=self.grace)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=self.grace)
        self._logs.pop(name).close()

    def stop(self, name: str, sig: int = signal.SIGTERM) -> None:
        """Signal ``name``'s group (SIGTERM by default, SIGKILL after the grace period) and wait for it."""
        if name in self.procs:
            self.send(name, sig)
            self._reap(name)

    def stop_many(self, names: Iterable[str]) -> None:
        """Signal all of ``names`` (SIGTERM) together, then wait for each (SIGKILL after the grace period)."""
        names = [n for n in names if n in self.procs]
        for n in names:
            self.send(n, signal.SIGTERM)
        for n in names:
            self._reap(n)

    def stop_all(self, rank: Callable[[str], int] = lambda _name: 0) -> None:
        """Stop every process, lowest ``rank`` first; each rank's processes are signalled together."""
        for level in sorted({rank(n) for n in self.procs}):
            self.stop_many([n for n in self.procs if rank(n) == level])

    def exited(self) -> list[str]:
        """Processes that ended on their own."""
        return [name for name, p in self.procs.items() if p.poll() is not None]
