"""Typed clients of the services: the supervisor, the module agents and the simulated bus.

What the CLI, the demo, the soak, the benchmarks, the tests, dashboards and users' scripts
call instead of hand-written queries. Each client takes a Zenoh session (shared, left open) or
opens its own from the usual ``--mode/--connect/--config`` (:meth:`open`; closed with the
client)::

    from mrr_contract.client import SupervisorClient

    with SupervisorClient.open(endpoint="tcp/127.0.0.1:7447") as sup:
        view = sup.health()
        print(view.level, [(m.module, m.state) for m in view.modules])

Queries return the decoded reply (:mod:`mrr_contract.wire`) or raise :class:`NoAnswerError`
when nobody answered in time; a simulator that refuses a request raises
:class:`RequestRefusedError` with its reply. Streams call back with decoded messages and
count (never raise on) payloads that are not.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any, Generic, Self, TypeVar

import zenoh
from pydantic import BaseModel

from .errors import MrrError, NoAnswerError
from .kinds import FaultKind
from .wire import (
    AgentStatus,
    EventList,
    EventMsg,
    EventsRequest,
    HealthMsg,
    InjectReply,
    InjectRequest,
    Keys,
    PlugReply,
    PlugRequest,
    ResidualBatchMsg,
    ResidualMsg,
    SimReply,
    SimState,
    StateRequest,
    SupervisorHealth,
    UnplugReply,
    UnplugRequest,
    WireError,
    decode,
    encode,
)
from .zenoh_session import DEFAULT_ENDPOINT, client_config, msgpack_encoding, open_session, zenoh_config

__all__ = [
    "AgentClient",
    "DEFAULT_ROBOT",
    "NoAnswerError",
    "RequestRefusedError",
    "ResidualSubscription",
    "SimClient",
    "Subscription",
    "SupervisorClient",
]

DEFAULT_ROBOT = "paper_two_link"
# how often a request waiting for its service asks again [s]
RETRY_EVERY = 0.1
# the text of the error reply zenoh itself gives a query whose timeout ran out with no reply (seen on a loaded
# machine for a request asked again near its deadline)
ZENOH_TIMEOUT = "Timeout"

R = TypeVar("R", bound=BaseModel)
SR = TypeVar("SR", bound=SimReply)
M = TypeVar("M", bound=BaseModel)


class RequestRefusedError(MrrError):
    """The service answered ``ok: false``; ``reply`` is its answer, ``str()`` its reason."""

    def __init__(self, key: str, reply: SimReply, reason: str) -> None:
        super().__init__(reason)
        self.key = key
        self.reply = reply


class Subscription(Generic[M]):
    """A stream of decoded messages; ``rejected`` counts the payloads that were not one."""

    def __init__(self, session: zenoh.Session, key: str, cls: type[M], callback: Callable[[M], Any]) -> None:
        self.key = key
        self.rejected = 0
        self._lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = decode(cls, sample.payload.to_bytes())
            except WireError:
                with self._lock:
                    self.rejected += 1
                return
            callback(msg)

        self._subscriber = session.declare_subscriber(key, on_sample)

    def undeclare(self) -> None:
        self._subscriber.undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.undeclare()


class ResidualSubscription:
    """Every residual of one module or all: those sent one at a time (``module/<id>/residual``) and those an agent
    batches (``module/<id>/residuals``, ``--residual-batch``), each handed to the callback as a
    :class:`~mrr_contract.wire.ResidualMsg`, a batch's in order; ``rejected`` counts the payloads that were not
    one."""

    def __init__(self, session: zenoh.Session, keys: Keys, module: int | str, callback: Callable[[ResidualMsg], Any]):
        def on_batch(batch: ResidualBatchMsg) -> None:
            for residual in batch.residuals():
                callback(residual)

        self._parts = (
            Subscription(session, keys.residual(module), ResidualMsg, callback),
            Subscription(session, keys.residuals(module), ResidualBatchMsg, on_batch),
        )

    @property
    def rejected(self) -> int:
        return sum(part.rejected for part in self._parts)

    def undeclare(self) -> None:
        for part in self._parts:
            part.undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.undeclare()


class _Client:
    """One robot's keys over a session; ``timeout`` [s] is every query's unless a call gives its own."""

    def __init__(
        self, session: zenoh.Session, robot: str = DEFAULT_ROBOT, prefix: str = "mrr", timeout: float = 3.0
    ) -> None:
        self.session = session
        self.keys = Keys(robot, prefix)
        self.timeout = timeout
        self._owned = False

    @classmethod
    def open(
        cls,
        args: argparse.Namespace | zenoh.Config | None = None,
        *,
        endpoint: str = DEFAULT_ENDPOINT,
        config: str | Path | None = None,
        robot: str = DEFAULT_ROBOT,
        prefix: str = "mrr",
        timeout: float = 3.0,
        wait: float | None = None,
    ) -> Self:
        """A client with a session of its own, closed with the client.

        Args:
            args: parsed ``--mode/--connect/--listen/--config`` options, or a ready ``zenoh.Config``;
                without, a client of the router at ``endpoint`` (with the client file ``config``).
            wait: how long to wait for the router [s] (default ``timeout``).

        Raises:
            RouterUnreachableError: no router let this session in within ``wait``.
            ValueError: ``robot`` or ``prefix`` is not a key name (before any session is opened).
        """
        Keys(robot, prefix)
        if isinstance(args, argparse.Namespace):
            conf = zenoh_config(args)
        elif isinstance(args, zenoh.Config):
            conf = args
        else:
            conf = client_config(endpoint, config)
        session = open_session(conf, wait=timeout if wait is None else wait, what=f"mrr {cls.__name__}")
        client = cls(session, robot=robot, prefix=prefix, timeout=timeout)
        client._owned = True
        return client

    def close(self) -> None:
        """Close the session if this client opened it."""
        if self._owned:
            self.session.close()
            self._owned = False

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, _type: type[BaseException] | None, _value: BaseException | None, _tb: TracebackType | None
    ) -> None:
        self.close()

    # ---------------------------------------------------------------- the two ways to ask
    def _replies(
        self, key: str, request: BaseModel | None, timeout: float | None, every: bool
    ) -> tuple[list[bytes], bool]:
        """The payloads of the good replies on ``key``: the first only, or (``every``) one per answering service.

        Returns:
            the payloads, and whether the query ran its whole ``timeout`` (if not and nothing came, no service
            was serving ``key``: the router answers such a query at once).

        Raises:
            NoAnswerError: only error replies came (a service failed to handle the query); their text says why.
        """
        options: dict[str, Any] = {}
        if every:
            # one reply per answering service, not one merged reply per key
            options = {"target": zenoh.QueryTarget.ALL, "consolidation": zenoh.ConsolidationMode.NONE}
        wait = self.timeout if timeout is None else timeout
        start = time.monotonic()
        replies = self.session.get(
            key,
            payload=encode(request) if request is not None else None,
            encoding=msgpack_encoding() if request is not None else None,
            timeout=wait,
            **options,
        )
        out, errors = [], []
        for reply in replies:
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
                if not every:
                    break
            elif reply.err is not None:
                text = reply.err.payload.to_bytes().decode(errors="replace")
                # zenoh's own error reply when the query's timeout runs out: no service answered, none failed
                if text != ZENOH_TIMEOUT:
                    errors.append(text)
        if not out and errors:
            raise NoAnswerError(f"the service on {key} could not answer: {'; '.join(errors)}")
        return out, time.monotonic() - start >= 0.9 * wait

    def _ask(
        self,
        key: str,
        request: BaseModel | None,
        cls: type[R],
        timeout: float | None,
        who: str,
        wait_for_service: bool = False,
    ) -> R:
        """The first reply on ``key``, as a ``cls``.

        ``wait_for_service``: while no service serves ``key``, ask again until ``timeout`` (for a request made
        just after its service was started); a query that a service received is never repeated.
        """
        wait = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        while True:
            payloads, timed_out = self._replies(key, request, max(deadline - time.monotonic(), 0.01), every=False)
            if payloads or timed_out or not wait_for_service or time.monotonic() + RETRY_EVERY >= deadline:
                break
            time.sleep(RETRY_EVERY)
        if not payloads:
            if timed_out or wait_for_service:
                raise NoAnswerError(f"no {who} answered on {key} within {wait:g} s")
            raise NoAnswerError(f"no {who} is serving {key}")
        try:
            return decode(cls, payloads[0])
        except WireError as exc:
            raise NoAnswerError(f"no valid answer on {key}: {exc}") from None

    def _ask_every(self, key: str, request: BaseModel | None, cls: type[R], timeout: float | None) -> list[R]:
        """Every answering service's reply on ``key`` (a wildcard key reaches several); invalid ones are skipped."""
        out = []
        for payload in self._replies(key, request, timeout, every=True)[0]:
            try:
                out.append(decode(cls, payload))
            except WireError:
                continue
        return out


