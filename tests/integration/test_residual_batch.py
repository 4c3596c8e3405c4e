"""``mrr agent --residual-batch 10``: every residual, ten to a message, read by every reader of this project.

A host of two modules batches its residuals on ``module/<id>/residuals`` (nothing on ``residual``); the client's
``residuals()`` gets each one, none missing by seq, and the flag of an injected fault arrives at the end of its
batch; the recorder writes each residual on ``/module/<id>/residual`` and the dashboard plots them.
"""

from __future__ import annotations

import json
import signal
import threading
import time
import urllib.request
from typing import Any

import pytest

from mrr_cli.processes import free_port, wait_for_port
from mrr_contract.recording import iter_messages
from mrr_contract.wire import ResidualMsg
from tests.integration.conftest import module_view, wait_until

pytestmark = pytest.mark.integration

BATCH = 10


def test_a_host_batching_its_residuals_sends_every_one_and_every_reader_takes_them(services, tmp_path) -> None:
    services.router()
    services.supervisor("--expect", "1,2")
    services.start("host", "agent", "--module", "1-2", "--residual-batch", str(BATCH), "--connect", services.endpoint)
    recording = tmp_path / "run.mcap"
    services.start("recorder", "record", "--out", str(recording), "--connect", services.endpoint)
    port = free_port()
    services.start("dashboard", "dashboard", "--connect", services.endpoint, "--port", str(port))

    def present() -> bool:
        s = services.status()
        return bool(s) and all((v := module_view(s, m)) is not None and v["present"] for m in (1, 2))

    wait_until(present, 30)

    # the test's own readers: the client's residuals() (either form), and the bare keys (which form came)
    got: list[ResidualMsg] = []
    puts = {"residual": 0, "residuals": 0}
    lock = threading.Lock()

    def on_residual(r: ResidualMsg) -> None:
        with lock:
            got.append(r)

    def on_put(sample: Any) -> None:
        with lock:
            puts[str(sample.key_expr).rsplit("/", 1)[1]] += 1

    session = services.session()
    watch = services.agents(session).residuals(on_residual, module=1)
    raw = session.declare_subscriber("mrr/paper_two_link/module/1/residual$*", on_put)
    services.start("sim", "sim", "--modules", "2", "--duration", "30", "--connect", services.endpoint)
    wait_until(lambda: len(got) > 3000, 30)
    out = services.cli("inject", "--module", "1", "--kind", "bias", "--size", "0.5", "--in", "0.2", "--for", "0.5")
    assert out.returncode == 0, out.stderr
    wait_until(lambda: (h := services.agent_health(1)) and h.fault_latched, 15)
    time.sleep(1.0)
    watch.undeclare()
    raw.undeclare()
    with lock:
        residuals, counts = list(got), dict(puts)

    # batches only, about ten residuals each; every residual in order, none missing by seq
    assert counts["residual"] == 0 and counts["residuals"] > 0, counts
    assert len(residuals) >= 0.9 * BATCH * counts["residuals"] - 2 * BATCH, (len(residuals), counts)
    seqs = [r.seq for r in residuals]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "residuals missing or out of order"
    assert watch.rejected == 0
    # the first flagged residual came at the end of its batch: within one sample of the agent's detection time
    health = services.agent_health(1)
    assert health is not None and health.detection_time is not None
    first = next(r for r in residuals if r.fault)
    assert first.t == pytest.approx(health.detection_time, abs=1e-9)

    # the dashboard plotted them: its count of module 1's residuals grows with the stream
    wait_for_port(port, 10)

    def plotted() -> int:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=10) as r:
            state = json.loads(r.read())
        return int(state.get("samples", {}).get("1", 0))

    assert wait_until(lambda: plotted() > 3000, 15)

    # the recorder wrote each residual of a batch as a message of /module/1/residual, none missing by seq
    services.kill("recorder", signal.SIGTERM)
    wait_until(recording.exists, 15)
    recorded = [m.json()["seq"] for m in iter_messages(recording) if m.topic == "/module/1/residual"]
    assert len(recorded) > 3000 and recorded == list(range(recorded[0], recorded[0] + len(recorded)))
    assert not [m for m in iter_messages(recording) if m.topic == "/module/1/residuals"]
