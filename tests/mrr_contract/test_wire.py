"""The wire contract: keys, sample decoding (every way a payload can be wrong), codec round trips."""

from __future__ import annotations

import contextlib
import math

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mrr_contract.wire import (
    RESIDUAL_BATCH_MAX,
    HealthMsg,
    Keys,
    ResidualBatchMsg,
    SampleMsg,
    WireError,
    decode,
    decode_sample,
    encode,
    encode_residual,
    encode_residual_batch,
    residuals_of,
)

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
    s = SampleMsg.model_validate(GOOD)
    assert decode_sample(encode(s)) == s


from mrr_contract.wire import ResidualMsg, decode_sample_fields  # noqa: E402

field_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.booleans(),
    st.text(max_size=3),
    st.none(),
)


@given(st.dictionaries(st.sampled_from(["t", "seq", "q", "qd", "tau_cmd", "tau_s", "x"]), field_values, max_size=7))
def test_fast_decoder_agrees_with_the_model(d: dict[str, object]) -> None:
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


# ---------------------------------------------------------------- every message of the protocol
from mrr_contract.config import DetectorSettings, load_robot_config  # noqa: E402
from mrr_contract.scenario import FaultConfig  # noqa: E402
from mrr_contract.wire import (  # noqa: E402
    DIAGNOSED_KINDS,
    KEY_TEMPLATES,
    ROUTES,
    AgentStatus,
    DiagnosisMsg,
    EventList,
    EventMsg,
    EventsRequest,
    InjectReply,
    InjectRequest,
    ModuleView,
    PlugReply,
    PlugRequest,
    SimState,
    StateRequest,
    SupervisorHealth,
    TopologyMsg,
    UnplugReply,
    UnplugRequest,
    decode_request,
)

HEALTH = HealthMsg(module=1, level=0, state="monitoring", message="monitoring", stamp=1.0, samples=3)
DIAGNOSIS = DiagnosisMsg(
    kind="free_swing", onset=29.002, zeta=-0.21, zeta_ci=0.004, parameter=0.01, explained=0.98, ended=True, end=31.5
)
FAULT = FaultConfig(module=1, kind="ramp", onset=29.0)
EXAMPLES = [
    SampleMsg.model_validate(GOOD),
    ResidualMsg(
        module=1, t=0.5, seq=7, e=1e-3, threshold=2e-3, fault=False, tau_f=0.01, tau_f_hat=0.011, theta_hat=[0.1] * 4
    ),
    ResidualBatchMsg(
        module=1,
        t=[0.5, 0.501],
        seq=[7, 9],
        e=[1e-3, 3e-3],
        threshold=[2e-3, 2e-3],
        fault=[False, True],
        tau_f=[0.01, 0.012],
        tau_f_hat=[0.011, 0.009],
        theta_hat=[[0.1] * 4, [0.2] * 4],
    ),
    HEALTH,
    HealthMsg(
        module=1,
        level=2,
        state="fault",
        message="free-swinging since 29.002 s",
        stamp=1.0,
        fault_latched=True,
        detection_time=29.014,
        last_flag_t=29.4,
        diagnosis=DIAGNOSIS,
    ),
    AgentStatus(
        module=1,
        robot="paper_two_link",
        module_config=load_robot_config().modules[0],
        detector_settings=DetectorSettings(t_c=3.5, rho_c=0.0075, theta_hat0_scale=[1.3, 0.7, 1.3, 0.7]),
        health=HEALTH,
        theta_hat=[0.1, 0.01, 0.01, 70.0],
        t_elapsed=4.0,
    ),
    SupervisorHealth(
        robot="r",
        level=2,
        message="module 2: expected module missing",
        stamp=1.0,
        modules=[
            ModuleView(module=2, level=2, state="missing", message="x", present=False, expected=True),
            ModuleView(
                module=3,
                level=1,
                state="fault",
                message="consequential of module 1",
                present=True,
                expected=True,
                fault_latched=True,
                detection_time=29.02,
                diagnosis=DIAGNOSIS,
                consequential_of=1,
            ),
        ],
        rejected={"health": 1},
    ),
    EventsRequest(since=4),
    EventList(events=[EventMsg(seq=1, stamp=1.0, kind="fault", module=1, detail="d", detection_time=29.1)]),
    EventMsg(seq=2, stamp=2.0, kind="joined", module=3),
    EventMsg(seq=3, stamp=3.0, kind="fault", module=2, detection_time=29.02, consequential_of=1),
    EventMsg(seq=4, stamp=3.5, kind="diagnosis", module=1, detection_time=29.014, diagnosis=DIAGNOSIS),
    TopologyMsg(modules=[1, 2], unplugged=[3]),
    InjectRequest(module=1, kind="saturation", in_=0.5, for_=1.0, level=0.15),
    InjectRequest(module=2, kind="bias", at=4.0, size=-0.2),
    InjectRequest(module=2, kind="gain_loss", gain=0.0),
    InjectReply(fault=FAULT),
    InjectReply(ok=False, error="module 4 is not plugged"),
    PlugRequest(),
    PlugReply(module=3, modules=[1, 2, 3]),
    UnplugRequest(module=3),
    UnplugReply(modules=[1, 2]),
    StateRequest(),
    SimState(t=3.0, modules=[1, 2], faults=[FAULT]),
]


def test_every_routed_message_has_an_example_here() -> None:
    routed = {m for r in ROUTES for m in (r.message, r.reply) if m is not None}
    assert routed <= {type(x) for x in EXAMPLES}


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_every_message_round_trips_through_msgpack(msg) -> None:
    assert decode(type(msg), encode(msg)) == msg


