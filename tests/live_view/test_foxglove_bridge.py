"""The Foxglove bridge without Zenoh: its schemas, the shipped layout, and what a put becomes on the WebSocket."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import threading
from collections.abc import Iterator
from typing import Any

import foxglove
import msgpack
import pytest

from live_view import foxglove_bridge as fb
from mrr_contract import channels
from mrr_contract.config import default_config_path
from mrr_contract.wire import (
    DiagnosisMsg,
    EventMsg,
    HealthMsg,
    Keys,
    ModuleView,
    ResidualMsg,
    SupervisorHealth,
    encode,
    encode_residual,
    encode_residual_batch,
)
from mrr_contract.zenoh_session import client_config

LAYOUT = default_config_path(fb.LAYOUT)
# foxglove-sdk 0.30's server speaks ws-protocol v1 under this subprotocol name (it refuses foxglove.websocket.v1)
SUBPROTOCOL = "foxglove.sdk.v1"
KEYS = Keys("paper_two_link")


# ---------------------------------------------------------------- schemas
def refs(node: Any) -> list[str]:
    """Every ``$ref`` or ``$defs`` anywhere in a schema."""
    if isinstance(node, dict):
        found = [k for k in node if k in ("$ref", "$defs")]
        return found + [r for v in node.values() for r in refs(v)]
    if isinstance(node, list):
        return [r for v in node for r in refs(v)]
    return []


@pytest.mark.parametrize("topic", fb.published_topics([1]))
def test_every_json_schema_is_a_self_contained_object(topic: str) -> None:
    schema = fb.topic_schema(topic)
    if topic == fb.LOG_TOPIC:
        assert schema is None  # foxglove.Log, protobuf: the SDK's own schema
        return
    assert schema is not None
    assert schema["type"] == "object"
    assert refs(schema) == []
    assert schema["title"].startswith("mrr.")
    assert set(schema["required"]) <= set(schema["properties"])
    json.dumps(schema)  # what the channel advertises


def test_derived_schemas_describe_what_the_bridge_derives() -> None:
    assert fb.topic_schema("/module/7/band") is fb.BAND_SCHEMA
    assert fb.topic_schema("/module/7/level") is fb.LEVEL_SCHEMA
    assert fb.topic_schema("/module/7/diagnosis") is fb.DIAGNOSIS_SCHEMA
    assert fb.topic_schema(fb.SUPERVISOR_LEVEL_TOPIC) is fb.SUPERVISOR_LEVEL_SCHEMA
    assert fb.topic_schema("/module/7/residual") == channels.json_schema(ResidualMsg)
    diagnosis = set(fb.DIAGNOSIS_SCHEMA["properties"])
    assert diagnosis == {"module"} | set(DiagnosisMsg.model_fields)


# ---------------------------------------------------------------- the shipped layout
def panels_of(node: Any) -> list[str]:
    """The panel ids of a mosaic tree."""
    if isinstance(node, str):
        return [node]
    return panels_of(node["first"]) + panels_of(node["second"])


def layout_paths(layout: dict[str, Any]) -> list[str]:
    """Every message path the layout's panels read (``/topic.field...``, or a bare topic)."""
    out = []
    for config in layout["configById"].values():
        out += [p["value"] for p in config.get("paths", [])]
        out += [config[k] for k in ("topicPath", "topicToRender") if k in config]
    return out


def test_layout_is_valid_json_with_every_panel_placed_once() -> None:
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    assert set(layout) >= {"configById", "layout", "globalVariables", "userNodes"}
    placed = panels_of(layout["layout"])
    assert len(placed) == len(set(placed))
    assert set(placed) == set(layout["configById"])
    kinds = {p.split("!", 1)[0] for p in placed}
    assert kinds == {"Plot", "StateTransitions", "Table", "RosOut"}


def test_layout_reads_only_topics_and_fields_the_bridge_publishes() -> None:
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    topics = set(fb.published_topics([1, 2, 3]))
    paths = layout_paths(layout)
    assert len(paths) > 10
    for path in paths:
        parsed = re.fullmatch(r"(/[A-Za-z0-9_/]+)(?:\.([A-Za-z0-9_]+))?", path)
        assert parsed, path
        topic, field = parsed.groups()
        assert topic in topics, path
        if field is not None:
            schema = fb.topic_schema(topic)
            assert schema is not None and field in schema["properties"], path
    # per module: e against +-threshold, tau_f against tau_f_hat; the levels; the events
    for m in (1, 2, 3):
        expected = {f"/module/{m}/residual.{f}" for f in ("e", "threshold", "tau_f", "tau_f_hat")}
        assert expected | {f"/module/{m}/band.lower", f"/module/{m}/level.level_name"} <= set(paths)
    assert {"/supervisor/event", fb.LOG_TOPIC, "/supervisor/level.level_name"} <= set(paths)
    # what the views' benchmark subscribes to as "the layout's topics"
    assert fb.layout_topics() == {p.split(".", 1)[0] for p in paths}


