"""``mrr foxglove`` between the live services and a WebSocket client speaking Foxglove's ws-protocol.

The client is the test's own (``websockets``): it reads ``serverInfo`` and ``advertise``, subscribes by channel id
and decodes the binary Message Data frames of ws-protocol v1 (docs/spec.md of foxglove/ws-protocol): opcode
0x01, the subscription id (uint32, little-endian), the receive time (uint64 ns, little-endian), then the payload,
here JSON.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import struct
import time
from typing import Any

import pytest

from mrr_cli.processes import free_port
from mrr_contract.client import NoAnswerError, SimClient
from mrr_contract.config import default_config_path
from mrr_contract.wire import EventMsg, ResidualMsg, SupervisorHealth
from tests.integration.conftest import Services, wait_until

pytestmark = pytest.mark.integration

ROBOT_PLUS = str(default_config_path("robots/paper_two_link_plus.yaml"))
DETECTOR_PLUS = str(default_config_path("detectors/paper_two_link_plus.yaml"))
# foxglove-sdk 0.30 names ws-protocol v1 so; it refuses the spec's older name, foxglove.websocket.v1
SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = ("/module/1/residual", "/supervisor/health", "/supervisor/event")
# per topic: (receive time [ns], the message) of each frame
Frames = dict[str, list[tuple[int, dict[str, Any]]]]


async def watch(url: str, services: Services) -> tuple[dict[str, Any], dict[str, dict[str, Any]], Frames]:
    """Subscribe to :data:`TOPICS`, inject a ramp on module 1, read until its fault event comes (or 20 s)."""
    import websockets
    from websockets.typing import Subprotocol

    channels: dict[str, dict[str, Any]] = {}
    got: Frames = {t: [] for t in TOPICS}
    async with websockets.connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None) as ws:
        info = json.loads(await ws.recv())
        deadline = time.monotonic() + 20
        while not all(t in channels for t in TOPICS):  # a topic is advertised once it has a message
            assert time.monotonic() < deadline, f"advertised: {sorted(channels)}"
            msg = json.loads(await asyncio.wait_for(ws.recv(), 20))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        subs = {i: t for i, t in enumerate(TOPICS, 1)}
        request = [{"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": request}))
        inject = asyncio.create_task(
            asyncio.to_thread(
                services.cli, "inject", "--module", "1", "--kind", "ramp", "--in", "0.5", "--robot", ROBOT_PLUS
            )
        )

        def fault_seen() -> bool:
            return any(e["kind"] == "fault" and e["module"] == 1 for _t, e in got["/supervisor/event"])

        deadline = time.monotonic() + 20

        def enough() -> bool:
            return fault_seen() and len(got["/supervisor/health"]) >= 2 and len(got["/module/1/residual"]) > 600

        while not enough() and time.monotonic() < deadline:
            try:
                frame = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                continue
            op, sub, log_time = struct.unpack_from("<BIQ", frame)
            assert op == 0x01
            got[subs[sub]].append((log_time, json.loads(frame[13:])))
        injected = await inject
        assert injected.returncode == 0, injected.stderr
    return info, channels, got


def _sim_time(sim: SimClient) -> float:
    """The simulator's time [s], or -1 before it answers."""
    try:
        return sim.state().t
    except NoAnswerError:
        return -1.0


def test_the_bridge_serves_residuals_health_and_a_fault_event(services: Services) -> None:
    services.router()
    services.supervisor("--expect", "1,2")
    for m in (1, 2):
        services.agent(m, "--robot", ROBOT_PLUS, "--detector", DETECTOR_PLUS)
    port = free_port()
    bridge = services.start("foxglove", "foxglove", "--port", str(port), "--connect", services.endpoint)
    # the sim after the agents answer, and long enough for a loaded machine's start-up (seen under a CPU hog: an
    # 8 s run ended before the bridge had advertised every topic, and no residual came after the subscription);
    # the watch stops as soon as it has what it needs
    wait_until(lambda: all(services.agent_status(m) is not None for m in (1, 2)), 30)
    sim = ("sim", "--robot", ROBOT_PLUS, "--modules", "2", "--duration", "30", "--connect", services.endpoint)
    services.start("sim", *sim)
    log = services.tmp / "foxglove.log"
    url = f"ws://127.0.0.1:{port}"
    wait_until(lambda: log.exists() and f"foxglove: {url}\n" in log.read_text(), 20)
    # the bridge advertises the agents' channels before any sample: watch once the simulator runs
    sim_client = SimClient(services.session(), timeout=1.0)
    wait_until(lambda: _sim_time(sim_client) > 0, 30)

    try:
        info, channels, got = asyncio.run(watch(url, services))
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{services.tail('sim', 'foxglove', 'agent1')}") from None

    assert info["op"] == "serverInfo" and info["name"] == "mrr paper_two_link"
    residual = channels["/module/1/residual"]
    assert (residual["encoding"], residual["schemaEncoding"], residual["schemaName"]) == (
        "json",
        "jsonschema",
        "mrr.ResidualMsg",
    )
    assert json.loads(residual["schema"])["type"] == "object"
    # residuals: valid, 1 kHz, their sample time increasing, their receive time never going back
    residuals = [(t, ResidualMsg.model_validate(r)) for t, r in got["/module/1/residual"]]
    assert len(residuals) > 500
    assert all(r.module == 1 for _t, r in residuals)
    times = [r.t for _t, r in residuals]
    assert all(b > a for a, b in itertools.pairwise(times))
    stamps = [t for t, _r in residuals]
    assert stamps == sorted(stamps) and abs(stamps[-1] / 1e9 - time.time()) < 30
    # the supervisor's health, asked twice a second, with both modules
    views = [SupervisorHealth.model_validate(v) for _t, v in got["/supervisor/health"]]
    seen = {topic: len(frames) for topic, frames in got.items()}
    assert len(views) >= 2, f"frames per topic: {seen}\n{services.tail('foxglove', 'supervisor', 'router')}"
    assert views[-1].robot == "paper_two_link"
    assert {m.module for m in views[-1].modules} >= {1, 2}
    # the injected ramp: a fault event on module 1, primary
    events = [EventMsg.model_validate(e) for _t, e in got["/supervisor/event"]]
    fault = next((e for e in events if e.kind == "fault" and e.module == 1), None)
    assert fault is not None, f"events: {events}\n{services.tail('foxglove', 'supervisor', 'agent1', 'sim')}"
    assert fault.consequential_of is None and fault.detection_time is not None
    assert any(r.fault for _t, r in residuals if r.t >= fault.detection_time - 1e-9)
    # a clean stop on SIGTERM: status 0, nothing went wrong on the way
    services.group.stop("foxglove")
    assert bridge.returncode == 0
    text = log.read_text()
    assert "error handling" not in text and "stopped after" in text, text[-2000:]
