"""Every residual, N to a message (:class:`module_agent.monitor.batching.ResidualBatch`, ``--residual-batch``)."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from module_agent.factory import build_detector
from module_agent.kernel_layout import BATCH_COLUMNS, batch_bytes
from module_agent.monitor import ModuleMonitor
from module_agent.monitor.batching import ResidualBatch
from mrr_contract.config import load_detector_config, load_robot_config
from mrr_contract.wire import ResidualBatchMsg, ResidualMsg, decode, encode_residual_batch
from tests.module_agent.monitor.test_lane import example_samples


def row(seq: int, flag: bool) -> tuple[object, ...]:
    """A residual's row for sample ``seq`` (t, seq, e, threshold, fault, tau_f, tau_f_hat, theta_hat)."""
    return (seq * 1e-3, seq, 0.1 * seq, 1.0, flag, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0))


def run(size: int, flags: list[bool]) -> list[list[tuple[int, bool]]]:
    """Each batch sent for samples 0, 1, ... with these flags, as its (seq, fault) pairs; then what a flush sends."""
    batch, out = ResidualBatch(size), []
    for seq, flag in enumerate(flags):
        sent = batch.offer(3, row(seq, flag))
        if sent is not None:
            out.append(sent)
    rest = batch.flush(3)
    if rest is not None:
        out.append(rest)
    assert batch.flush(3) is None  # nothing twice
    batches = [decode(ResidualBatchMsg, b) for b in out]
    assert all(b.module == 3 for b in batches)
    return [list(zip(b.seq, b.fault, strict=True)) for b in batches]


@pytest.mark.parametrize(
    ("size", "flags", "batches"),
    [
        # N at a time; what is left goes with the flush
        (3, [False] * 7, [[0, 1, 2], [3, 4, 5], [6]]),
        # a rising flag ends its batch at once, the flagged sample last; so does the flag's fall
        (4, [False, False, True, True, True, True, True, False, False], [[0, 1, 2], [3, 4, 5, 6], [7], [8]]),
        # a flag on the first sample of a batch: a batch of one
        (5, [True, False], [[0], [1]]),
        (2, [], []),
    ],
)
def test_a_batch_goes_out_full_or_with_a_flags_change(size: int, flags: list[bool], batches: list[list[int]]) -> None:
    got = run(size, flags)
    assert [[seq for seq, _ in b] for b in got] == batches
    # every residual went out once, in order, with its own flag
    assert [pair for b in got for pair in b] == list(enumerate(flags))


def test_a_batch_of_fewer_than_two_or_more_than_the_wire_carries_is_refused() -> None:
    for size in (0, 1, 1001):
        with pytest.raises(ValueError, match=r"residual_batch: -?\d+; a batch holds 2 to 1000"):
            ResidualBatch(size)


def test_thinning_and_batching_are_not_both_asked() -> None:
    robot = load_robot_config()
    det = build_detector(robot, load_detector_config(robot=robot), 1)
    with pytest.raises(ValueError, match="residual_batch 10 and residual_every 10"):
        ModuleMonitor(1, det, residual_every=10, residual_batch=10)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_batching_monitor_sends_every_residual_one_at_a_time_would(compiled: bool) -> None:
    # the bundled ramp through its flag (29.088 s): batched by 10, then flushed, against one message each
    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    one = ModuleMonitor(1, build_detector(robot, cfg, 1), compiled=compiled)
    batched = ModuleMonitor(1, build_detector(robot, cfg, 1), residual_batch=10, compiled=compiled)
    assert batched.residual_batch == 10 and one.residual_batch == 1
    singles: list[ResidualMsg] = []
    batches: list[ResidualBatchMsg] = []
    for s in example_samples(until=29.5):
        payload = msgpack.packb(s)
        single = one.on_payload(payload, s["t"])
        assert single is not None
        singles.append(decode(ResidualMsg, single))
        sent = batched.on_payload(payload, s["t"])
        if sent is not None:
            batches.append(decode(ResidualBatchMsg, sent))
    rest = batched.flush_residuals()
    if rest is not None:
        batches.append(decode(ResidualBatchMsg, rest))
    assert [r for b in batches for r in b.residuals()] == singles
    assert max(len(b.t) for b in batches) == 10
    # the flag's change ended its batch: the first flagged residual is the last of its batch
    first = next(k for k, b in enumerate(batches) if any(b.fault))
    assert batches[first].fault[-1] and not any(batches[first].fault[:-1])
    assert batches[first].t[-1] == pytest.approx(29.088, abs=1e-9)
    assert one.flush_residuals() is None


@pytest.mark.parametrize("n", [1, 15, 16, 300, 1000])
def test_the_lanes_encoding_of_a_batch_is_the_wires_byte_for_byte(n: int) -> None:
    # msgpack's forms by size: fixarray up to 15, array16 from 16; seqs of 1 to 9 bytes; floats of every kind
    from module_agent import compiled

    kernels = compiled._kernels() if compiled.available() else None
    if kernels is None:
        pytest.skip("numba is not installed: no compiled lane")
    rng = np.random.default_rng(n)
    rows = np.zeros((n, BATCH_COLUMNS))
    rows[:, 0] = np.cumsum(rng.uniform(1e-4, 1e-3, n))
    rows[:, 1] = np.sort(rng.choice([0, 5, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**53 - 1], n))
    rows[:, 1] = rows[:, 1] + np.arange(n)  # increasing
    special = [0.0, -0.0, 5e-324, -1e308, math.pi, -1e-12]
    for col in range(2, 10):
        rows[:, col] = rng.normal(0.0, 10.0 ** rng.integers(-6, 6), n)
        rows[: len(special), col][: min(n, len(special))] = special[: min(n, len(special))]
    rows[:, 10] = rng.integers(0, 2, n)
    buf = np.zeros(batch_bytes(n), dtype=np.uint8)
    written = kernels.encode_batch(buf, 77, rows, n)
    pure = encode_residual_batch(
        77,
        [(r[0], int(r[1]), r[2], r[3], r[10] != 0.0, r[4], r[5], tuple(r[6:10])) for r in rows.tolist()],
    )
    assert written <= len(buf)
    assert buf[:written].tobytes() == pure