def test_inject_request_uses_the_wire_names_in_and_for() -> None:
    raw = msgpack.unpackb(encode(InjectRequest(module=1, kind="ramp", in_=0.5, for_=2.0)))
    assert raw["in"] == 0.5 and raw["for"] == 2.0 and "in_" not in raw
    assert decode(InjectRequest, msgpack.packb({"module": 1, "kind": "ramp", "in": 0.5})).in_ == 0.5


@pytest.mark.parametrize(
    ("body", "where"),
    [
        ({"module": 1, "kind": "ramp", "at": 3.0, "in": 0.5}, "not both"),
        ({"module": 1, "kind": "melt"}, "kind"),
        ({"module": 0, "kind": "ramp"}, "module"),
        ({"module": 1, "kind": "ramp", "for": 0.0}, "for"),
        ({"module": 1, "kind": "ramp", "rate": math.inf}, "rate"),
        ({"module": 1, "kind": "bias", "size": math.nan}, "size"),
        ({"module": 1, "kind": "gain_loss", "gain": 1.0}, "gain"),
        ({"module": 1, "kind": "gain_loss", "gain": -0.1}, "gain"),
    ],
)
def test_a_bad_inject_request_is_malformed_naming_the_field(body: dict[str, object], where: str) -> None:
    with pytest.raises(WireError, match=where) as info:
        decode(InjectRequest, msgpack.packb(body))
    assert info.value.kind == "malformed"


@pytest.mark.parametrize("payload", [None, b""])
def test_a_query_without_a_payload_asks_with_an_empty_map(payload: bytes | None) -> None:
    assert decode_request(EventsRequest, payload) == EventsRequest(since=0)
    assert decode_request(PlugRequest, payload) == PlugRequest()
    with pytest.raises(WireError, match="module"):
        decode_request(UnplugRequest, payload)


def test_keys_build_every_template() -> None:
    k = Keys("r", prefix="p")
    for name, template in KEY_TEMPLATES.items():
        key = k.key(name, 4) if "<id>" in template else k.key(name)
        assert key == "p/r/" + template.replace("<id>", "4")
    assert k.sim("inject") == "p/r/sim/inject" and k.sim("topology") == "p/r/sim/topology"
    with pytest.raises(ValueError, match="needs a module id"):
        k.key("health")


def test_the_diagnosed_kinds_are_the_cores() -> None:
    from module_agent.core import DIAGNOSED_KINDS as CORE_KINDS

    assert CORE_KINDS == DIAGNOSED_KINDS


@pytest.mark.parametrize(
    ("field", "value"),
    [("kind", "melted"), ("onset", math.nan), ("zeta_ci", -1.0), ("zeta_ci", math.inf), ("explained", 1.5)],
)
def test_a_bad_diagnosis_is_malformed_naming_the_field(field: str, value: object) -> None:
    body = {**DIAGNOSIS.model_dump(), field: value}
    with pytest.raises(WireError, match=rf"^malformed: {field}"):
        decode(DiagnosisMsg, msgpack.packb(body))


# a batch of two residuals as the agent encodes it (encode_residual_batch's rows: t, seq, e, threshold, fault, tau_f,
# tau_f_hat, theta_hat)
ROWS = [
    (0.5, 7, 1e-3, 2e-3, False, 0.01, 0.011, (0.1, 0.1, 0.1, 0.1)),
    (0.501, 9, 3e-3, 2e-3, True, 0.012, 0.009, (0.2, 0.2, 0.2, 0.2)),
]


def test_a_batch_of_residuals_is_its_residuals_in_order() -> None:
    batch = decode(ResidualBatchMsg, encode_residual_batch(1, ROWS))
    assert batch == EXAMPLES[2]
    singles = [decode(ResidualMsg, encode_residual(1, *row)) for row in ROWS]
    assert batch.residuals() == singles == residuals_of(batch)
    assert residuals_of(singles[0]) == [singles[0]]


EMPTY = ("t", "seq", "e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat")


@pytest.mark.parametrize(
    ("change", "says"),
    [
        ({"e": [1e-3]}, "e: 1 entries for the 2 of t"),
        ({"theta_hat": [[0.1] * 4]}, "theta_hat: 1 entries"),
        ({"seq": [9, 7]}, "seq: not increasing"),
        ({"seq": [7, 7]}, "seq: not increasing"),
        ({"seq": [-1, 7]}, "seq"),
        ({"e": [1e-3, math.nan]}, "e"),
        ({"fault": [0, 1]}, "fault"),
        ({name: [] for name in EMPTY}, "0 residuals"),
        ({"n": 1}, "n"),
    ],
)
def test_a_bad_batch_is_malformed_saying_what(change: dict[str, object], says: str) -> None:
    body = {**msgpack.unpackb(encode_residual_batch(1, ROWS)), **change}
    with pytest.raises(WireError, match=r"^malformed: ") as err:
        decode(ResidualBatchMsg, msgpack.packb(body))
    assert says in str(err.value)


def test_a_batch_holds_at_most_its_limit() -> None:
    rows = [(i * 1e-3, i, 0.0, 1.0, False, 0.0, 0.0, (0.0,) * 4) for i in range(RESIDUAL_BATCH_MAX + 1)]
    decode(ResidualBatchMsg, encode_residual_batch(1, rows[:-1]))
    with pytest.raises(WireError, match="a batch holds 1 to 1000"):
        decode(ResidualBatchMsg, encode_residual_batch(1, rows))
