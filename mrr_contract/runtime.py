"""What every service process shares (agent, supervisor, simulated bus, router): one log format, a clean stop.

Logs go to stderr as ``2026-12-15 10:31:02,114 INFO mrr.agent.1: serving mrr/paper_two_link/module/1/sample``: the
time, the level, which service, what happened. ``MRR_LOG_LEVEL`` (``DEBUG``, ``INFO``,
``WARNING``, ...) sets the level; the default is ``INFO``. SIGINT and SIGTERM set a
:func:`stop_on_signals` event, on which each service leaves its loop and closes its session.
"""

from __future__ import annotations

import functools
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any, ParamSpec

__all__ = ["FORMAT", "guarded", "service_logger", "stop_on_signals"]

P = ParamSpec("P")

FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def service_logger(name: str) -> logging.Logger:
    """The logger of service ``name`` (``agent.1``, ``supervisor``, ...), logging set up once per process."""
    root = logging.getLogger("mrr")
    if not root.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(FORMAT))
        root.addHandler(handler)
        level = os.environ.get("MRR_LOG_LEVEL", "INFO").upper()
        known = level in logging.getLevelNamesMapping()
        root.setLevel(level if known else logging.INFO)
        root.propagate = False
        if not known:
            root.warning("MRR_LOG_LEVEL=%r is not a level (DEBUG, INFO, WARNING, ERROR); logging at INFO", level)
    return logging.getLogger(f"mrr.{name}")


def stop_on_signals() -> threading.Event:
    """An event that SIGINT or SIGTERM sets (call from the main thread)."""
    stop = threading.Event()

    def handler(_sig: int, _frame: FrameType | None) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return stop


def guarded(
    log: logging.Logger, what: str, on_error: Callable[[Any, Exception], object] | None = None
) -> Callable[[Callable[P, object]], Callable[P, None]]:
    """Wrap a Zenoh callback so that an error in it is logged (``error handling <what>: ...``), never raised.

    A service never dies on one message: whatever a payload does to the code it reaches, the
    callback returns and the next message is handled. The error takes one log line (its traceback
    at DEBUG, so a stream of bad input cannot flood the log); ``on_error(message, exc)`` then runs
    with the callback's first argument, so that a query still gets an answer instead of a timeout.
    """

    def wrap(callback: Callable[P, object]) -> Callable[P, None]:
        @functools.wraps(callback)
        def run(*args: P.args, **kwargs: P.kwargs) -> None:
            try:
                callback(*args, **kwargs)
            except Exception as exc:
                log.error("error handling %s: %s: %s", what, type(exc).__name__, exc)
                log.debug("the error's traceback", exc_info=True)
                if on_error is not None and args:
                    try:
                        on_error(args[0], exc)
                    except Exception as again:
                        log.error("could not answer %s: %s: %s", what, type(again).__name__, again)

        return run

    return wrap
