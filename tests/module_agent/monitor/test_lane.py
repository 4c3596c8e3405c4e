"""The monitor's compiled lane against its pure path: the same residuals, health, counters, state and ring.

The lane (``ModuleMonitor(compiled=True)``, the default when numba is installed) takes the usual sample in one
compiled call and hands every other one, and every flag, to the pure path; these tests feed both the same
streams, with every kind of sample the pure path refuses or treats apart, and compare after each sample.
Floats are compared to 1e-12 relative (the compiled detector's tolerance, test_compiled.py); here they agree
bit for bit.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from module_agent.checkpoint import load_checkpoint, save_checkpoint
from module_agent.factory import build_detector
from module_agent.monitor import ModuleMonitor
from mrr_contract.config import load_detector_config, load_robot_config
from mrr_contract.logs import read_sample_log
from mrr_contract.wire import WireError, decode_sample_fields

kernels = pytest.importorskip("module_agent._kernels", reason="the compiled lane needs numba (a dependency)")

EXAMPLE = Path(__file__).parents[3] / "examples" / "two_link_ramp_fault.csv.gz"
REL = 1e-12
KEYS = ("t", "seq", "q", "qd", "tau_cmd", "tau_s")


def close(a: Any, b: Any) -> bool:
    """Equal, floats to :data:`REL` (NaN equal to NaN), through dicts, lists and tuples."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b or abs(a - b) <= REL * max(abs(a), abs(b))
    return bool(a == b) and type(a) is type(b)


# each way a monitor sends its residuals: (residual_every, residual_batch)
OUTPUTS = [(1, 1), (10, 1), (1, 10)]


def pair(residual_every: int, residual_batch: int = 1) -> tuple[ModuleMonitor, ModuleMonitor]:
    """The same module's monitor twice: on the compiled lane, and on the pure path."""
    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    lane = ModuleMonitor(1, build_detector(robot, cfg, 1), residual_every=residual_every, residual_batch=residual_batch)
    pure = ModuleMonitor(
        1, build_detector(robot, cfg, 1), residual_every=residual_every, residual_batch=residual_batch, compiled=False
    )
    return lane, pure


def example_samples(until: float) -> Iterator[dict[str, Any]]:
    """Module 1's samples of the bundled example (a ramp fault from 29 s, flagged at 29.088 s)."""
    log = read_sample_log(EXAMPLE)
    for k in log.rows_of(1):
        if log.t[k] > until:
            return
        t, qd, tau_cmd, tau_s = float(log.t[k]), float(log.qd[k]), float(log.tau_cmd[k]), float(log.tau_s[k])
        yield {"t": t, "seq": int(k), "q": 0.0, "qd": qd, "tau_cmd": tau_cmd, "tau_s": tau_s}


def spoiled(k: int, good: dict[str, Any], rng: np.random.Generator) -> tuple[bytes, str]:
    """Sample ``good`` as sent, or spoiled in one of the ways the pure path refuses or decodes apart."""
    kind = rng.choice(
        [
            "junk",
            "missing",
            "extra",
            "nan",
            "range",
            "backwards",
            "repeat",
            "older",
            "ints",
            "float32",
            "gap",
            "trailing",
            "reordered",
        ]
    )
    d = dict(good)
    if kind == "junk":
        return bytes(rng.integers(0, 256, size=int(rng.integers(1, 40)), dtype=np.uint8)), kind
    if kind == "missing":
        del d["q"]
    elif kind == "extra":
        d["note"] = 1.0
    elif kind == "nan":
        d[str(rng.choice(["t", "qd", "tau_cmd", "tau_s", "q"]))] = float(rng.choice([math.nan, math.inf, -math.inf]))
    elif kind == "range":
        d["tau_cmd"] = 1e12
    elif kind == "backwards":
        d["t"] = d["t"] - 0.5
    elif kind == "repeat":
        d["seq"] = max(d["seq"] - 1, 0)
    elif kind == "older":
        d["seq"] = max(d["seq"] - 50, 0)
    elif kind == "ints":
        d["q"], d["tau_s"] = 0, round(d["tau_s"])
    elif kind == "float32":
        return msgpack.packb(d, use_single_float=True), kind
    elif kind == "gap":
        d["seq"] = d["seq"] + 7
    elif kind == "trailing":
        return msgpack.packb(d) + b"\x00", kind
    elif kind == "reordered":
        d = {key: d[key] for key in reversed(KEYS)}
    return msgpack.packb(d), kind