# ---------------------------------------------------------------- the bridge on a real server
class Client:
    """A ws-protocol client on its own event loop: subscribes to topics, collects their messages."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.channels: dict[str, int] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.loop = asyncio.new_event_loop()

    async def _open(self) -> None:
        import websockets
        from websockets.typing import Subprotocol

        self.ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[Subprotocol(SUBPROTOCOL)])
        info = json.loads(await self.ws.recv())
        assert info["op"] == "serverInfo"

    async def _read(self, seconds: float) -> None:
        deadline = self.loop.time() + seconds
        while (left := deadline - self.loop.time()) > 0:
            try:
                frame = await asyncio.wait_for(self.ws.recv(), left)
            except TimeoutError:
                return
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    self.channels.update({c["topic"]: c["id"] for c in msg["channels"]})
                continue
            op, sub, log_time = struct.unpack_from("<BIQ", frame)
            assert op == 1
            self.messages.setdefault(self.subs[sub], []).append((log_time, frame[13:]))

    def read(self, seconds: float) -> None:
        self.loop.run_until_complete(self._read(seconds))

    def subscribe(self, *topics: str) -> None:
        self.subs = {i: t for i, t in enumerate(topics, 1)}
        request = {
            "op": "subscribe",
            "subscriptions": [{"id": i, "channelId": self.channels[t]} for i, t in self.subs.items()],
        }
        self.loop.run_until_complete(self.ws.send(json.dumps(request)))
        self.read(0.3)  # the server has the subscriptions

    def json(self, topic: str) -> list[dict[str, Any]]:
        return [json.loads(data) for _t, data in self.messages.get(topic, [])]

    def close(self) -> None:
        self.loop.run_until_complete(self.ws.close())
        self.loop.close()


@pytest.fixture
def served() -> Iterator[tuple[fb._Bridge, Client]]:
    context = foxglove.Context()
    server = foxglove.start_server(name="test", host="127.0.0.1", port=0, context=context)
    client = Client(server.port)
    try:
        client.loop.run_until_complete(client._open())
        yield fb._Bridge(KEYS, context, decimate=3, log_name="foxglove.test"), client
    finally:
        client.close()
        server.stop()


def residual(module: int, seq: int, threshold: float = 0.004) -> bytes:
    return encode_residual(module, seq / 1000, seq, 1e-4, threshold, False, 0.01, 0.011, (0.12, 0.015, 0.0152, 100.0))


def test_puts_become_messages_decimated_with_their_derived_channels(served: tuple[fb._Bridge, Client]) -> None:
    bridge, client = served
    key = KEYS.residual(1)
    bridge.on_put(key, residual(1, 0), 10)  # the first makes the channels
    client.read(0.3)
    assert {"/module/1/residual", "/module/1/band", channels.REJECTED_TOPIC, fb.LOG_TOPIC} <= set(client.channels)
    client.subscribe("/module/1/residual", "/module/1/band", channels.REJECTED_TOPIC, fb.LOG_TOPIC)
    for seq in range(1, 10):
        bridge.on_put(key, residual(1, seq), 1_000 + seq)
    bridge.on_put(KEYS.residual(2), b"\xc1 not msgpack", 2_000)  # module 2's first: not decimated
    client.read(0.5)
    # every third residual of the module (the 3rd, 6th, 9th put after the first), with its receive time
    kept = client.messages["/module/1/residual"]
    assert [t for t, _ in kept] == [1_003, 1_006, 1_009]
    assert [ResidualMsg.model_validate_json(data).seq for _t, data in kept] == [3, 6, 9]
    band = client.json("/module/1/band")
    assert band == [{"module": 1, "t": s / 1000, "upper": 0.004, "lower": -0.004} for s in (3, 6, 9)]
    [bad] = client.json(channels.REJECTED_TOPIC)
    assert bad["key"] == KEYS.residual(2) and bad["reason"].startswith("not_msgpack")
    assert "/module/2/residual" not in client.channels  # made by its first valid message


def test_a_batch_of_residuals_is_its_residuals_decimated_as_they_are_alone(served: tuple[fb._Bridge, Client]) -> None:
    bridge, client = served
    bridge.on_put(KEYS.residual(1), residual(1, 0), 10)  # the first makes the channels
    client.read(0.3)
    client.subscribe("/module/1/residual", "/module/1/band", channels.REJECTED_TOPIC)
    fields = ("t", "seq", "e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat")
    batch = [tuple(msgpack.unpackb(residual(1, seq))[k] for k in fields) for seq in range(1, 10)]
    bridge.on_put(KEYS.residuals(1), encode_residual_batch(1, batch[:5]), 1_005)
    bridge.on_put(KEYS.residuals(1), encode_residual_batch(1, batch[5:]), 1_009)
    bridge.on_put(KEYS.residuals(1), msgpack.packb([1, 2]), 2_000)
    client.read(0.5)
    # every third residual, as when they come one by one, each at its batch's receive time
    kept = client.messages["/module/1/residual"]
    assert [(t, ResidualMsg.model_validate_json(data).seq) for t, data in kept] == [(1_005, 3), (1_009, 6), (1_009, 9)]
    assert [b["t"] for b in client.json("/module/1/band")] == [0.003, 0.006, 0.009]
    [bad] = client.json(channels.REJECTED_TOPIC)
    assert bad["key"] == KEYS.residuals(1) and bad["reason"].startswith("malformed")
    assert "/module/1/residuals" not in client.channels


def test_health_events_and_the_supervisor_view(served: tuple[fb._Bridge, Client]) -> None:
    bridge, client = served
    diagnosis = DiagnosisMsg(
        kind="ramp", onset=6.9, zeta=-0.5, zeta_ci=0.01, parameter=-1.0, explained=0.99, ended=False, end=None
    )
    health = HealthMsg(
        module=2, level=2, state="fault", message="ramp", stamp=1.0, fault_latched=True, diagnosis=diagnosis
    )
    event = EventMsg(seq=4, stamp=1.5, kind="fault", module=2, detail="fault flagged", consequential_of=1)
    view = SupervisorHealth(
        robot="paper_two_link",
        level=2,
        message="module 2: ramp",
        stamp=2.0,
        modules=[
            ModuleView(module=2, level=1, state="fault", message="consequential", present=True, expected=True,
                       fault_latched=True, consequential_of=1),
            ModuleView(module=3, level=0, state="removed", message="removed", present=False, expected=False),
        ],
    )  # fmt: skip
    # the first of each makes its channels; the client subscribes, then the second is seen
    for _ in range(2):
        bridge.on_put(KEYS.health(2), encode(health), 5)
        bridge.on_put(KEYS.supervisor_event, encode(event), 6)
        bridge.on_health(view, 7)
        if not client.channels.get("/module/3/level"):
            client.read(0.3)
            client.subscribe(
                "/module/2/health",
                "/module/2/diagnosis",
                "/supervisor/event",
                fb.LOG_TOPIC,
                channels.SUPERVISOR_HEALTH_TOPIC,
                fb.SUPERVISOR_LEVEL_TOPIC,
                "/module/2/level",
                "/module/3/level",
            )
    client.read(0.5)
    assert [HealthMsg.model_validate(h) for h in client.json("/module/2/health")] == [health]
    assert client.json("/module/2/diagnosis") == [{"module": 2, **diagnosis.model_dump(mode="json")}]
    assert [EventMsg.model_validate(e) for e in client.json("/supervisor/event")] == [event]
    assert len(client.messages[fb.LOG_TOPIC]) == 1  # foxglove.Log, protobuf
    assert b"fault module 2: fault flagged" in client.messages[fb.LOG_TOPIC][0][1]
    assert [SupervisorHealth.model_validate(v) for v in client.json(channels.SUPERVISOR_HEALTH_TOPIC)] == [view]
    assert client.json(fb.SUPERVISOR_LEVEL_TOPIC) == [
        {"robot": "paper_two_link", "level": 2, "level_name": "ERROR", "message": "module 2: ramp"}
    ]
    [two] = client.json("/module/2/level")
    assert (two["level_name"], two["state"], two["role"]) == ("WARN", "fault", "consequential")
    assert two["consequential_of"] == 1
    [three] = client.json("/module/3/level")
    assert (three["level_name"], three["state"], three["role"], three["present"]) == ("OK", "removed", "none", False)


def test_unwatched_residuals_are_not_decoded(served: tuple[fb._Bridge, Client]) -> None:
    bridge, _client = served
    bridge.decimate = 1
    bridge.on_put(KEYS.residual(1), residual(1, 0), 1)
    before = bridge.logged
    for seq in range(1, 50):
        bridge.on_put(KEYS.residual(1), b"not even msgpack", seq)  # nobody watches: not even rejected
    assert bridge.logged == before


def test_run_prints_its_address_and_stops(capsys: pytest.CaptureFixture[str]) -> None:
    conf = client_config("tcp/127.0.0.1:1")
    conf.insert_json5("mode", '"peer"')  # a peer needs no router: the session opens at once
    conf.insert_json5("connect/endpoints", "[]")
    stop = threading.Event()
    stop.set()
    assert fb.run_foxglove("paper_two_link", conf, port=0, stop=stop) == 0
    out = capsys.readouterr().out
    assert re.fullmatch(r"foxglove: ws://127\.0\.0\.1:\d+\n", out), out


def test_a_port_in_use_is_an_os_error() -> None:
    server = foxglove.start_server(host="127.0.0.1", port=0, context=foxglove.Context())
    try:
        with pytest.raises(OSError, match=re.escape("cannot listen on 127.0.0.1")):
            fb.run_foxglove(
                "paper_two_link", client_config("tcp/127.0.0.1:1"), port=server.port, stop=threading.Event()
            )
    finally:
        server.stop()


def test_addresses() -> None:
    assert fb.ws_url("127.0.0.1", 8765) == "ws://127.0.0.1:8765"
    assert fb.ws_url("::1", 8765) == "ws://[::1]:8765"


class FakeSubscriber:
    def __init__(self, key: str, log: list[str]) -> None:
        self.key, self.log = key, log

    def undeclare(self) -> None:
        self.log.append(f"-{self.key}")


class FakeSession:
    """What _Watch asks of a Zenoh session: declare_subscriber, its subscriber's undeclare (recorded in order)."""

    def __init__(self) -> None:
        self.log: list[str] = []

    def declare_subscriber(self, key: str, _callback: Any) -> FakeSubscriber:
        self.log.append(f"+{key}")
        return FakeSubscriber(key, self.log)


