"""Asking the supervisor's aggregated health on a schedule: what every live view does (a query, not a stream).

The dashboard, the Foxglove bridge, the recorder and ``mrr ros2-diagnostics`` each ask
``supervisor/health`` every period and hand the answer, or why there was none, to their own
callback. One loop for all: an absolute schedule that never bursts to catch up, the first answer and
the first silence logged once each (not every period), a session error logged each time it says
something new, and callbacks that never end the loop.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from mrr_contract.client import NoAnswerError, SupervisorClient
from mrr_contract.runtime import guarded
from mrr_contract.wire import SupervisorHealth

__all__ = ["poll_supervisor_health"]


def poll_supervisor_health(
    supervisor: SupervisorClient,
    period: float,
    stop: threading.Event,
    on_answer: Callable[[SupervisorHealth], object],
    on_silence: Callable[[str], object],
    log: logging.Logger,
) -> None:
    """Ask ``supervisor`` for its health every ``period`` [s] until ``stop`` is set; the first ask at once.

    ``on_answer(health)`` gets each answer; ``on_silence(reason)`` each ask that got none, with the reason
    (no supervisor answered, or a session error: the router going away). An error in either is logged
    (``guarded``) and the next ask comes on time. An ask that runs late starts the schedule again from now.
    """
    answer = guarded(log, "the supervisor's health")(on_answer)
    silence = guarded(log, "the supervisor's silence")(on_silence)
    answering: bool | None = None
    said = ""  # the last session error logged
    next_at = time.monotonic()
    while not stop.wait(max(0.0, next_at - time.monotonic())):
        next_at += period
        try:
            health = supervisor.health()
        except Exception as exc:  # NoAnswerError, or a session error: say why, ask again next period
            if isinstance(exc, NoAnswerError):
                reason = str(exc)
                if answering is not False:
                    log.info("no supervisor answers: %s", reason)
            else:
                reason = f"{type(exc).__name__}: {exc}"
                if reason != said:
                    log.warning("asking the supervisor's health: %s", reason)
                said = reason
            answering = False
            silence(reason)
        else:
            if answering is not True:
                log.info("the supervisor answers on %s", supervisor.keys.supervisor_health)
            answering, said = True, ""
            answer(health)
        next_at = max(next_at, time.monotonic())
