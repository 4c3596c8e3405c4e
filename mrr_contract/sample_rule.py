"""What a module's sample is, written once: the rule the wire's decoders and the MCAP reader apply.

A sample is a map of exactly six keys: ``seq``, an integer >= 0 (not a bool), and ``t`` [s], ``q`` [rad],
``qd`` [rad/s], ``tau_cmd`` [Nm, rotor side], ``tau_s`` [Nm, link side], each a number (a float, or an integer
taken as the float it is; not a bool, not a string) and finite. What breaks the rule is refused under one of two
reasons, checked in this order: ``malformed`` (not a map, a key missing or extra, a value of the wrong type) and
``non_finite`` (NaN, an infinity, an integer beyond a float's range).

Who applies it: :func:`mrr_contract.wire.decode_sample_fields` (the agents' path; its usual case, five floats,
is tested inline first and ends where this would), :func:`mrr_contract.recording.read_mcap_recording` (a
recording's JSON samples), and, held to it by ``tests/mrr_contract/test_sample_rule.py``'s one table, the
pydantic model :class:`mrr_contract.wire.SampleMsg` with :func:`~mrr_contract.wire.decode_sample` and the
compiled lane's parser :func:`module_agent._kernels.decode_sample` (which takes only the usual form and leaves
the rest to the rule).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["FLOAT_FIELDS", "SAMPLE_KEYS", "SampleRuleError", "sample_values"]

SAMPLE_KEYS = ("t", "seq", "q", "qd", "tau_cmd", "tau_s")
FLOAT_FIELDS = ("t", "q", "qd", "tau_cmd", "tau_s")
_KEYS = frozenset(SAMPLE_KEYS)


class SampleRuleError(ValueError):
    """A map that is not a sample: ``kind`` ``malformed`` or ``non_finite``, ``detail`` what and where."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind = kind
        self.detail = detail


def sample_values(d: Any) -> tuple[float, int, float, float, float, float]:
    """``(t, seq, q, qd, tau_cmd, tau_s)`` of the decoded map ``d``, by the rule above.

    Raises:
        SampleRuleError: the first rule broken (shape and types before finiteness), named.
    """
    if type(d) is not dict:
        raise SampleRuleError("malformed", f"expected a map, got {type(d).__name__}")
    if d.keys() != _KEYS:
        missing = [k for k in SAMPLE_KEYS if k not in d]
        extra = sorted(str(k) for k in d if k not in _KEYS)
        what = "; ".join(
            part
            for part in (f"missing {', '.join(missing)}" * bool(missing), f"extra {', '.join(extra)}" * bool(extra))
            if part
        )
        raise SampleRuleError("malformed", f"not a sample: {what}")
    seq = d["seq"]
    if type(seq) is not int or seq < 0:
        raise SampleRuleError("malformed", f"field 'seq': {seq!r} is not an integer >= 0")
    for name in FLOAT_FIELDS:
        v = d[name]
        if type(v) is not float and type(v) is not int:
            raise SampleRuleError("malformed", f"field {name!r}: {v!r} is not a number")
    out: list[float] = []
    for name in FLOAT_FIELDS:
        v = d[name]
        try:
            x = float(v)
        except OverflowError:  # an integer beyond a float's range
            x = math.inf
        if not math.isfinite(x):
            raise SampleRuleError("non_finite", f"field {name!r} is {v!r}; values must be finite")
        out.append(x)
    t, q, qd, tau_cmd, tau_s = out
    return t, seq, q, qd, tau_cmd, tau_s
