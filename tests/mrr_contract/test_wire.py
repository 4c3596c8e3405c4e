"""The wire contract: keys, sample decoding (every way a payload can be wrong), codec round trips."""

from __future__ import annotations

import contextlib
import math

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mrr_contract.wire import HealthMsg, Keys, SampleMsg, WireError, decode, decode_sample, encode

GOOD = {"t": 1.0, "seq": 3, "q": 0.1, "qd": 0.2, "tau_cmd": 0.01, "tau_s": 0.3}


def test_keys() -> None:
    k = Keys("paper_two_link")
    assert k.sample(2) == "mrr/paper_two_link/module/2/sample"
    assert k.agent(1) == "mrr/paper_two_link/agent/1"
    assert k.all_agents == "mrr/paper_two_link/agent/*"
    assert k.supervisor_health == "mrr/paper_two_link/supervisor/health"
    assert k.module_of("mrr/paper_two_link/module/12/health") == 12
    assert k.module_of("mrr/paper_two_link/agent/3") == 3
    assert k.module_of("mrr/other/agent/3") is None
    with pytest.raises(ValueError, match="robot"):
        Keys("two link")


@pytest.mark.parametrize(
    ("payload", "kind"),
    [
        (b"\xc1", "not_msgpack"),
        (b"", "not_msgpack"),
        (msgpack.packb([1, 2, 3]), "malformed"),
        (msgpack.packb({**GOOD, "extra": 1}), "malformed"),
        (msgpack.packb({k: v for k, v in GOOD.items() if k != "qd"}), "malformed"),
        (msgpack.packb({**GOOD, "qd": "fast"}), "malformed"),
        (msgpack.packb({**GOOD, "seq": -1}), "malformed"),
        (msgpack.packb({**GOOD, "seq": 1.5}), "malformed"),
        (msgpack.packb({**GOOD, "seq": True}), "malformed"),
        (msgpack.packb({**GOOD, "tau_s": math.nan}), "non_finite"),
        (msgpack.packb({**GOOD, "t": math.inf}), "non_finite"),
        (msgpack.packb({1: 2}), "malformed"),
    ],
)
def test_bad_samples_are_classified(payload: bytes, kind: str) -> None:
    with pytest.raises(WireError) as info:
        decode_sample(payload)
    assert info.value.kind == kind


def test_integers_are_numbers() -> None:
    msg = decode_sample(msgpack.packb({**GOOD, "t": 2, "qd": 0}))
    assert msg.t == 2.0 and msg.qd == 0.0


@given(st.binary(max_size=64))
def test_random_bytes_never_escape_as_anything_but_wire_errors(payload: bytes) -> None:
    with contextlib.suppress(WireError):
        decode_sample(payload)


def test_round_trip() -> None:
    h = HealthMsg(module=1, level=2, state="fault", message="x", stamp=1.5, fault_latched=True, detection_time=6.1)
    assert decode(HealthMsg, encode(h)) == h
    s = SampleMsg(**GOOD)
    assert decode_sample(encode(s)) == s