def feed_both(lane: ModuleMonitor, pure: ModuleMonitor, payload: bytes, now: float, lag: float | None) -> bool:
    """One payload to both; their residuals equal. Whether the lane holds the state after it."""
    a, b = lane.on_payload(payload, now, lag), pure.on_payload(payload, now, lag)
    assert (a is None) == (b is None), (a, b)
    if a is not None and b is not None:
        assert close(msgpack.unpackb(a), msgpack.unpackb(b)), (msgpack.unpackb(a), msgpack.unpackb(b))
    return lane.lane is not None and lane.lane.active


def same_monitors(lane: ModuleMonitor, pure: ModuleMonitor, now: float) -> None:
    """Everything either says of itself: health, state, counters, latch, the detector, and the ring."""
    assert close(lane.health(now, 1.0).model_dump(), pure.health(now, 1.0).model_dump())
    assert lane.state == pure.state
    for name in ("samples", "missed", "last_seq", "last_t", "last_rx", "rejected", "fault_latched", "detection_time"):
        assert close(getattr(lane, name), getattr(pure, name)), name
    assert close(lane.detector.snapshot(), pure.detector.snapshot())
    n = lane.schedule.ring_n
    assert n == pure.schedule.ring_n
    rows = [tuple(r) for r in np.asarray(lane.schedule.ring)[: min(n, len(pure.schedule.ring))].tolist()]
    assert close(rows, [tuple(r) for r in pure.schedule.ring[: min(n, len(pure.schedule.ring))]])


@pytest.mark.parametrize(("residual_every", "residual_batch"), OUTPUTS)
def test_the_lane_and_the_pure_path_agree_on_a_clean_stream_through_a_fault(
    residual_every: int, residual_batch: int
) -> None:
    lane, pure = pair(residual_every, residual_batch)
    on_lane = on_lane_latched = latched = 0
    for k, s in enumerate(example_samples(until=29.6)):
        taken = feed_both(lane, pure, msgpack.packb(s), now=s["t"], lag=1e-3 * (k % 7))
        on_lane += taken
        if pure.fault_latched:
            latched += 1
            on_lane_latched += taken
        if k % 500 == 0:
            same_monitors(lane, pure, s["t"])
            lane.reported()
            pure.reported()
    same_monitors(lane, pure, 29.6)
    assert lane.fault_latched and lane.detection_time == pytest.approx(29.088, abs=1e-9)
    # the lane took the samples before the flag and, once latched, after it (all but the one that latched)
    assert on_lane > 0.95 * 29_088
    assert latched > 500 and on_lane_latched == latched - 1
    job_lane, job_pure = lane.diagnosis_job(), pure.diagnosis_job()
    assert job_lane is not None and job_pure is not None
    for name in ("t", "e", "tau_cmd", "qd", "tau_s"):
        assert close(getattr(job_lane, name).tolist(), getattr(job_pure, name).tolist()), name
    # a reset: the lane takes the next samples again, from the same state
    lane.reset()
    pure.reset()
    t0 = 29.6
    for k in range(200):
        s = {"t": t0 + 1e-3 * (k + 1), "seq": 10**6 + k, "q": 0.0, "qd": 0.1, "tau_cmd": 0.0, "tau_s": 0.0}
        feed_both(lane, pure, msgpack.packb(s), now=s["t"], lag=None)
    same_monitors(lane, pure, t0 + 0.2)


