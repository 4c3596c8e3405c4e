"""``mrr agent --module 1-3``: three module agents in one process, on one session, each its own agent on the wire.

The supervisor and the clients cannot tell them from three processes: each module joins and leaves with its
own token, has its own status, reset, latch and checkpoint; a fault, a reset or a bad payload on one module
leaves the others as they were.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

import pytest

from mrr_contract.config import default_config_path
from tests.integration.conftest import module_view, wait_until

pytestmark = pytest.mark.integration

ROBOT_PLUS = str(default_config_path("robots/paper_two_link_plus.yaml"))
DETECTOR_PLUS = str(default_config_path("detectors/paper_two_link_plus.yaml"))


def test_a_host_of_three_agents_is_three_agents_on_the_wire(services, tmp_path: Path) -> None:
    robot = ["--robot", ROBOT_PLUS]
    services.router()
    services.supervisor("--expect", "1,2,3", *robot)
    ckpt = str(tmp_path / "agent{module}.ckpt.json")
    host = ["--module", "1-3", "--detector", DETECTOR_PLUS, "--checkpoint", ckpt, "--checkpoint-period", "0.3"]
    services.start("host", "agent", *host, *robot, "--connect", services.endpoint)

    def all_present() -> dict[str, Any] | None:
        s = services.status()
        return s if s and all((v := module_view(s, m)) and v["present"] for m in (1, 2, 3)) else None

    # discovery: three agents, three tokens, three statuses, from one process
    status = wait_until(all_present, 30)
    assert [(m["module"], m["expected"]) for m in status["modules"]] == [(1, True), (2, True), (3, True)]
    assert [st.module for st in services.agents().statuses(timeout=2.0)] == [1, 2, 3]
    events = services.events()
    assert sorted(e["module"] for e in events if e["kind"] == "joined") == [1, 2, 3]
    services.start("sim", "sim", *robot, "--modules", "3", "--duration", "30", "--connect", services.endpoint)

    def samples(m: int) -> int:
        health = services.agent_health(m)
        return health.samples if health is not None else -1

    wait_until(lambda: all(samples(m) > 500 for m in (1, 2, 3)), 30)  # the bus runs, every agent takes its samples

    # mrr sim stamps its samples, so each agent says how far behind them it runs: on loopback milliseconds
    # (under 5 s here whatever the machine's load: a clock read wrong would be decades off)
    def lags() -> list[float] | None:
        health = [services.agent_health(m) for m in (1, 2, 3)]
        return [h.lag for h in health if h is not None and h.lag is not None] or None

    measured = wait_until(lambda: (x := lags()) is not None and len(x) == 3 and x, 10)
    assert all(0.0 <= lag < 5.0 for lag in measured), measured

    # a bad payload on module 1's key: module 1 counts it, the others see nothing of it
    bad = services.session().declare_publisher("mrr/paper_two_link/module/1/sample")
    bad.put(b"\xc1 not msgpack")
    wait_until(lambda: (h := services.agent_health(1)) and h.rejected.get("not_msgpack") == 1, 10)
    for m in (2, 3):
        health = services.agent_health(m)
        assert health is not None and sum(health.rejected.values()) == 0 and health.state == "monitoring"

    # a fault on module 2 only: a bias that ends; module 2 latches, 1 and 3 go on monitoring
    out = services.cli(
        "inject", *robot, "--module", "2", "--kind", "bias", "--size", "0.3", "--in", "0.2", "--for", "0.5"
    )
    assert out.returncode == 0, out.stderr
    wait_until(lambda: (h := services.agent_health(2)) and h.fault_latched, 15)
    for m in (1, 3):
        health = services.agent_health(m)
        assert health is not None and not health.fault_latched and health.state == "monitoring"
    # its reset clears module 2 only
    reset = services.agents().reset(2)
    assert not reset.fault_latched
    wait_until(lambda: any(e["kind"] == "reset" and e["module"] == 2 for e in services.events()), 10)

    before = {m: samples(m) for m in (1, 3)}
    wait_until(lambda: all(samples(m) > before[m] + 500 for m in (1, 3)), 10)  # the others go on

    # a checkpoint per module, and a clean stop: each module leaves as its own agent
    services.group.stop("host", signal.SIGTERM)
    for m in (1, 2, 3):
        saved = json.loads(Path(ckpt.replace("{module}", str(m))).read_text())
        assert saved["module"] == m, saved.keys()
    wait_until(lambda: sorted(e["module"] for e in services.events() if e["kind"] == "left") == [1, 2, 3], 10)
    # back from their checkpoints: each resumes its own state
    services.start("host", "agent", *host, *robot, "--connect", services.endpoint)
    wait_until(all_present, 30)
    log = (services.tmp / "host.log").read_text()
    for m in (1, 2, 3):
        assert f"mrr.agent.{m}: resumed from {ckpt.replace('{module}', str(m))}" in log
    assert "mrr.agent.host: hosting 3 modules (1-3) on one session" in log
    assert "error handling" not in log


def test_a_host_refuses_modules_it_cannot_serve(services, tmp_path: Path) -> None:
    def agent(*args: str) -> str:
        out = services.cli("agent", "--robot", ROBOT_PLUS, *args)
        assert out.returncode == 2, out.stderr
        return str(out.stderr)

    assert "module(s) [4, 5] are not in the robot file, which has [1, 2, 3]" in agent("--module", "1-5")
    assert "3 modules would share one file; put {module} in its name" in agent(
        "--module", "1-3", "--checkpoint", str(tmp_path / "one.json")
    )
    assert "module(s) [2] given twice" in agent("--module", "1-3,2")
    assert "'3-1' is not one" in agent("--module", "3-1")
