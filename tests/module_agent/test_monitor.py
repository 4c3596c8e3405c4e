"""The agent's logic without the transport: rejection counts, latching, levels, staleness, diagnosis."""

from __future__ import annotations

from pathlib import Path

import msgpack
import pytest

from module_agent.factory import build_detector
from module_agent.monitor import ModuleMonitor
from module_agent.offline import detect_log
from mrr_contract.config import load_detector_config, load_robot_config
from mrr_contract.logs import SampleLog, read_sample_log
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


EXAMPLE = Path(__file__).parents[2] / "examples" / "two_link_ramp_fault.csv.gz"


def feed(m: ModuleMonitor, log: SampleLog, module: int, until: float) -> None:
    for k in log.rows_of(module):
        if log.t[k] > until:
            break
        sample = {"t": log.t[k], "seq": int(k), "q": 0.0, "qd": log.qd[k], "tau_cmd": log.tau_cmd[k]}
        m.on_payload(msgpack.packb({**sample, "tau_s": log.tau_s[k]}), now=float(log.t[k]))


def test_the_agent_diagnoses_off_the_sample_path_as_mrr_detect_does() -> None:
    # the bundled example: a ramp of -1 Nm/s on joint 1's output from 29 s, flagged at 29.088 s
    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    log = read_sample_log(EXAMPLE)
    _, summaries = detect_log(log, robot, cfg)
    offline = {s.module: s for s in summaries}[1].diagnosis
    assert offline is not None and offline.kind == "ramp"
    m = ModuleMonitor(1, build_detector(robot, cfg, 1))
    feed(m, log, 1, until=29.3)
    assert m.fault_latched and m.detection_time == pytest.approx(29.088, abs=1e-9)
    assert m.diagnosis_job() is None  # due fit_span (0.3 s of samples) after the flag
    assert "diagnosis pending" in m.health(0.0, 0.0).message
    feed(m, log, 1, until=29.5)
    job = m.diagnosis_job()
    assert job is not None and m.diagnosis_job() is None  # handed out once, the next look a second later
    assert m.apply_diagnosis(job, job.run())
    d = m.diagnosis
    assert d is not None and (d.kind, d.ended) == ("ramp", False)
    assert abs(d.onset - 29.0) <= 0.02 and d.parameter == pytest.approx(-1.0, rel=0.05)  # -1 Nm/s from 29 s
    h = m.health(0.0, 0.0)
    assert h.diagnosis == d and h.last_flag_t is not None and h.last_flag_t > 29.088
    assert h.message.startswith(f"ramp since {d.onset:.3f} s, zeta about") and "(flagged at 29.088 s)" in h.message
    feed(m, log, 1, until=30.5)  # the log's end
    again = m.diagnosis_job()
    assert again is not None and again.t[-1] == 30.5  # the later samples: a longer fit, and whether it ended
    assert m.apply_diagnosis(again, again.run())  # the fit now runs 1 s past the flag: zeta is a later one
    d = m.diagnosis
    assert d is not None
    # the same samples over the window and the fit as mrr detect's: the same answer, but for the nuisance's
    # filters, which start at the first sample each holds (4 s before the flag here, from t = 0 offline), a
    # difference that decays as exp(-beta 4 s) ~ 4e-18 but for the rounding it leaves (1e-8 relative)
    assert (d.kind, d.ended, d.onset) == ("ramp", False, offline.onset)
    assert d.zeta == pytest.approx(offline.zeta, rel=1e-6)
    assert d.parameter == pytest.approx(offline.parameter, rel=1e-6)


def test_a_reset_drops_the_diagnosis_and_a_late_result_of_the_old_fault() -> None:
    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    m = ModuleMonitor(1, build_detector(robot, cfg, 1))
    feed(m, read_sample_log(EXAMPLE), 1, until=29.5)
    job = m.diagnosis_job()
    assert job is not None
    m.reset()
    assert not m.apply_diagnosis(job, job.run())
    assert m.diagnosis is None and m.health(0.0, 0.0).last_flag_t is None and m.diagnosis_job() is None


def test_a_flag_too_soon_after_the_first_sample_says_why_it_has_no_diagnosis() -> None:
    m = monitor()
    for k in range(100):
        m.on_payload(sample(k, k * 1e-3), now=k * 1e-3)
    for k in range(100, 600):
        m.on_payload(sample(k, k * 1e-3, tau_cmd=0.5), now=k * 1e-3)
    job = m.diagnosis_job()
    assert m.fault_latched and job is not None
    assert m.apply_diagnosis(job, job.run())
    assert m.diagnosis is None and m.diagnosis_job() is None  # no second try: the samples before it are gone
    assert "no diagnosis: it needs 0.6 s of samples before the flag" in m.health(0.0, 0.0).message


def test_the_longest_flag_episode_is_the_own_evidence_and_gaps_split_episodes() -> None:
    m = monitor()
    k = 0

    def run(seconds: float, tau_cmd: float | None) -> None:
        nonlocal k
        for _ in range(round(seconds * 1000)):
            m.on_payload(sample(k, k * 1e-3, tau_cmd=tau_cmd), now=k * 1e-3)
            k += 1

    run(2.0, None)
    run(0.3, 0.5)  # flagged from the first few samples on (the filter's e passes rho_c within ms)
    assert m.fault_latched and 0.28 <= m.longest_flag <= 0.3
    # e decays as exp(-beta t), beta = 10/s: still flagged for some 0.4 s, then a gap longer than FLAG_GAP
    run(2.0, None)
    first = m.longest_flag
    assert 0.5 < first < 0.8
    run(0.1, 0.5)  # a second, shorter episode (0.1 s and its decay): the longest stays the first
    run(2.0, None)
    assert m.longest_flag == first
    run(1.2, 0.5)  # one more, longer than the first
    assert m.longest_flag >= 1.18
    h = m.health(0.0, 0.0)
    assert h.longest_flag == m.longest_flag and h.last_flag_t == pytest.approx((k - 1) * 1e-3)
    m.reset()
    assert m.health(0.0, 0.0).longest_flag == 0.0
