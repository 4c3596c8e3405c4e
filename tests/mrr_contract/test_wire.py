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


from mrr_contract.wire import ResidualMsg, decode_sample_fields, encode_residual  # noqa: E402

field_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.booleans(),
    st.text(max_size=3),
    st.none(),
)


@given(st.dictionaries(st.sampled_from(["t", "seq", "q", "qd", "tau_cmd", "tau_s", "x"]), field_values, max_size=7))
def test_fast_decoder_agrees_with_the_model(d: dict) -> None:
    # the agent's hot path accepts and refuses exactly what the pydantic model does, with the same kind
    payload = msgpack.packb(d)
    try:
        ref = decode_sample(payload)
    except WireError as exc:
        ref_kind = exc.kind
        try:
            decode_sample_fields(payload)
        except WireError as fast:
            assert fast.kind == ref_kind
        else:
            raise AssertionError(f"fast decoder accepted {d!r}")
        return
    assert decode_sample_fields(payload) == (ref.t, ref.seq, ref.q, ref.qd, ref.tau_cmd, ref.tau_s)


@pytest.mark.parametrize(("payload", "kind"), [(b"\xc1", "not_msgpack"), (msgpack.packb([1]), "malformed")])
def test_fast_decoder_kinds(payload: bytes, kind: str) -> None:
    with pytest.raises(WireError) as info:
        decode_sample_fields(payload)
    assert info.value.kind == kind


def test_fast_residual_encoding_is_a_residual_message() -> None:
    msg = decode(ResidualMsg, encode_residual(1, 0.5, 7, 1e-3, 2e-3, False, 0.01, 0.011, (0.1, 0.01, 0.01, 70.0)))
    assert msg.seq == 7 and msg.theta_hat == [0.1, 0.01, 0.01, 70.0]
