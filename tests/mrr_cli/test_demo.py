"""``mrr demo``'s router port: Zenoh's default when free, so that every other command reaches it as written."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from typing import Any

import pytest

from mrr_cli import demo


@pytest.fixture
def held_port() -> Iterator[int]:
    """A port something listens on (as another router would)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield int(s.getsockname()[1])


@pytest.fixture
def spare_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_default_port_when_it_is_free(monkeypatch: pytest.MonkeyPatch, spare_port: int) -> None:
    monkeypatch.setattr(demo, "ROUTER_PORT", spare_port)  # stands for 7447, which this machine may be using
    assert demo.router_port(None) == (spare_port, True)


def test_a_taken_default_port_falls_back_to_a_free_one(monkeypatch: pytest.MonkeyPatch, held_port: int) -> None:
    monkeypatch.setattr(demo, "ROUTER_PORT", held_port)
    port, default = demo.router_port(None)
    assert port != held_port and not default
    hint = demo._reach_hint(f"tcp/127.0.0.1:{port}", default, secure=False)
    assert f"-e tcp/127.0.0.1:{port}" in hint and f"export MRR_CONNECT=tcp/127.0.0.1:{port}" in hint


def test_a_port_asked_for(held_port: int, spare_port: int) -> None:
    assert demo.router_port(spare_port) == (spare_port, spare_port == demo.ROUTER_PORT)
    assert demo.router_port(0)[0] > 0  # any free one
    with pytest.raises(RuntimeError, match=f"--router-port {held_port}: something listens on 127.0.0.1:{held_port}"):
        demo.router_port(held_port)


def test_the_hint_says_the_commands_work_as_written_on_the_default_port() -> None:
    hint = demo._reach_hint("tcp/127.0.0.1:7447", True, secure=False)
    assert "reach it as written" in hint and "-e" not in hint
    assert "--config configs/zenoh/operator.json5" in demo._reach_hint("tcp/127.0.0.1:7447", True, secure=True)


@pytest.mark.parametrize(
    ("fault", "said"),
    [
        ({"kind": "ramp", "rate": 1.0, "onset": 29.0}, "ramp fault on module 1 (1 Nm/s) from t = 29.000 s, lasting"),
        (
            {"kind": "bias", "size": 0.2, "onset": 29.15, "end": 29.18},
            "bias fault on module 1 (0.2 Nm) from t = 29.150 s to t = 29.180 s",
        ),
        ({"kind": "saturation", "level": 0.15, "onset": 1.0}, "saturation fault on module 1 (level 0.15 Nm)"),
        ({"kind": "gain_loss", "gain": 0.5, "onset": 1.0}, "gain_loss fault on module 1 (gain 0.5)"),
        ({"kind": "free_swing", "onset": 1.0}, "free_swing fault on module 1 (no torque delivered)"),
    ],
)
def test_the_simulators_answers_in_words(fault: dict[str, Any], said: str) -> None:
    from mrr_cli.queries import describe_sim_reply
    from mrr_contract.scenario import FaultConfig
    from mrr_contract.wire import InjectReply, PlugReply, SimReply, UnplugReply

    assert describe_sim_reply(InjectReply(fault=FaultConfig(module=1, **fault))).startswith(said)
    assert describe_sim_reply(PlugReply(module=3, modules=[1, 2, 3])) == (
        "module 3 plugged at the tip; the chain is now 1, 2, 3"
    )
    assert describe_sim_reply(UnplugReply(modules=[1, 2]), 3) == "module 3 unplugged; the chain is now 1, 2"
    assert describe_sim_reply(SimReply(ok=False, error="no such module")) == "refused: no such module"
