"""A host's diagnoses, one at a time and bounded: detection comes first when many modules flag at once.

A latched fault's diagnosis (:func:`module_agent.core.diagnose_flag`: 0.1-0.3 s of CPU) used to run on a thread
of its own per module; when a host's 64 modules flagged together, 64 such threads took the interpreter from the
samples, which is when the robot most needs watching (a power dip or an e-stop flags every drive at once). Here
every module of a process asks one queue:

- one worker runs the jobs in the order they were asked for, a module's first look before any module's later
  ones (``first``: a later look only says whether a fault diagnosed already has ended);
- a module waits at most once: a newer job of a module still waiting replaces its older one (coalesced: the newer
  has more samples after the flag);
- at most ``limit`` modules wait; a request beyond that is shed and counted (the module asks again at its next
  look, ``recheck`` seconds of samples later);
- the worker is a thread (``backend="thread"``, an agent of one module: as before) or a process of its own
  (``"process"``, a host: the fits run beside the samples instead of taking turns with them for the
  interpreter; started with ``spawn``, never forked from a process with a Zenoh session), numpy's BLAS on one
  thread in it.

So a module's first diagnosis waits at most for the first looks ahead of it and its own: ``(ahead + 1) d`` after
its look is due (``fit_span`` after the flag, at the next heartbeat), ``d`` a job's time, 0.1-0.3 s: for 64
modules flagging at once, 6-19 s (``benchmarks/bench_flag_storm.py`` measured 12.2 s on two cores).

Scheduling only: what a job is and what its result means is :class:`module_agent.monitor.DiagnosisJob`'s.
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Literal

from threadpoolctl import threadpool_limits

from .core import Diagnosis
from .monitor import DiagnosisJob

__all__ = ["Asked", "DiagnosisQueue", "diagnose"]

Done = Callable[[DiagnosisJob, Diagnosis | str], None]
# what became of a request: waiting (new), replacing the module's older waiting job, or shed (the queue full)
Asked = Literal["queued", "coalesced", "shed"]


def diagnose(job: DiagnosisJob) -> Diagnosis | str:
    """A job run with numpy's BLAS on one thread, in the worker process or on the worker thread (a module-level
    function: spawn pickles it by name). A diagnosis's least squares are small; on its default threads (one per
    core) OpenBLAS spun a second core through each job, 0.34 s of CPU for a 0.18 s fit (on one thread 0.21 s for
    0.21 s), taken from the samples."""
    with threadpool_limits(limits=1, user_api="blas"):
        return job.run()


def _ready() -> bool:
    """The worker process's first task: its imports done before the first fault's job."""
    return True


class DiagnosisQueue:
    """Diagnosis jobs of many modules, run one at a time (the module docstring has the rules).

    Args:
        limit: how many modules may wait at once (>= 1).
        backend: ``thread`` or ``process`` (a worker process, spawned by :meth:`start` and kept).
        log: where a job's failure is said.
        start: start the worker now (else :meth:`start` does, once the process is past what may fail before).
    """

    def __init__(
        self, limit: int, backend: Literal["thread", "process"], log: logging.Logger, start: bool = True
    ) -> None:
        if limit < 1:
            raise ValueError(f"limit {limit}: at least one module must be able to wait")
        self.limit, self.backend, self.log = limit, backend, log
        # module -> (job, its handler, whether it is the module's first look), in the order asked
        self._waiting: OrderedDict[int, tuple[DiagnosisJob, Done, bool]] = OrderedDict()
        self._running: int | None = None
        self._cond = threading.Condition()
        self._closed = False
        self.shed = 0  # requests shed since the start
        self.coalesced = 0
        self._pool: ProcessPoolExecutor | None = None
        self._worker = threading.Thread(target=self._work, name="diagnoses", daemon=True)
        if start:
            self.start()

    def start(self) -> None:
        """Start the worker (and, for ``process``, spawn its process: it imports now, not at the first fault)."""
        if self.backend == "process" and self._pool is None:
            self._pool = self._new_pool()
        if self._worker.ident is None:  # not started yet (a thread starts once)
            self._worker.start()

    @staticmethod
    def _new_pool() -> ProcessPoolExecutor:
        pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
        pool.submit(_ready)  # spawned and importing now, not at the first fault
        return pool

    def submit(self, module: int, job: DiagnosisJob, done: Done, first: bool = False) -> Asked:
        """Ask for ``job``'s diagnosis (``first``: the module's first look); ``done(job, result)`` is called on the
        worker's thread when it is had."""
        with self._cond:
            if module in self._waiting:
                # it keeps its place in the line, with the newer samples (and stays a first look if it was one)
                self._waiting[module] = (job, done, first or self._waiting[module][2])
                self.coalesced += 1
                return "coalesced"
            if self._closed or len(self._waiting) >= self.limit:
                self.shed += 1
                return "shed"
            self._waiting[module] = (job, done, first)
            self._cond.notify()
            return "queued"

    def _line(self) -> list[int]:
        """The waiting modules in the order they will run: first looks, then later ones, each as asked."""
        return [m for m, (_, _, f) in self._waiting.items() if f] + [
            m for m, (_, _, f) in self._waiting.items() if not f
        ]

    def ahead_of(self, module: int) -> int | None:
        """How many jobs run before ``module``'s (the one running included); ``None`` when it waits for none."""
        with self._cond:
            if module not in self._waiting:
                return None
            return self._line().index(module) + (self._running is not None)

    @property
    def waiting(self) -> int:
        """Modules waiting now."""
        with self._cond:
            return len(self._waiting)

    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._waiting and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                module = self._line()[0]
                job, done, _first = self._waiting.pop(module)
                self._running = module
            try:
                result = self._pool.submit(diagnose, job).result() if self._pool is not None else diagnose(job)
            except BrokenProcessPool as exc:  # the worker process died (killed, out of memory): a new one
                result = f"the diagnosis failed (its worker process was lost: {exc})"
                self.log.warning("the diagnoses' worker process was lost; starting another")
                lost, self._pool = self._pool, self._new_pool()
                if lost is not None:
                    lost.shutdown(wait=False, cancel_futures=True)
            except Exception as exc:  # a job that could not be sent, a defect: said, not silent
                result = f"the diagnosis failed ({type(exc).__name__}: {exc})"
            try:
                done(job, result)
            except Exception:
                self.log.exception("module %d: taking its diagnosis failed", module)
            finally:
                with self._cond:
                    self._running = None

    def close(self, timeout: float = 5.0) -> None:
        """Stop taking jobs; let the running one end (up to ``timeout``), drop the waiting ones."""
        with self._cond:
            self._closed = True
            self._waiting.clear()
            self._cond.notify_all()
        if self._worker.is_alive():
            self._worker.join(timeout=timeout)
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
