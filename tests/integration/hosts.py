"""Two hosts on one machine: network namespaces joined by a link that delays, drops and cuts.

A robot host and an operator host, each a network namespace of its own (``ip netns``) with its own loopback. This
machine's kernel has no ``sch_netem`` (``tc qdisc add ... netem`` says "Specified qdisc kind is unknown"), so the
link between them is netem's job done in user space: a TUN device in each namespace, point to point, and a thread
of the test that moves every IP packet from one to the other after ``delay``, drops a share ``loss`` of them, and
drops them all while ``partitioned``. TCP between the hosts sees what it would see on a lossy WAN: its own
retransmissions and timeouts. Traffic stays inside the two namespaces (and the test's own process).

A host's wall clock may be off the machine's (``clock_offset``): its processes run with ``clockshift.c``
preloaded, compiled here with gcc (faketime would do the same, but its timed waits hang Python's threads on this
machine).

Needs root (namespaces, TUN), ``ip`` and, for a clock offset, gcc; :func:`unavailable` says what is missing, for
a skip.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import heapq
import os
import random
import select
import shutil
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

from mrr_cli.processes import ProcessGroup

__all__ = ["INTERFACE", "Host", "TunLink", "TwoHosts", "unavailable"]

_CLONE_NEWNET = 0x40000000
_TUNSETIFF = 0x400454CA
_IFF_TUN, _IFF_NO_PI = 0x0001, 0x1000


SHIM = Path(__file__).with_name("clockshift.c")
INTERFACE = "mrrlink"  # each host's end of the link


def unavailable(clock_offset: bool = False) -> str | None:
    """Why two hosts (with a clock offset) cannot be made here (``None``: they can)."""
    if clock_offset and shutil.which("gcc") is None:
        return "no gcc to build the clock shift for the robot host's clock"
    if os.geteuid() != 0:
        return "network namespaces and TUN devices need root (CI runs as root)"
    if shutil.which("ip") is None:
        return "no `ip` (iproute2)"
    if not os.path.exists("/dev/net/tun"):
        return "no /dev/net/tun"
    probe = f"mrr-probe-{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, check=False)
    if made.returncode != 0:
        return f"`ip netns add` refused: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, check=False)
    return None


def _ip(*args: str, ns: str | None = None) -> None:
    argv = ["ip", *(["netns", "exec", ns, "ip"] if ns else []), *args]
    out = subprocess.run(argv, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {out.stderr.strip()}")


def _tun_in(ns: str, name: str) -> int:
    """A TUN device ``name`` made inside namespace ``ns`` (from a thread that enters it), its file descriptor."""
    fds: list[int] = []
    errors: list[BaseException] = []

    def enter_and_open() -> None:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            nsfd = os.open(f"/var/run/netns/{ns}", os.O_RDONLY)
            try:
                if libc.setns(nsfd, _CLONE_NEWNET) != 0:
                    raise OSError(ctypes.get_errno(), f"setns into {ns}")
            finally:
                os.close(nsfd)
            fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
            fcntl.ioctl(fd, _TUNSETIFF, struct.pack("16sH", name.encode(), _IFF_TUN | _IFF_NO_PI))
            fds.append(fd)
        except BaseException as exc:  # handed to the caller's thread
            errors.append(exc)

    # the thread's network namespace changes, not the test's; it ends at once, the device stays with its fd
    t = threading.Thread(target=enter_and_open)
    t.start()
    t.join()
    if errors:
        raise errors[0]
    return fds[0]


class TunLink:
    """A point-to-point link between two namespaces, through this process: ``delay`` [s] one way, ``loss`` (a
    share of packets dropped, each way), ``partitioned`` (every packet dropped). Counts what it forwarded, lost
    and cut."""

    def __init__(self, a: str, b: str, addr_a: str, addr_b: str, seed: int = 0) -> None:
        self.delay = 0.0
        self.loss = 0.0
        self.partitioned = False
        self.forwarded = self.lost = self.cut = 0
        self._rng = random.Random(seed)
        self._fds = (_tun_in(a, INTERFACE), _tun_in(b, INTERFACE))
        for ns, mine, peer in ((a, addr_a, addr_b), (b, addr_b, addr_a)):
            _ip("addr", "add", mine, "peer", peer, "dev", INTERFACE, ns=ns)
            _ip("link", "set", INTERFACE, "up", ns=ns)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tun-link", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        due: list[tuple[float, int, int, bytes]] = []  # (when, order, to fd, packet)
        order = 0
        a, b = self._fds
        while not self._stop.is_set():
            wait = min(0.05, max(0.0, due[0][0] - time.monotonic())) if due else 0.05
            readable, _, _ = select.select([a, b], [], [], wait)
            now = time.monotonic()
            for fd in readable:
                while True:
                    try:
                        packet = os.read(fd, 65536)
                    except BlockingIOError:
                        break
                    if self.partitioned:
                        self.cut += 1
                    elif self.loss > 0.0 and self._rng.random() < self.loss:
                        self.lost += 1
                    else:
                        heapq.heappush(due, (now + self.delay, order, b if fd == a else a, packet))
                        order += 1
            while due and due[0][0] <= now:
                _, _, to, packet = heapq.heappop(due)
                with contextlib.suppress(OSError):  # the other side's device went down
                    os.write(to, packet)
                    self.forwarded += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for fd in self._fds:
            with contextlib.suppress(OSError):
                os.close(fd)


def clock_shift(folder: Path) -> Path:
    """``clockshift.c`` built into ``folder``: the library to preload."""
    lib = folder / "clockshift.so"
    out = subprocess.run(
        ["gcc", "-shared", "-fPIC", "-O2", "-o", str(lib), str(SHIM), "-ldl"],
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        raise RuntimeError(f"gcc {SHIM}: {out.stderr.strip()}")
    return lib


class Host:
    """One namespace: processes started inside it, its own loopback, and optionally its own wall clock
    (``clock_offset`` [s] off the machine's, through ``shift``: :func:`clock_shift`'s library)."""

    def __init__(
        self, ns: str, address: str, group: ProcessGroup, clock_offset: float = 0.0, shift: Path | None = None
    ) -> None:
        self.ns, self.address, self.group, self.clock_offset, self.shift = ns, address, group, clock_offset, shift

    def _prefix(self) -> list[str]:
        out = ["ip", "netns", "exec", self.ns]
        if self.clock_offset:
            # the wall clock only: the monotonic clock a process times its timeouts with is the machine's
            out += ["env", f"LD_PRELOAD={self.shift}", f"MRR_CLOCK_OFFSET={self.clock_offset:g}"]
        return out

    def mrr(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """``mrr ARGS`` inside this host, as ``name`` in the group (its log: ``<logdir>/<name>.log``)."""
        return self.group.start(name, *self._prefix(), sys.executable, "-m", "mrr_cli", *args)

    def run(self, *argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
        """``argv`` inside this host, to its end."""
        return subprocess.run([*self._prefix(), *argv], capture_output=True, text=True, timeout=timeout, check=False)

    def cli(self, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
        return self.run(sys.executable, "-m", "mrr_cli", *args, timeout=timeout)


class TwoHosts:
    """A robot host and an operator host joined by a :class:`TunLink`; everything removed by :meth:`close`."""

    def __init__(self, logdir: Path, robot_clock_offset: float = 0.0, seed: int = 0) -> None:
        tag = f"{os.getpid() % 100000}"
        self.names = (f"mrr-robot-{tag}", f"mrr-op-{tag}")
        self.group = ProcessGroup(logdir)
        net = 16 + os.getpid() % 200  # 10.<net>.0.0/30: apart from any other run's
        addresses = (f"10.{net}.0.1", f"10.{net}.0.2")
        for ns in self.names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
            _ip("netns", "add", ns)
            _ip("link", "set", "lo", "up", ns=ns)
        try:
            self.link = TunLink(*self.names, *addresses, seed=seed)
        except BaseException:
            for ns in self.names:
                subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
            raise
        shift = clock_shift(logdir) if robot_clock_offset else None
        self.robot = Host(self.names[0], addresses[0], self.group, robot_clock_offset, shift)
        self.operator = Host(self.names[1], addresses[1], self.group)

    def close(self) -> None:
        self.group.stop_all()
        self.link.close()
        for ns in self.names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
