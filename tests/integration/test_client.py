"""The client library against the real services: every call, the streams, refusals, and the encodings on the wire."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

import pytest
import zenoh

from mrr_contract.client import AgentClient, NoAnswerError, RequestRefusedError, SimClient, SupervisorClient
from mrr_contract.config import default_config_path
from mrr_contract.wire import ENCODING, EventMsg, HealthMsg, InjectReply, ResidualMsg
from tests.integration.conftest import Services, wait_until

pytestmark = pytest.mark.integration
R = TypeVar("R")

ROBOT_PLUS = str(default_config_path("robots/paper_two_link_plus.yaml"))


def answered(ask: Callable[[], R]) -> Callable[[], R | None]:
    """``ask``, with ``None`` for no answer yet (for wait_until)."""

    def once() -> R | None:
        try:
            return ask()
        except NoAnswerError:
            return None

    return once


def test_every_client_call_against_the_running_services(services: Services) -> None:
    services.router()
    services.supervisor("--expect", "1,2")
    for m in (1, 2):
        services.agent(m, "--robot", ROBOT_PLUS)
    services.start("sim", "sim", "--robot", ROBOT_PLUS, "--modules", "2", "--connect", services.endpoint)
    session = services.session()
    # every put under the robot's keys, with its encoding (a generic Zenoh tool reads it to decode the bytes)
    encodings: dict[str, set[str]] = {}
    lock = threading.Lock()

    def on_any(sample: zenoh.Sample) -> None:
        kind = str(sample.key_expr).split("/")[-1]
        with lock:
            encodings.setdefault(kind, set()).add(str(sample.encoding))

    session.declare_subscriber("mrr/paper_two_link/**", on_any)
    events: list[EventMsg] = []
    healths: list[HealthMsg] = []
    residuals: list[ResidualMsg] = []
    supervisor = SupervisorClient(session)
    agents = AgentClient(session)
    sim = SimClient(session)
    event_stream = supervisor.event_stream(events.append)
    health_stream = agents.health_stream(healths.append, module=1)
    residual_stream = agents.residuals(residuals.append)

    wait_until(lambda: agents.present(timeout=1.0) == [1, 2], 30)
    view = wait_until(
        lambda: (
            (v := supervisor.health()) and [(m.module, m.present) for m in v.modules] == [(1, True), (2, True)] and v
        ),
        20,
    )
    assert view.robot == "paper_two_link" and view.rejected == {}
    history = supervisor.events()
    # both joined; an agent slower to start than the supervisor's grace is first reported missing (expected, not
    # yet seen), and nothing else comes before the joins
    kinds = [(e.kind, e.module) for e in history]
    assert sorted(k for k in kinds if k[0] == "joined") == [("joined", 1), ("joined", 2)], kinds
    last_join = max(i for i, k in enumerate(kinds) if k[0] == "joined")
    assert set(kinds[: last_join + 1]) <= {("joined", 1), ("joined", 2), ("missing", 1), ("missing", 2)}, kinds
    assert supervisor.events(since=history[0].seq) == history[1:]

    statuses = agents.statuses()
    assert [s.module for s in statuses] == [1, 2] and statuses[0].robot == "paper_two_link"
    assert agents.status(2).module_config.id == 2
    assert wait_until(answered(sim.state), 30).modules == [1, 2]  # the bus answers once its plant is built

    # a refusal carries the bus's reason and its reply; nothing changes
    with pytest.raises(RequestRefusedError, match="only the distal module") as refused:
        sim.unplug(1)
    assert refused.value.reply.ok is False and sim.state().modules == [1, 2]

    # a fault, seen on every stream, then reset through the agent (once module 1 monitors)
    wait_until(lambda: agents.status(1).health.state == "monitoring", 20)
    reply = sim.inject(1, "free_swing", in_=0.2, for_=0.3)
    assert reply.fault is not None and reply.fault.kind == "free_swing"
    wait_until(lambda: any(e.kind == "fault" and e.module == 1 for e in events), 15)
    assert any(h.fault_latched for h in healths)
    assert {r.module for r in residuals} == {1, 2}
    assert event_stream.rejected == health_stream.rejected == residual_stream.rejected == 0
    after = agents.reset(1)
    assert after.module == 1 and not after.fault_latched
    wait_until(lambda: any(e.kind == "reset" and e.module == 1 for e in events), 10)
    # the sizes of the other kinds reach the bus as given
    bias = sim.inject(2, "bias", in_=0.1, for_=0.2, size=0.05).fault
    assert bias is not None and (bias.kind, bias.size, bias.module) == ("bias", 0.05, 2)
    loss = sim.inject(2, "gain_loss", in_=0.1, for_=0.2, gain=0.25).fault
    assert loss is not None and (loss.kind, loss.gain) == ("gain_loss", 0.25)

    # a client with its own session, and a query nobody answers
    with SupervisorClient.open(endpoint=services.endpoint, timeout=2.0) as own:
        assert own.health().robot == "paper_two_link"
        assert not own.session.is_closed()
    assert own.session.is_closed()
    t0 = time.monotonic()
    with pytest.raises(NoAnswerError, match="no supervisor is serving mrr/nobody/supervisor/health"):
        SupervisorClient(session, robot="nobody", timeout=2.0).health()
    assert time.monotonic() - t0 < 2.0  # nobody declared the key: the query returns at once
    # an operator's request waits its timeout for a simulator, and says so
    t0 = time.monotonic()
    with pytest.raises(NoAnswerError, match="no simulator answered on mrr/nobody/sim/plug within 1 s"):
        SimClient(session, robot="nobody", timeout=1.0).plug()
    assert time.monotonic() - t0 >= 0.9

    with lock:
        seen = {kind: codes for kind, codes in encodings.items()}
    for kind in ("sample", "residual", "health", "topology", "event"):
        assert seen.get(kind) == {ENCODING}, (kind, seen.get(kind))
    # below the client, as a generic Zenoh tool sees the services: replies carry the encoding too, and a
    # request that fails gets an error reply naming why, not silence
    raw = [r.ok for r in session.get("mrr/paper_two_link/supervisor/health", timeout=2.0) if r.ok is not None]
    assert [str(s.encoding) for s in raw] == [ENCODING]
    errors = [r.err for r in session.get("mrr/paper_two_link/sim/state", payload=b"\xc1", timeout=2.0)]
    assert len(errors) == 1 and errors[0] is not None and "WireError: not_msgpack" in errors[0].payload.to_string()
    plug_refused = [r.ok for r in session.get("mrr/paper_two_link/sim/plug", payload=b"\x93\x01\x02\x03", timeout=2.0)]
    assert plug_refused[0] is not None and "expected a map" in plug_refused[0].payload.to_bytes().decode(
        errors="replace"
    )


def test_an_inject_asked_before_the_simulator_is_up_waits_for_it(services: Services) -> None:
    """``mrr sim & mrr inject ...``: the router answers a query on a key nobody serves at once, so without waiting
    the inject would fail while the simulator is still importing."""
    services.router()
    session = services.session()
    sim = SimClient(session, timeout=20.0)
    replies: list[InjectReply] = []
    errors: list[NoAnswerError] = []

    def ask() -> None:
        try:
            replies.append(sim.inject(1, "bias", in_=0.5, for_=0.1, size=0.01))
        except NoAnswerError as exc:  # held for the assertion below
            errors.append(exc)

    asking = threading.Thread(target=ask)
    asking.start()
    time.sleep(0.5)  # asked (and asking again) before the simulator's process exists
    assert asking.is_alive()
    services.start(
        "sim", "sim", "--robot", ROBOT_PLUS, "--modules", "2", "--duration", "30", "--connect", services.endpoint
    )
    asking.join(25)
    assert not errors, f"{errors}\n{services.tail('sim')}"
    (reply,) = replies
    assert reply.ok and reply.fault is not None and reply.fault.module == 1
    # asked once it reached the simulator: one fault scheduled, not one per retry
    assert [f.kind for f in sim.state().faults] == ["bias"]
