"""``mrr ros2-diagnostics`` between the live services and a plain Zenoh session reading rmw_zenoh's ``/diagnostics``.

The test reads what a ROS 2 node over rmw_zenoh would: the puts on ``0/diagnostics/**``, their key (DDS type name and
type hash), their attachment, decoded with Zenoh's own zenoh-ext deserializer, and their CDR payload, decoded with
rosbags' ROS 2 Jazzy typestore (neither decoder is the project's); and the graph's liveliness tokens under
``@ros2_lv/0/**``. No ROS 2 is installed here: ``ros2 topic echo`` itself is not run.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import Int64, UInt8, z_deserialize

from live_view.ros2_cdr import TYPE_HASH, TYPE_NAME
from tests.integration.conftest import Services, wait_until

pytestmark = pytest.mark.integration

JAZZY = get_typestore(Stores.ROS2_JAZZY)
KEY = f"0/diagnostics/diagnostic_msgs::msg::dds_::DiagnosticArray_/{TYPE_HASH}"


@dataclass
class Put:
    key: str
    payload: bytes
    attachment: bytes | None
    encoding: str
    received: float  # [s since epoch]


class Diagnostics:
    """Every put on ``0/diagnostics/**``, and its decoding on demand."""

    def __init__(self, session: zenoh.Session) -> None:
        self.puts: list[Put] = []
        self._lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:
            att = sample.attachment
            put = Put(
                str(sample.key_expr),
                sample.payload.to_bytes(),
                None if att is None else att.to_bytes(),
                str(sample.encoding),
                time.time(),
            )
            with self._lock:
                self.puts.append(put)

        self.sub = session.declare_subscriber("0/diagnostics/**", on_sample)

    def arrays(self) -> list[Any]:
        with self._lock:
            puts = list(self.puts)
        return [JAZZY.deserialize_cdr(p.payload, TYPE_NAME) for p in puts]

    def status(self, name: str, since: int = 0) -> list[Any]:
        """Each array's status of ``name`` (``None`` where it has none), from the ``since``-th put on."""
        return [next((s for s in a.status if s.name == name), None) for a in self.arrays()[since:]]


def test_ros2_diagnostics_shows_every_module_and_the_fault_on_rmw_zenohs_keys(services: Services) -> None:
    services.router()
    session = services.session()
    diag = Diagnostics(session)
    node = services.start("ros2", "ros2-diagnostics", "--period", "0.5", "--connect", services.endpoint)
    log = services.tmp / "ros2.log"
    wait_until(lambda: log.exists() and f"ros2-diagnostics: /diagnostics on {KEY}\n" in log.read_text(), 20)

    # no supervisor yet: the robot is STALE, saying why
    robot = "mrr/paper_two_link"
    stale = wait_until(lambda: next((s for s in diag.status(robot) if s is not None), None), 10)
    assert stale.level == 3 and "no answer from the supervisor" in stale.message
    # something that answers with no health: still STALE, saying so, and the service goes on
    fake = session.declare_queryable(
        "mrr/paper_two_link/supervisor/health", lambda q: q.reply(q.key_expr, b"\xc1 not msgpack")
    )
    garbled = wait_until(
        lambda: next((s for s in diag.status(robot) if s is not None and "no valid answer" in s.message), None), 10
    )
    assert garbled.level == 3
    fake.undeclare()

    services.supervisor("--expect", "1,2")
    for m in (1, 2):
        services.agent(m)
    services.start("sim", "sim", "--modules", "2", "--duration", "8", "--connect", services.endpoint)
    m1, m2 = f"{robot}/module 1", f"{robot}/module 2"

    def healthy() -> bool:
        last = diag.arrays()[-1]
        names = {s.name: s for s in last.status}
        return all(n in names and names[n].level == 0 for n in (robot, m1, m2))

    wait_until(healthy, 15, interval=0.1)
    before = len(diag.arrays())
    injected = services.cli("inject", "--module", "1", "--kind", "ramp", "--in", "0.5")
    assert injected.returncode == 0, injected.stderr
    error = wait_until(lambda: next((s for s in diag.status(m1, before) if s is not None and s.level == 2), None), 10)

    # module 1: ERROR (the level byte 2), its fault latched with its detection time
    values = {kv.key: kv.value for kv in error.values}
    assert values["fault_latched"] == "True" and float(values["detection_time"]) > 0
    assert values["state"] == "fault" and error.hardware_id == "module 1"
    last = diag.arrays()[-1]
    assert [s.name for s in last.status] == [robot, m1, m2]
    assert last.status[0].level == 2  # the robot's aggregated level: the worst module's

    # rmw_zenoh's key and attachment on every put: seq 1, 2, ... from one GID, stamped now
    with diag._lock:
        puts = list(diag.puts)
    assert {p.key for p in puts} == {KEY}
    assert all(p.encoding == "application/cdr" and p.payload[:4] == b"\x00\x01\x00\x00" for p in puts)
    decoded = []
    for p in puts:
        assert p.attachment is not None and len(p.attachment) == 33
        decoded.append(z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(p.attachment)))
    assert [seq for seq, _ts, _gid in decoded] == list(range(1, len(puts) + 1))
    assert len({bytes(gid) for _seq, _ts, gid in decoded}) == 1 and len(decoded[0][2]) == 16
    assert all(abs(ts / 1e9 - p.received) < 2.0 for (_seq, ts, _gid), p in zip(decoded, puts, strict=True))
    # about 2 Hz: --period 0.5
    span = puts[-1].received - puts[0].received
    assert 1.5 <= (len(puts) - 1) / span <= 2.5, (len(puts), span)

    # the graph: the node's and its publisher's liveliness tokens, as rmw_zenoh's graph cache reads them
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=2) if r.ok]
    node_tokens = [t for t in tokens if "/NN/" in t]
    pub_tokens = [t for t in tokens if "/MP/" in t]
    assert len(node_tokens) == 1 and node_tokens[0].endswith("/0/0/NN/%/%/mrr_diagnostics")
    assert len(pub_tokens) == 1
    pub = pub_tokens[0].split("/")
    assert pub[4:] == [
        "1",
        "MP",
        "%",
        "%",
        "mrr_diagnostics",
        "%diagnostics",
        KEY.split("/")[2],
        TYPE_HASH,
        "::,10:,:,:,,",
    ]
    assert pub[2] == node_tokens[0].split("/")[2]  # the same session's zid

    # a clean stop: status 0, the tokens gone
    services.group.stop("ros2")
    assert node.returncode == 0
    text = log.read_text()
    assert "error handling" not in text and "stopped after" in text, text[-2000:]
    gone = wait_until(lambda: not [r for r in session.liveliness().get("@ros2_lv/0/**", timeout=1) if r.ok], 5)
    assert gone
    diag.sub.undeclare()


def test_under_the_secured_config_the_ros2_user_publishes_and_a_dashboard_reads(services: Services) -> None:
    from pathlib import Path

    from mrr_contract.config import default_config_path

    zdir = Path(default_config_path("zenoh/router.json5")).parent
    services.router("--config", str(zdir / "router.json5"))
    session = services.session(zdir / "dashboard.json5")  # a reader: /diagnostics and the graph, nothing else
    diag = Diagnostics(session)
    services.supervisor("--expect", "1", "--config", str(zdir / "supervisor.json5"))
    services.agent(1, "--config", str(zdir / "agent1.json5"))
    services.start(
        "ros2",
        "ros2-diagnostics",
        "--period",
        "0.5",
        "--connect",
        services.endpoint,
        "--config",
        str(zdir / "ros2.json5"),
    )
    robot = "mrr/paper_two_link"
    # the supervisor answers the ros2 user through the ACL: module 1 is there (STALE: no samples come)
    module = wait_until(lambda: next((s for s in diag.status(f"{robot}/module 1") if s is not None), None), 20)
    assert module.hardware_id == "module 1"
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=2) if r.ok]
    assert any("/MP/" in t for t in tokens) and any("/NN/" in t for t in tokens)
    # the dashboard user cannot put on /diagnostics: the router drops it, nobody receives it (from another
    # session: a session's own put reaches its own subscriber without the router)
    forger = services.session(zdir / "dashboard.json5")
    forged = forger.declare_publisher(KEY)
    forged.put(b"\x00\x01\x00\x00 forged")
    # a marker the ros2 user may put, sent after the forgery on the same router: once it has come, so would have
    # the forged one
    marker = services.session(zdir / "ros2.json5").declare_publisher(KEY)
    marker.put(b"\x00\x01\x00\x00 marker")
    wait_until(lambda: any(b"marker" in p.payload for p in list(diag.puts)), 10)
    with diag._lock:
        assert all(b"forged" not in p.payload for p in diag.puts)
    marker.undeclare()
    forged.undeclare()
    diag.sub.undeclare()
