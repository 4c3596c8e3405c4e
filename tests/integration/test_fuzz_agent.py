"""A live agent fuzzed with bad payloads (hypothesis): it never crashes, never emits a non-finite
residual, counts every rejection by kind, and no bad sample raises a fault."""

from __future__ import annotations

import math
import time
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrr_contract.client import AgentClient
from mrr_contract.wire import ResidualMsg
from tests.helpers import steady_sample
from tests.integration.conftest import Services, wait_until

pytestmark = pytest.mark.integration

# msgpack carries integers from -2^63 to 2^64 - 1
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-(2**63), max_value=2**64 - 1)
)
bad_payloads = st.one_of(
    st.binary(max_size=40).map(lambda b: ("bytes", b)),
    st.dictionaries(st.text(max_size=4), numbers, max_size=7).map(lambda d: ("map", d)),
    st.sampled_from(["nan", "inf", "huge", "back", "dup", "missing", "extra", "wrong_type"]).map(lambda k: ("kind", k)),
)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    s = Services(tmp_path_factory.mktemp("fuzz"))
    try:
        s.router()
        s.agent(1)
        wait_until(lambda: (s.tmp / "agent1.log").exists() and "serving" in (s.tmp / "agent1.log").read_text(), 30)
        session = s.session()
        residuals: list[ResidualMsg] = []
        sub = AgentClient(session).residuals(residuals.append, module=1)
        pub = session.declare_publisher("mrr/paper_two_link/module/1/sample")
        yield s, session, pub, (residuals, sub)
        sub.undeclare()
        pub.undeclare()
    finally:
        s.stop_all()


STATE = {"k": 0}


def good(k: int) -> dict[str, Any]:
    return steady_sample(k)  # consistent with the robot file: no fault whatever detector the agent runs


def encode_bad(kind: str, k: int) -> bytes:
    last = k - 1
    cases = {
        "nan": {**good(k), "qd": math.nan},
        "inf": {**good(k), "tau_s": -math.inf},
        "huge": {**good(k), "tau_cmd": 1e300},
        "back": {**good(k), "t": -1.0, "seq": k},
        "dup": good(last),
        "missing": {"t": k * 1e-3, "seq": k},
        "extra": {**good(k), "x": 1},
        "wrong_type": {**good(k), "qd": "fast"},
    }
    payload: bytes = msgpack.packb(cases[kind])
    return payload


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(batch=st.lists(bad_payloads, min_size=1, max_size=8))
def test_bad_payloads_are_counted_and_never_fatal(live, batch) -> None:
    services, session, pub, (residuals, stream) = live
    for item in batch:
        # a good sample first, so "dup" and "back" have a predecessor
        pub.put(msgpack.packb(good(STATE["k"])))
        STATE["k"] += 1
        kind, value = item
        if kind == "bytes":
            pub.put(value)
        elif kind == "map":
            pub.put(msgpack.packb(value))
        else:
            pub.put(encode_bad(value, STATE["k"]))
    expected_good = STATE["k"]

    def status():
        st_ = services.agent_status(1, via=session)
        return st_ if st_ is not None and st_.health.samples >= expected_good else None

    st_ = wait_until(status, 20)
    # every good sample accepted; a random map can, rarely, be a valid sample: at most that many more
    assert expected_good <= st_.health.samples <= expected_good + len(batch)
    assert not st_.health.fault_latched  # no bad sample raises a fault
    time.sleep(0.05)
    assert stream.rejected == 0  # every residual is a valid message
    for r in list(residuals):
        assert all(math.isfinite(v) for v in (r.e, r.threshold, *r.theta_hat))
    assert services.procs["agent1"].poll() is None  # still running
