"""The agent service: its pure helpers (a host's checkpoint file per module, module ranges in its log lines) and its
sample path without a session (which samples make a health report)."""

from __future__ import annotations

import argparse

import pytest

from module_agent.service import _ranges, checkpoint_path
from mrr_cli.args import module_ids, module_set


@pytest.mark.parametrize(
    ("text", "ids"),
    [("1", [1]), ("1-4", [1, 2, 3, 4]), ("1,3,5-7", [1, 3, 5, 6, 7]), (" 2 , 1 ", [1, 2]), ("7-7", [7])],
)
def test_module_sets_take_ids_and_ranges(text: str, ids: list[int]) -> None:
    assert module_set(text) == ids


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("0", "'0' is not one"),
        ("3-1", "'3-1' is not one"),
        ("1-", "'1-' is not one"),
        ("a", "'a' is not one"),
        ("", "'' is not one"),
        ("1-3,2", "module(s) [2] given twice"),
        ("1-200000", "more than 100000 modules"),
    ],
)
def test_module_sets_refuse_what_is_not_one_by_name(text: str, why: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError) as info:
        module_set(text)
    assert why in str(info.value)


@pytest.mark.parametrize(
    ("text", "ids"), [("1,2", [1, 2]), ("1-7", [1, 2, 3, 4, 5, 6, 7]), ("3,1-2", [1, 2, 3]), ("", [])]
)
def test_the_other_module_options_take_the_same_forms_and_none(text: str, ids: list[int]) -> None:
    # --expect, --modules: what --module takes, or nothing at all
    assert module_ids(text) == ids
    with pytest.raises(argparse.ArgumentTypeError, match="'x' is not one"):
        module_ids("1,x")


def test_a_hosts_checkpoint_names_one_file_per_module() -> None:
    assert checkpoint_path("ckpt/agent{module}.json", 7, hosted=32) == "ckpt/agent7.json"
    assert checkpoint_path("agent.json", 1, hosted=1) == "agent.json"  # one module: the file as given
    with pytest.raises(ValueError, match="2 modules would share one file"):
        checkpoint_path("agent.json", 1, hosted=2)


@pytest.mark.parametrize(("ids", "text"), [([1], "1"), ([1, 2, 3], "1-3"), ([1, 2, 3, 5, 7, 8], "1-3,5,7-8")])
def test_ranges_are_written_as_they_are_given(ids: list[int], text: str) -> None:
    assert _ranges(ids) == text
    assert module_set(text) == ids


@pytest.mark.parametrize(
    ("hosted", "modules", "one"),
    [(1, 1, False), (1, 64, False), (2, 3, True), (3, 3, True), (16, 64, True), (15, 64, False), (2, 64, False)],
)
def test_a_host_takes_one_subscription_from_a_quarter_of_the_robot_on(hosted: int, modules: int, one: bool) -> None:
    from module_agent.service import one_subscription

    assert one_subscription(hosted, modules) is one


class _Kept:
    """A publisher that keeps what it is given (no session: the agent's sample path alone)."""

    def __init__(self) -> None:
        self.puts: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.puts.append(payload)


@pytest.mark.parametrize("residual_batch", [1, 10])
def test_the_agent_reports_each_change_of_state_a_sample_makes_and_only_those(residual_batch: int) -> None:
    # the bundled ramp: converging until t_c, monitoring, then the flag that latches (29.088 s); after each sample
    # the last health published says the monitor's state (the lane's samples do not look at it: ModuleMonitor.news)
    import msgpack

    from module_agent.service import _Agent
    from mrr_contract.config import default_config_path, load_detector_config, load_robot_config
    from mrr_contract.wire import HealthMsg, Keys, decode
    from tests.module_agent.monitor.test_lane import example_samples

    robot = load_robot_config()
    # the paper's settings: a dead zone from t_c (0.69 s on joint 1), so the module converges first
    paper = load_detector_config(default_config_path("detectors/paper.yaml"), robot=robot)
    agent = _Agent(1, robot, paper, Keys(robot.name), 1.0, None, 1.0, 300.0, 1, None, residual_batch)
    agent._residuals, agent._healths = _Kept(), _Kept()  # type: ignore[assignment]
    try:
        agent._publish_health(0.0)
        states = []
        for s in example_samples(until=29.5):
            agent.take(msgpack.packb(s), None)
            last = decode(HealthMsg, agent._healths.puts[-1])  # type: ignore[attr-defined]
            assert (last.state, last.fault_latched) == (agent.monitor.state, agent.monitor.fault_latched), s["t"]
            states.append(last.state)
        # one report per change: the first (before any sample: STALE), the first sample's (back from STALE), then
        # converging to monitoring, and the latch; none for the ~29 000 other samples (the example's seqs skip
        # every other number, module 2's rows: missed samples make no report of their own)
        reported = [decode(HealthMsg, p) for p in agent._healths.puts]  # type: ignore[attr-defined]
        assert [h.state for h in reported] == ["converging", "converging", "monitoring", "fault"], reported
        assert reported[0].level == 3 and reported[1].level != 3
        assert states[-1] == "fault"
        # a STALE report, then a sample: the agent says at once that the module is back
        agent._last = (agent._last[0], agent._last[1], True)
        agent.take(msgpack.packb({"t": 29.6, "seq": 10**6, "q": 0.0, "qd": 0.1, "tau_cmd": 0.0, "tau_s": 0.0}), None)
        assert len(agent._healths.puts) == 5 and not agent._last[2]  # type: ignore[attr-defined]
    finally:
        agent.close()