def latched_then_toggling(lane: ModuleMonitor, pure: ModuleMonitor) -> Iterator[tuple[bytes, float]]:
    """The bundled ramp to its flag and a little after, then its 25-29 s again (shifted past its end) with a
    bias of 0.5 Nm on the command switched on and off every 0.3 s: a latched module whose flag falls and rises."""
    samples = list(example_samples(until=30.5))
    for s in samples:
        yield msgpack.packb(s), s["t"]
    seq = samples[-1]["seq"]
    for s in samples:
        if 25.0 < s["t"] <= 29.0:
            t = s["t"] + 6.0
            seq += 1
            bias = 0.5 if int((t - 31.0) / 0.3) % 2 else 0.0
            yield msgpack.packb({**s, "t": t, "seq": seq, "tau_cmd": s["tau_cmd"] + bias}), t


@pytest.mark.parametrize(("residual_every", "residual_batch"), OUTPUTS)
def test_a_latched_module_stays_on_the_lane_through_its_flag_episodes(residual_every: int, residual_batch: int) -> None:
    lane, pure = pair(residual_every, residual_batch)
    pure.end_watch = lane.end_watch = 3.0  # the rows after the flag kept to 32.088 s, not after
    flags: list[bool] = []
    on_lane = latched = 0
    for k, (payload, t) in enumerate(latched_then_toggling(lane, pure)):
        res = lane.on_payload(payload, t, None)
        same = pure.on_payload(payload, t, None)
        assert (res is None) == (same is None)
        if res is not None and same is not None:
            assert close(msgpack.unpackb(res), msgpack.unpackb(same))
            fault = msgpack.unpackb(same)["fault"]
            flags += fault if isinstance(fault, list) else [fault]
        if pure.fault_latched:
            latched += 1
            on_lane += lane.lane is not None and lane.lane.active
        if k % 250 == 0:
            same_monitors(lane, pure, t)
            if pure.fault_latched:
                a, b = lane.diagnosis_job(), pure.diagnosis_job()
                assert (a is None) == (b is None)
                if a is not None and b is not None:
                    assert close(a.t.tolist(), b.t.tolist()) and close(a.e.tolist(), b.e.tolist())
    same_monitors(lane, pure, 35.0)
    rises = sum(1 for a, b in itertools.pairwise(flags) if b and not a)
    assert rises >= 3, rises  # the flag fell and rose again, while latched
    assert pure.longest_flag > 0.0 and lane.health(35.0, 0.0).longest_flag == pure.longest_flag
    assert on_lane > 0.95 * latched
    assert (
        lane.schedule.since_n == pure.schedule.since_n
        and pure.schedule.since[pure.schedule.since_n - 1, 0] <= 32.088 + 1e-9
    )


def test_the_rows_after_a_flag_outgrow_their_room_and_the_pure_path_makes_more() -> None:
    lane, pure = pair(1)
    grown = False
    for payload, t in latched_then_toggling(lane, pure):
        feed_both(lane, pure, payload, now=t, lag=None)
        if lane.fault_latched and not grown:
            lane.sync()
            lane.schedule.since = lane.schedule.since[: lane.schedule.since_n + 5].copy()  # five rows of room left
            grown = True
    assert (
        grown and len(lane.schedule.since) > lane.schedule.since_n + 5
    )  # the sixth went the pure way, which made room
    same_monitors(lane, pure, 35.0)
    a, b = lane.diagnosis_job(), pure.diagnosis_job()
    assert a is not None and b is not None
    for name in ("t", "e", "tau_cmd", "qd", "tau_s"):
        assert close(getattr(a, name).tolist(), getattr(b, name).tolist()), name