class SupervisorClient(_Client):
    """The supervisor: aggregated health, event history, live events."""

    def health(self, timeout: float | None = None) -> SupervisorHealth:
        """The aggregated health (worst child wins)."""
        return self._ask(self.keys.supervisor_health, None, SupervisorHealth, timeout, "supervisor")

    def health_replies(self, timeout: float | None = None) -> list[SupervisorHealth]:
        """Every supervisor's answer (a deployment has one: more means someone else answers its key)."""
        return self._ask_every(self.keys.supervisor_health, None, SupervisorHealth, timeout)

    def events(self, since: int = 0, timeout: float | None = None) -> list[EventMsg]:
        """The event history, oldest first; only events with ``seq > since`` if given."""
        request = EventsRequest(since=since) if since else None
        return self._ask(self.keys.supervisor_events, request, EventList, timeout, "supervisor").events

    def event_stream(self, callback: Callable[[EventMsg], Any]) -> Subscription[EventMsg]:
        """Each event as it is recorded (``supervisor/event``)."""
        return Subscription(self.session, self.keys.supervisor_event, EventMsg, callback)


class AgentClient(_Client):
    """The module agents: status, reset, residual and health streams."""

    def status(self, module: int, timeout: float | None = None) -> AgentStatus:
        """Module ``module``'s agent: configuration, health, estimate."""
        return self._ask(self.keys.status(module), None, AgentStatus, timeout, f"agent of module {module}")

    def statuses(self, timeout: float | None = None) -> list[AgentStatus]:
        """Every agent's status that answers within ``timeout``, by module id."""
        replies = self._ask_every(self.keys.status("*"), None, AgentStatus, timeout)
        return sorted(replies, key=lambda s: s.module)

    def reset(self, module: int, timeout: float | None = None) -> HealthMsg:
        """Clear module ``module``'s latched fault; the agent's new health."""
        return self._ask(self.keys.reset(module), None, HealthMsg, timeout, f"agent of module {module}")

    def residuals(self, callback: Callable[[ResidualMsg], Any], module: int | str = "*") -> ResidualSubscription:
        """Every residual of ``module`` (default: of every module), one at a time or from a batch."""
        return ResidualSubscription(self.session, self.keys, module, callback)

    def health_stream(self, callback: Callable[[HealthMsg], Any], module: int | str = "*") -> Subscription[HealthMsg]:
        """Every health report of ``module`` (default: of every module)."""
        return Subscription(self.session, self.keys.health(module), HealthMsg, callback)

    def present(self, timeout: float | None = None) -> list[int]:
        """Module ids whose agent's liveliness token is there now."""
        replies = self.session.liveliness().get(
            self.keys.all_agents, timeout=self.timeout if timeout is None else timeout
        )
        ids = {self.keys.module_of(str(r.ok.key_expr)) for r in replies if r.ok is not None}
        return sorted(i for i in ids if i is not None)


