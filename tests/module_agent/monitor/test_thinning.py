"""Which residuals go out (:class:`module_agent.monitor.thinning.ResidualThinning`)."""

from __future__ import annotations

from dataclasses import dataclass

import msgpack
import pytest

from module_agent.monitor.thinning import ResidualThinning


@dataclass
class _Outputs:
    """What the thinning reads of a detector after its step."""

    e: float = 0.0
    threshold: float = 1.0
    tau_f: float = 0.0
    tau_f_hat: float = 0.0
    theta_hat: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)


def run(every: int, es: list[float], flags: list[bool]) -> list[tuple[int, float, bool]]:
    """(seq, e, fault) of each residual sent for samples 0, 1, ... with these residuals and flags."""
    thinning, det, out = ResidualThinning(every), _Outputs(), []
    for seq, (e, flag) in enumerate(zip(es, flags, strict=True)):
        det.e = e
        sent = thinning.offer(3, det, seq * 1e-3, seq, flag)  # type: ignore[arg-type]
        if sent is not None:
            r = msgpack.unpackb(sent)
            assert r["module"] == 3 and r["t"] == r["seq"] * 1e-3  # the residual of the sample it names
            out.append((r["seq"], r["e"], r["fault"]))
    return out


def test_every_residual_goes_out_with_every_1() -> None:
    es = [0.1, -0.2, 0.3]
    assert run(1, es, [False, True, False]) == [(0, 0.1, False), (1, -0.2, True), (2, 0.3, False)]


def test_one_in_n_goes_out_the_one_of_largest_abs_e() -> None:
    es = [0.1, -0.5, 0.2, 0.0, 0.3, 0.1, -0.15, 0.05, 0.0, 0.0]
    assert run(5, es, [False] * 10) == [(1, -0.5, False), (6, -0.15, False)]


@pytest.mark.parametrize(
    ("flags", "sent"),
    [
        # a flag rising at sample 3: out at once, and a new window from sample 4
        ([False, False, False, True, True, True, True, True], [3, 4]),
        # rising at 2, falling at 5: each out at once
        ([False, False, True, True, True, False, False, False], [2, 5]),
    ],
)
def test_a_flag_change_goes_out_at_once_and_starts_a_new_window(flags: list[bool], sent: list[int]) -> None:
    es = [0.0] * len(flags)
    es[4] = es[0] = 0.9  # the largest |e| of the first window would be sample 0, but sample 3's flag comes first
    got = run(4, es, flags)
    assert [seq for seq, _, _ in got][: len(sent)] == sent, got
    assert all(fault == flags[seq] for seq, _, fault in got)


def test_a_window_started_before_a_flag_change_is_not_sent() -> None:
    # samples 0-2 in a window, the flag at 3: those three are superseded by the change (none of them sent)
    got = run(4, [0.5, 0.6, 0.7, 0.1], [False, False, False, True])
    assert got == [(3, 0.1, True)]