@pytest.mark.parametrize(
    ("residual_every", "residual_batch", "seed"), [(1, 1, 0), (1, 1, 1), (1, 1, 2), (10, 1, 0), (10, 1, 1), (1, 10, 2)]
)
def test_the_lane_and_the_pure_path_agree_on_every_kind_of_spoiled_sample(
    residual_every: int, residual_batch: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    lane, pure = pair(residual_every, residual_batch)
    kinds: set[str] = set()
    on_lane = 0
    for k, s in enumerate(example_samples(until=12.0)):
        payload = msgpack.packb(s)
        if rng.random() < 0.02:
            payload, kind = spoiled(k, s, rng)
            kinds.add(kind)
        # none, a clock ahead (a negative lag), or NaN (0 on the pure path)
        lag = None if rng.random() < 0.3 else (math.nan if rng.random() < 0.01 else float(rng.normal(0.01, 0.05)))
        on_lane += feed_both(lane, pure, payload, now=s["t"], lag=lag)
        if k % 997 == 0:
            same_monitors(lane, pure, s["t"])
            lane.reported()
            pure.reported()
    same_monitors(lane, pure, 12.0)
    assert len(kinds) >= 10 and sum(lane.rejected.values()) > 50
    assert on_lane > 0.9 * 12_000  # the lane took the stream back after each spoiled sample


def test_a_publisher_whose_samples_are_not_in_the_usual_form_gets_the_pure_path_without_the_lanes_trips() -> None:
    lane, pure = pair(10)
    on_lane = 0
    for k, s in enumerate(example_samples(until=3.0)):
        payload = msgpack.packb({**s, "q": 0})  # q as an integer: valid, but not the lane's form
        on_lane += feed_both(lane, pure, payload, now=s["t"], lag=None)
        if k % 500 == 0:
            same_monitors(lane, pure, s["t"])
    same_monitors(lane, pure, 3.0)
    assert (
        on_lane == 0 and lane.lane is not None and lane.lane.pause > 0
    )  # it tried, then sits out LANE_PAUSE samples at a time
    # the usual form again: the lane takes the samples back once its pause is over
    for s in example_samples(until=5.0):
        if s["t"] > 3.0:
            on_lane += feed_both(lane, pure, msgpack.packb(s), now=s["t"], lag=None)
    assert on_lane > 0
    same_monitors(lane, pure, 5.0)


def test_a_checkpoint_loaded_while_the_lane_holds_the_state_replaces_it(tmp_path: Path) -> None:
    donor, _ = pair(1)
    for s in example_samples(until=3.0):
        donor.on_payload(msgpack.packb(s), s["t"])
    save_checkpoint(tmp_path / "donor.json", donor, "paper_two_link", "digest", 100.0)
    lane, _ = pair(1)
    for s in example_samples(until=1.0):
        lane.on_payload(msgpack.packb(s), s["t"])
    assert lane.lane is not None and lane.lane.active
    assert load_checkpoint(tmp_path / "donor.json", lane, "paper_two_link", "digest", 110.0, 60.0)
    assert close(lane.detector.snapshot(), donor.detector.snapshot()) and lane.last_seq == donor.last_seq


def test_a_checkpoint_taken_from_the_lane_is_the_pure_paths(tmp_path: Path) -> None:
    lane, pure = pair(1)
    for s in example_samples(until=5.0):
        feed_both(lane, pure, msgpack.packb(s), now=s["t"], lag=None)
    assert (
        lane.lane is not None and lane.lane.active
    )  # the lane holds the state: the checkpoint must take it from there
    for m, name in ((lane, "lane"), (pure, "pure")):
        save_checkpoint(tmp_path / f"{name}.json", m, "paper_two_link", "digest", 100.0)
    saved = {name: json.loads((tmp_path / f"{name}.json").read_text()) for name in ("lane", "pure")}
    assert close(saved["lane"], saved["pure"])
    resumed, _ = pair(1)
    assert load_checkpoint(tmp_path / "lane.json", resumed, "paper_two_link", "digest", 110.0, 60.0)
    for s in example_samples(until=6.0):
        if s["t"] > 5.0:
            feed_both(resumed, pure, msgpack.packb(s), now=s["t"], lag=None)
    resumed.sync()  # the detector object is the lane's only after it
    assert close(resumed.detector.snapshot(), pure.detector.snapshot())


def test_reading_the_counters_or_the_state_takes_them_back_from_the_lane() -> None:
    lane, pure = pair(1)
    for s in example_samples(until=1.0):
        gapped = {**s, "seq": s["seq"] * 2}  # a gap before each sample: missed counts them
        feed_both(lane, pure, msgpack.packb(gapped), now=s["t"], lag=0.25)
    assert lane.lane is not None and lane.lane.active
    assert lane.missed == pure.missed > 0 and lane.last_seq == pure.last_seq and lane.last_t == pure.last_t
    assert lane.lane is not None and not lane.lane.active  # read through sync(): the next sample goes back
    assert lane.health(1.0, 0.0).lag == pure.health(1.0, 0.0).lag == 0.25


def test_without_the_compiled_kernels_the_monitor_runs_the_pure_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MRR_ENGINE", "python")
    lane, pure = pair(1)
    for s in example_samples(until=0.5):
        assert not feed_both(lane, pure, msgpack.packb(s), now=s["t"], lag=None)
    same_monitors(lane, pure, 0.5)


# ---------------------------------------------------------------- the lane's decoder
FLOATS = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-(2**63), 2**64 - 1) | st.booleans() | st.none()
SEQS = st.integers(-(2**63), 2**64 - 1) | st.floats() | st.booleans() | st.text(max_size=3)