class View:
    def __init__(self, topic: str) -> None:
        self.topic, self.id = topic, 0


def test_a_modules_1khz_keys_are_subscribed_only_while_a_client_watches_their_channels() -> None:
    bridge = fb._Bridge(KEYS, foxglove.Context(), decimate=1, log_name="foxglove.test")
    watch = fb._Watch(bridge, KEYS)
    session = FakeSession()
    residual, sample = KEYS.residual(1) + "$*", KEYS.sample(2)  # residual$*: its batches too
    # a client before the session opens: subscribed once it is attached
    watch.on_subscribe(None, View("/module/1/residual"))
    assert session.log == []
    watch.attach(session, lambda _s: None)  # type: ignore[arg-type]
    assert session.log == [f"+{residual}"]
    # the band reads the residual's key: one subscriber for both, kept until neither is watched
    watch.on_subscribe(None, View("/module/1/band"))
    watch.on_unsubscribe(None, View("/module/1/residual"))
    assert session.log == [f"+{residual}"] and watch.watched == [residual]
    watch.on_unsubscribe(None, View("/module/1/band"))
    assert session.log == [f"+{residual}", f"-{residual}"] and watch.watched == []
    # other topics are not a module's 1 kHz keys: nothing declared
    for topic in ("/module/1/health", "/supervisor/event", "/module/x/sample", "/rejected"):
        watch.on_subscribe(None, View(topic))
    assert len(session.log) == 2
    # two clients on one sample channel; close undeclares what is left, and nothing is declared after it
    watch.on_subscribe(None, View("/module/2/sample"))
    watch.on_subscribe(None, View("/module/2/sample"))
    watch.on_unsubscribe(None, View("/module/2/sample"))
    assert session.log[-1] == f"+{sample}" and watch.watched == [sample]
    watch.close()
    assert session.log[-1] == f"-{sample}" and watch.watched == []
    watch.on_subscribe(None, View("/module/3/sample"))
    assert session.log[-1] == f"-{sample}"
    # a module's first health advertises its 1 kHz channels, so a client can subscribe before they carry data
    watch.advertise(4)
    assert {f"/module/4/{n}" for n in ("sample", "residual", "band")} <= set(bridge._channels)
