"""The agent's logic without the transport: rejection counts, latching, levels, staleness, diagnosis."""

from __future__ import annotations

from pathlib import Path

import msgpack
import pytest

from module_agent.factory import build_detector
from module_agent.monitor import DiagnosisJob, ModuleMonitor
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


EXAMPLE = Path(__file__).parents[3] / "examples" / "two_link_ramp_fault.csv.gz"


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


def latched_on_the_ramp() -> tuple[ModuleMonitor, DiagnosisJob]:
    """Module 1's monitor fed the bundled example to 29.5 s (its ramp flagged at 29.088 s), and its first job."""
    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    m = ModuleMonitor(1, build_detector(robot, cfg, 1))
    feed(m, read_sample_log(EXAMPLE), 1, until=29.5)
    job = m.diagnosis_job()
    assert job is not None
    return m, job


def test_a_reset_drops_the_diagnosis_and_a_late_result_of_the_old_fault() -> None:
    m, job = latched_on_the_ramp()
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


def test_decimated_residuals_keep_each_window_peak_and_every_flag_change() -> None:
    from mrr_contract.wire import ResidualMsg, decode

    robot = load_robot_config()
    every = ModuleMonitor(1, build_detector(robot, load_detector_config(robot=robot), 1))
    one_in_10 = ModuleMonitor(1, build_detector(robot, load_detector_config(robot=robot), 1), residual_every=10)
    # normal samples with a varying command (|e| changes from sample to sample), then a fault, then normal again
    payloads = []
    for k in range(300):
        bump = 0.004 * ((k * 7) % 5) if k < 200 or k >= 250 else 2.0
        payloads.append(sample(k, k * 1e-3, tau_cmd=0.03 + bump))
    full = [decode(ResidualMsg, out) for p in payloads if (out := every.on_payload(p, now=0.0)) is not None]
    kept = [decode(ResidualMsg, out) for p in payloads if (out := one_in_10.on_payload(p, now=0.0)) is not None]
    assert len(full) == 300
    flags = [r.fault for r in full]
    edges = {full[k].seq for k in range(1, 300) if flags[k] != flags[k - 1]}
    assert edges and edges <= {r.seq for r in kept}  # each change of the flag is published, at once
    # between the edges, one residual per 10 samples: the one of largest |e| in its window
    assert 300 // 10 - 2 <= len(kept) <= 300 // 10 + 2 * len(edges)
    by_seq = {r.seq: r for r in full}
    start = 0
    for r in kept:
        if r.seq in edges:
            start = r.seq + 1
            continue
        window = [by_seq[s] for s in range(start, start + 10)]
        assert r.seq == max(window, key=lambda w: abs(w.e)).seq
        assert r == by_seq[r.seq]  # the residual itself, untouched
        start += 10
    # the detector saw every sample either way
    assert one_in_10.samples == every.samples == 300 and one_in_10.fault_latched == every.fault_latched


def test_an_agent_that_falls_behind_its_samples_says_so_and_warns() -> None:
    from module_agent.monitor import LAG_WARN

    m = monitor()
    for k in range(100):  # handled at once: a lag of a millisecond, reported, OK
        m.on_payload(sample(k, k * 1e-3), now=k * 1e-3, lag=1e-3)
    h = m.health(0.1, 0.0)
    assert h.level == Level.OK and h.lag == pytest.approx(1e-3) and h.missed_recent == 0
    m.reported()
    for k in range(100, 200):  # a queue builds up: each sample handled later than the one before
        m.on_payload(sample(k, k * 1e-3), now=0.1 + k * 1e-3, lag=(k - 100) * 0.01)
    h = m.health(0.3, 0.0)
    assert (k - 100) * 0.01 > LAG_WARN
    assert h.level == Level.WARN and h.lag == pytest.approx(0.99) and "behind its samples by 0.99 s" in h.message
    m.reported()  # the next period, caught up: OK again
    m.on_payload(sample(200, 0.2), now=0.31, lag=0.002)
    assert m.health(0.31, 0.0).level == Level.OK
    m.reported()
    # a sample without a timestamp leaves the lag unknown, not zero
    m.on_payload(sample(201, 0.201), now=0.32)
    assert m.health(0.32, 0.0).lag is None
    # a clock a little ahead of the publisher's gives a negative lag: no lag
    m.on_payload(sample(202, 0.202), now=0.33, lag=-0.003)
    assert m.health(0.33, 0.0).lag == 0.0


def test_a_steady_loss_of_samples_warns_a_stray_one_does_not() -> None:
    m = monitor()
    seq = 0
    for _ in range(500):
        m.on_payload(sample(seq, seq * 1e-3), now=seq * 1e-3)
        seq += 1
    seq += 1  # one lost in 501 (0.2 %): counted, not an alarm
    m.on_payload(sample(seq, seq * 1e-3), now=seq * 1e-3)
    h = m.health(seq * 1e-3, 0.0)
    assert h.level == Level.OK and h.missed_recent == 1 and h.missed == 1
    m.reported()
    for _ in range(100):  # every other sample lost
        seq += 2
        m.on_payload(sample(seq, seq * 1e-3), now=seq * 1e-3)
    h = m.health(seq * 1e-3, 0.0)
    assert h.level == Level.WARN and h.missed_recent == 100 and "100 of 200 samples missed" in h.message
    assert h.missed == 101
    m.reported()
    assert m.health(seq * 1e-3, 0.0).missed_recent == 0