@st.composite
def payloads(draw: st.DrawFn) -> bytes:
    """Samples in the usual form, or near it: other types, keys, orders, widths and trailing bytes."""
    d: dict[Any, Any] = {k: draw(st.floats(allow_nan=False, allow_infinity=False, width=64)) for k in KEYS}
    d["seq"] = draw(st.integers(0, 2**53 - 1))
    for key in draw(st.lists(st.sampled_from(KEYS), max_size=2)):
        d[key] = draw(SEQS if key == "seq" else FLOATS)
    if draw(st.booleans()):
        d.pop(draw(st.sampled_from(KEYS)))
    if draw(st.integers(0, 9)) == 0:
        d[draw(st.sampled_from(["tau", "tau_cmdx", "sEq", "", "t "]))] = 0.0
    order = draw(st.permutations(list(d)))
    single = draw(st.integers(0, 9)) == 0
    out: bytes
    try:
        out = msgpack.packb({k: d[k] for k in order}, use_single_float=single)
    except OverflowError:  # beyond float32's range: as float64
        out = msgpack.packb({k: d[k] for k in order})
    if draw(st.integers(0, 9)) == 0:
        out += draw(st.binary(min_size=1, max_size=3))
    if draw(st.integers(0, 9)) == 0:
        cut = draw(st.integers(0, len(out) - 1))
        out = out[:cut]
    return out


@settings(max_examples=600, deadline=None)
@given(payloads())
def test_each_sample_the_lane_decodes_the_pure_decoder_takes_with_the_same_values(payload: bytes) -> None:
    taken, *values = kernels.decode_sample(payload)
    try:
        pure: tuple[Any, ...] | None = decode_sample_fields(payload)
    except WireError:
        pure = None
    if taken:
        assert pure is not None and tuple(values) == pure
        assert [type(v) for v in pure] == [float, int, float, float, float, float]


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=5, max_size=5),
    st.integers(0, 2**53 - 1),
    st.permutations(list(KEYS)),
)
def test_the_lane_decodes_every_sample_in_the_usual_form(floats: list[float], seq: int, order: list[str]) -> None:
    d = dict(zip(("t", "q", "qd", "tau_cmd", "tau_s"), floats, strict=True)) | {"seq": seq}
    payload = msgpack.packb({k: d[k] for k in order})
    taken, *values = kernels.decode_sample(payload)
    pure = decode_sample_fields(payload)
    assert taken and tuple(values) == pure
    assert all(math.copysign(1.0, a) == math.copysign(1.0, b) for a, b in zip(values, pure, strict=True))  # -0.0


def test_the_lane_is_warmed_up_before_the_first_sample_where_it_can_run(monkeypatch: pytest.MonkeyPatch) -> None:
    from module_agent import compiled

    assert compiled.warm_up_lane()
    monkeypatch.setenv("MRR_ENGINE", "python")
    assert not compiled.warm_up_lane()