class SimClient(_Client):
    """The simulated bus (``mrr sim``): inject faults, plug and unplug modules, read its state."""

    def inject(
        self,
        module: int,
        kind: FaultKind,
        *,
        at: float | None = None,
        in_: float | None = None,
        for_: float | None = None,
        rate: float = 1.0,
        level: float | None = None,
        size: float = 0.0,
        gain: float = 0.5,
        timeout: float | None = None,
    ) -> InjectReply:
        """An actuator fault on ``module`` from ``at`` (simulated time) or ``in_`` seconds from now, for ``for_``.

        ``rate`` [Nm/s] for a ramp, ``level`` [Nm] for a saturation, ``size`` [Nm] for a bias, ``gain`` for a
        gain loss.
        """
        request = InjectRequest(
            module=module, kind=kind, at=at, in_=in_, for_=for_, rate=rate, level=level, size=size, gain=gain
        )
        return self.inject_request(request, timeout)

    def inject_request(self, request: InjectRequest, timeout: float | None = None) -> InjectReply:
        """The fault ``request`` describes (one validated already, as a dashboard's form gives it)."""
        return self._act(self.keys.sim("inject"), request, InjectReply, timeout)

    def plug(self, timeout: float | None = None) -> PlugReply:
        """Plug the inventory's next module at the tip of the chain."""
        return self._act(self.keys.sim("plug"), PlugRequest(), PlugReply, timeout)

    def unplug(self, module: int, timeout: float | None = None) -> UnplugReply:
        """Unplug the distal module ``module``."""
        return self._act(self.keys.sim("unplug"), UnplugRequest(module=module), UnplugReply, timeout)

    def state(self, timeout: float | None = None) -> SimState:
        """Simulated time, the chain, the faults."""
        return self._ask(self.keys.sim("state"), StateRequest(), SimState, timeout, "simulator")

    def _act(self, key: str, request: BaseModel, cls: type[SR], timeout: float | None) -> SR:
        # an operator's request: the simulator may have been started a moment ago
        reply = self._ask(key, request, cls, timeout, "simulator", wait_for_service=True)
        if not reply.ok:
            raise RequestRefusedError(key, reply, reply.error or "refused")
        return reply
