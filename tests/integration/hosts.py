"""Two hosts on one machine: network namespaces joined by a link that delays, drops and cuts.

A robot host and an operator host, each a network namespace of its own (``ip netns``) with its own loopback. This
machine's kernel has no ``sch_netem`` (``tc qdisc add ... netem`` says "Specified qdisc kind is unknown"), so the
link between them is netem's job done in user space: a TUN device in each namespace, point to point, and a process
of the test's (at nice -20, so that the machine's load does not add to the link's delay) that moves every IP packet
from one to the other after ``delay``, drops a share ``loss`` of them, and drops them all while ``partitioned``. TCP
between the hosts sees what it would see on a lossy WAN: its own retransmissions and timeouts. Traffic stays inside
the two namespaces (and the test's link process).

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
import multiprocessing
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
from typing import Any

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


_NICE = -20  # the link's process: first to run whenever a packet is due (a real link does not wait for a core)


class TunLink:
    """A point-to-point link between two namespaces, through a process of its own: ``delay`` [s] one way, ``loss``
    (a share of packets dropped, each way), ``partitioned`` (every packet dropped). Counts what it forwarded,
    lost and cut.

    The packets move in a spawned process at the highest priority (nice -20, ``niceness`` says what it got): a
    thread of the test's own process, at the priority of everything else, was late to forward whenever the
    machine was busy (CI runs the other integration tests beside this one), which added to the link's delay and
    cut TCP's throughput under loss, so the link measured the machine rather than the network."""

    def __init__(self, a: str, b: str, addr_a: str, addr_b: str, seed: int = 0) -> None:
        ctx = multiprocessing.get_context("spawn")  # never fork: the test's process may hold a Zenoh session
        # shared with the process, read and written without a lock: each is one aligned word
        self._delay = ctx.Value("d", 0.0, lock=False)
        self._loss = ctx.Value("d", 0.0, lock=False)
        self._partitioned = ctx.Value("b", 0, lock=False)
        self._counts = ctx.Array("q", 3, lock=False)  # forwarded, lost, cut
        self._nice = ctx.Value("i", 0, lock=False)
        self._ready, self._stop = ctx.Event(), ctx.Event()
        self._process = ctx.Process(
            target=_forward,
            args=(a, b, seed, self._delay, self._loss, self._partitioned, self._counts, self._nice),
            kwargs={"ready": self._ready, "stop": self._stop},
            name="tun-link",
            daemon=True,
        )
        self._process.start()
        if not self._ready.wait(30.0):
            self._process.kill()
            raise RuntimeError(f"the link's process did not make its TUN devices (exit code {self._process.exitcode})")
        # the devices live while the process holds them open
        for ns, mine, peer in ((a, addr_a, addr_b), (b, addr_b, addr_a)):
            _ip("addr", "add", mine, "peer", peer, "dev", INTERFACE, ns=ns)
            _ip("link", "set", INTERFACE, "up", ns=ns)

    delay = property(lambda self: self._delay.value, lambda self, v: setattr(self._delay, "value", float(v)))
    loss = property(lambda self: self._loss.value, lambda self, v: setattr(self._loss, "value", float(v)))
    partitioned = property(
        lambda self: bool(self._partitioned.value), lambda self, v: setattr(self._partitioned, "value", int(bool(v)))
    )
    forwarded = property(lambda self: int(self._counts[0]))
    lost = property(lambda self: int(self._counts[1]))
    cut = property(lambda self: int(self._counts[2]))
    niceness = property(lambda self: int(self._nice.value))

    def close(self) -> None:
        self._stop.set()
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout=5.0)


def _forward(
    a: str, b: str, seed: int, delay: Any, loss: Any, partitioned: Any, counts: Any, nice: Any, *, ready: Any, stop: Any
) -> None:
    """The link's process: :class:`TunLink`'s devices made, then every packet moved (or dropped) until ``stop``."""
    with contextlib.suppress(OSError, AttributeError):  # gone with the test's process, however it ends
        ctypes.CDLL(None).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, _NICE)
    nice.value = os.getpriority(os.PRIO_PROCESS, 0)
    fds = (_tun_in(a, INTERFACE), _tun_in(b, INTERFACE))
    ready.set()
    rng = random.Random(seed)
    due: list[tuple[float, int, int, bytes]] = []  # (when, order, to fd, packet)
    order = 0
    fa, fb = fds
    while not stop.is_set():
        wait = min(0.05, max(0.0, due[0][0] - time.monotonic())) if due else 0.05
        readable, _, _ = select.select([fa, fb], [], [], wait)
        now = time.monotonic()
        for fd in readable:
            while True:
                try:
                    packet = os.read(fd, 65536)
                except BlockingIOError:
                    break
                if partitioned.value:
                    counts[2] += 1
                elif loss.value > 0.0 and rng.random() < loss.value:
                    counts[1] += 1
                else:
                    heapq.heappush(due, (now + delay.value, order, fb if fd == fa else fa, packet))
                    order += 1
        while due and due[0][0] <= now:
            _, _, to, packet = heapq.heappop(due)
            with contextlib.suppress(OSError):  # the other side's device went down
                os.write(to, packet)
                counts[0] += 1
    for fd in fds:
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
