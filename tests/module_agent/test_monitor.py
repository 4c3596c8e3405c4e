"""The agent's logic without the transport: rejection counts, latching, levels, staleness."""

from __future__ import annotations

import msgpack

from module_agent.factory import build_detector
from module_agent.monitor import ModuleMonitor
from mrr_contract.config import load_detector_config, load_robot_config
from mrr_contract.wire import Level
from tests.helpers import steady_sample


def monitor(stale: float = 1.0) -> ModuleMonitor:
    robot = load_robot_config()
    return ModuleMonitor(1, build_detector(robot, load_detector_config(robot=robot), 1), stale_timeout=stale)


def sample(seq: int, t: float, tau_cmd: float | None = None, **kw: float) -> bytes:
    # a sample the robot file explains (e = 0 for any detector) unless tau_cmd says otherwise
    good = {**steady_sample(seq, qd=0.2), "t": t}
    payload: bytes = msgpack.packb({**good, **({} if tau_cmd is None else {"tau_cmd": tau_cmd}), **kw})
    return payload


def test_counts_each_kind_of_rejection_and_goes_on() -> None:
    m = monitor()
    assert m.on_payload(sample(0, 0.0), now=0.0) is not None
    assert m.on_payload(b"\xc1", now=0.1) is None
    assert m.on_payload(msgpack.packb({"t": 1.0}), now=0.1) is None
    assert m.on_payload(sample(1, 0.001, qd=float("nan")), now=0.1) is None
    assert m.on_payload(sample(0, 0.002), now=0.1) is None  # seq repeats
    assert m.on_payload(sample(5, 0.003), now=0.1) is not None  # a gap in seq is fine
    assert m.on_payload(sample(4, 0.004), now=0.1) is None  # seq goes back
    assert m.on_payload(sample(6, 0.002), now=0.1) is None  # time goes back
    assert m.on_payload(sample(7, 0.005, tau_cmd=5e6), now=0.1) is None  # beyond max_abs_input
    assert m.rejected == {
        "not_msgpack": 1,
        "malformed": 1,
        "non_finite": 1,
        "out_of_range": 1,
        "out_of_order": 2,
        "duplicate": 1,
    }
    assert m.samples == 2
    assert m.missed == 4  # seq 1-4 never accepted (1 was refused, 2-4 never came)
    assert m.level(0.2) == Level.WARN  # rejects since the last report
    m.reported()
    assert m.level(0.2) == Level.OK


def test_fault_latches_with_its_time_until_reset() -> None:
    m = monitor()
    # samples the model explains; then a command far from the model flags at once
    for k in range(4000):
        m.on_payload(sample(k, k * 1e-3), now=k * 1e-3)
    assert m.state == "monitoring" and not m.fault_latched
    for k in range(4000, 4300):
        m.on_payload(sample(k, k * 1e-3, tau_cmd=0.5), now=k * 1e-3)
    assert m.fault_latched and 4.0 < m.detection_time < 4.3
    first = m.detection_time
    for k in range(4300, 4400):  # back to normal: still latched, same detection time
        m.on_payload(sample(k, k * 1e-3), now=k * 1e-3)
    assert m.fault_latched and m.detection_time == first and m.level(4.4) == Level.ERROR
    h = m.health(4.4, stamp=123.0)
    assert h.level == 2 and h.state == "fault" and h.detection_time == first
    m.reset()
    assert not m.fault_latched and m.detection_time is None


def test_stale_when_samples_stop_and_recovers() -> None:
    m = monitor(stale=0.5)
    assert m.level(0.0) == Level.STALE  # nothing yet
    m.on_payload(sample(0, 0.0), now=10.0)
    assert m.level(10.4) == Level.OK
    assert m.level(10.6) == Level.STALE
    assert "no sample for" in m.health(10.6, stamp=0.0).message
    m.on_payload(sample(1, 0.001), now=10.7)
    assert m.level(10.7) == Level.OK


def test_missed_counts_the_gaps_in_seq_between_accepted_samples() -> None:
    m = monitor()
    for seq, t in [(10, 0.0), (11, 0.001), (13, 0.002), (20, 0.003), (21, 0.004)]:
        assert m.on_payload(sample(seq, t), now=0.0) is not None
    assert m.missed == 1 + 6  # seq 12, then 14-19; the first sample's seq is no gap
    assert m.health(0.0, 0.0).missed == 7
