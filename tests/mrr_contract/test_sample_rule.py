"""One rule of what a sample is, one table: every reader of samples takes and refuses the same maps.

The readers: the rule itself (:func:`mrr_contract.sample_rule.sample_values`), the agents' decoder
(:func:`mrr_contract.wire.decode_sample_fields`), the pydantic model (:func:`mrr_contract.wire.decode_sample`),
the compiled lane's parser (:func:`module_agent._kernels.decode_sample`: it takes only the usual form, five
float64s and a seq below 2**53, and leaves the rest to the others) and a recording's JSON reader
(:mod:`mrr_contract.recording`). Each row is a map, the verdict (the values, or the reason) and which encodings
can carry it (msgpack has no integer beyond 64 bits; JSON carries NaN as ``NaN``).
"""

from __future__ import annotations

import json
import math
from typing import Any

import msgpack
import pytest

from mrr_contract.channels import MESSAGE_ENCODING
from mrr_contract.recording import McapMessage, _fields
from mrr_contract.sample_rule import SampleRuleError, sample_values
from mrr_contract.wire import WireError, decode_sample, decode_sample_fields

GOOD: dict[str, Any] = {"t": 0.5, "seq": 7, "q": 0.1, "qd": -0.2, "tau_cmd": 0.03, "tau_s": -1.5}
VALUES = (0.5, 7, 0.1, -0.2, 0.03, -1.5)
MALFORMED, NON_FINITE = "malformed", "non_finite"


DROP = object()  # with_(key=DROP): the key left out


def with_(**change: Any) -> dict[str, Any]:
    return {k: v for k, v in (GOOD | change).items() if v is not DROP}


# (name, the map, the verdict: values or a reason, in the usual form for the compiled lane)
TABLE: list[tuple[str, Any, tuple[Any, ...] | str, bool]] = [
    ("five floats", GOOD, VALUES, True),
    ("keys in another order", dict(reversed(list(GOOD.items()))), VALUES, True),
    ("integers for floats", with_(t=2, qd=0), (2.0, 7, 0.1, 0.0, 0.03, -1.5), False),
    ("minus zero", with_(q=-0.0), (0.5, 7, -0.0, -0.2, 0.03, -1.5), True),
    ("seq 0", with_(seq=0), (0.5, 0, 0.1, -0.2, 0.03, -1.5), True),
    ("the largest 64-bit integer", with_(tau_s=2**63 - 1), (0.5, 7, 0.1, -0.2, 0.03, float(2**63 - 1)), False),
    ("NaN", with_(qd=math.nan), NON_FINITE, False),
    ("an infinity", with_(tau_cmd=-math.inf), NON_FINITE, False),
    ("an integer beyond a float", with_(t=10**400), NON_FINITE, False),
    ("a bool for a float", with_(q=True), MALFORMED, False),
    ("a string for a float", with_(qd="0.2"), MALFORMED, False),
    ("null for a float", with_(tau_s=None), MALFORMED, False),
    ("a list for a float", with_(t=[0.5]), MALFORMED, False),
    ("a negative seq", with_(seq=-1), MALFORMED, False),
    ("a float seq", with_(seq=7.0), MALFORMED, False),
    ("a bool seq", with_(seq=True), MALFORMED, False),
    ("a key missing", with_(tau_s=DROP), MALFORMED, False),
    ("a key extra", GOOD | {"tau": 0.0}, MALFORMED, False),
    ("a key misspelt", {("sEq" if k == "seq" else k): v for k, v in GOOD.items()}, MALFORMED, False),
    ("not a map", [0.5, 7, 0.1, -0.2, 0.03, -1.5], MALFORMED, False),
    # a type error is named before a value that is not finite
    ("NaN and a string", with_(t=math.nan, q="x"), MALFORMED, False),
    ("NaN and a bad seq", with_(t=math.nan, seq=-3), MALFORMED, False),
]


def _msgpack(d: Any) -> bytes | None:
    try:
        out: bytes = msgpack.packb(d)
    except (OverflowError, TypeError):
        return None  # msgpack carries no integer beyond 64 bits
    return out


def _same(got: tuple[Any, ...], want: tuple[Any, ...]) -> bool:
    return got == want and all(math.copysign(1.0, a) == math.copysign(1.0, b) for a, b in zip(got, want, strict=True))


@pytest.mark.parametrize(("name", "d", "verdict", "usual"), TABLE, ids=[row[0] for row in TABLE])
def test_every_reader_of_samples_keeps_the_one_rule(name: str, d: Any, verdict: Any, usual: bool) -> None:
    # the rule
    if isinstance(verdict, tuple):
        assert _same(sample_values(d), verdict)
    else:
        with pytest.raises(SampleRuleError) as info:
            sample_values(d)
        assert info.value.kind == verdict
    # the wire: the agents' decoder and the model, the same values or the same reason
    payload = _msgpack(d)
    if payload is not None:
        for decoder in (decode_sample_fields, lambda p: tuple(decode_sample(p).model_dump().values())):
            if isinstance(verdict, tuple):
                assert _same(tuple(decoder(payload)), verdict), decoder
            else:
                with pytest.raises(WireError) as wire:
                    decoder(payload)
                assert wire.value.kind == verdict, decoder
    # a recording's JSON sample
    message = McapMessage("/module/1/sample", 1, 1, 1, json.dumps(d).encode(), "mrr.Sample", MESSAGE_ENCODING)
    if isinstance(verdict, tuple):
        assert _same(_fields(message, 1), verdict)
    else:
        with pytest.raises(ValueError, match="message 1 of /module/1/sample"):
            _fields(message, 1)


@pytest.mark.parametrize(("name", "d", "verdict", "usual"), TABLE, ids=[row[0] for row in TABLE])
def test_the_compiled_parser_takes_the_usual_form_and_nothing_the_rule_refuses(
    name: str, d: Any, verdict: Any, usual: bool
) -> None:
    kernels = pytest.importorskip("module_agent._kernels", reason="the compiled lane needs numba")
    payload = _msgpack(d)
    if payload is None:
        pytest.skip("msgpack cannot carry it")
    taken, *values = kernels.decode_sample(payload)
    assert taken == usual  # the usual form always; anything else left to the pure decoder
    if taken:
        assert isinstance(verdict, tuple) and _same(tuple(values), verdict)
