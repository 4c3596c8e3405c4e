"""The supervisor's rules, one by one, with messages and the clock handed in: no Zenoh, no real time.

``now`` is the supervisor's monotonic clock [s] (timeouts), ``stamp`` its wall clock [s] (what events carry);
the tests pass both, so every timeout is exact.
"""

from __future__ import annotations

from pathlib import Path

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrr_contract.wire import (
    DetectorState,
    DiagnosisMsg,
    EventList,
    EventsRequest,
    HealthMsg,
    Keys,
    Level,
    ModuleView,
    TopologyMsg,
    encode,
)
from supervisor.core import Supervisor, aggregate
from supervisor.history import EventHistory
from tests.supervisor.disk import FullDisk

KEYS = Keys("r")
STALE = 1.0  # the supervisor's stale timeout in these tests [s]


def make(expected: tuple[int, ...] = (1, 2), history: EventHistory | None = None, started: float = 0.0) -> Supervisor:
    return Supervisor(KEYS, history or EventHistory(None), expected, STALE, watching_since=started)


def health(
    module: int,
    level: int = 0,
    state: DetectorState = "monitoring",
    latched: bool = False,
    t_det: float | None = None,
    samples: int = 10,
    last_t: float | None = None,
) -> bytes:
    msg = HealthMsg(
        module=module,
        level=level,
        state=state,
        message="fault flagged" if latched else state,
        stamp=0.0,
        fault_latched=latched,
        detection_time=t_det,
        samples=samples,
        last_t=last_t,
    )
    return encode(msg)


def join(sup: Supervisor, module: int, now: float = 0.0) -> list[tuple[str, int]]:
    return kinds(sup.on_token(KEYS.agent(module), True, now, now))


def report(sup: Supervisor, module: int, now: float, **kw) -> list[tuple[str, int]]:
    return kinds(sup.on_health(KEYS.health(module), health(module, **kw), now, now))


def kinds(events) -> list[tuple[str, int]]:
    return [(e.kind, e.module) for e in events]


def topology(modules: list[int], unplugged: list[int]) -> bytes:
    return encode(TopologyMsg(modules=modules, unplugged=unplugged))


# ---------------------------------------------------------------- presence
def test_presence_is_the_tokens_join_once_leave_once() -> None:
    sup = make()
    assert join(sup, 1) == [("joined", 1)]
    assert join(sup, 1) == []  # the same token again (liveliness history and a live PUT)
    left = sup.on_token(KEYS.agent(1), False, 1.0, 1.0)
    assert kinds(left) == [("left", 1)] and left[0].detail == "expected module lost"
    assert sup.on_token(KEYS.agent(1), False, 1.1, 1.1) == []
    join(sup, 5)
    assert sup.on_token(KEYS.agent(5), False, 2.0, 2.0)[0].detail == "agent gone"  # not expected
    assert sup.on_token("mrr/other/agent/1", True, 3.0, 3.0) == []  # another robot's agent


def test_health_never_resurrects_a_module_without_its_token() -> None:
    sup = make(expected=(1,))
    assert report(sup, 1, 0.0, level=2, state="fault", latched=True, t_det=5.0) == []  # before the token
    assert not sup.view(1, 0.0).present
    join(sup, 1, 0.1)
    report(sup, 1, 0.2, level=2, state="fault", latched=True, t_det=5.0)
    sup.on_token(KEYS.agent(1), False, 0.3, 0.3)
    # a heartbeat handled after the token's DELETE (the callbacks run on other threads)
    assert report(sup, 1, 0.35) == []
    v = sup.view(1, 0.4)
    assert not v.present and v.level == Level.ERROR and v.state == "missing"


def test_a_restarted_agent_starts_afresh_without_a_false_reset() -> None:
    sup = make(expected=(1,))
    join(sup, 1)
    report(sup, 1, 0.1, level=2, state="fault", latched=True, t_det=5.0)
    sup.on_token(KEYS.agent(1), False, 0.2, 0.2)
    join(sup, 1, 1.0)
    assert report(sup, 1, 1.1) == []  # no latched fault in its first report: not a "reset"


# ---------------------------------------------------------------- aggregation
# (each module's level as its agent reports it, None: unplugged on purpose), the robot's level, the modules its
# message names in order. STALE wins only when every module that counts is STALE, as diagnostic_aggregator has it.
AGGREGATION = [
    ("all OK", (0, 0, 0), Level.OK, ()),
    ("a warning", (1, 0, 0), Level.WARN, (1,)),
    ("errors before warnings", (1, 2, 0), Level.ERROR, (2, 1)),
    ("STALE with ERROR", (3, 2, 0), Level.ERROR, (2, 1)),
    ("STALE with WARN", (1, 0, 3), Level.ERROR, (3, 1)),
    ("STALE with OK", (0, 3, 0), Level.ERROR, (2,)),
    ("ERROR, STALE and WARN", (1, 3, 2), Level.ERROR, (3, 2, 1)),
    ("all STALE", (3, 3, 3), Level.STALE, (1, 2, 3)),
    ("all STALE but one unplugged", (3, 3, None), Level.STALE, (1, 2)),
    ("only the unplugged one not STALE", (3, None, 3), Level.STALE, (1, 3)),
    ("an unplugged one in ERROR", (0, 0, None), Level.OK, ()),
]


@pytest.mark.parametrize(("levels", "want", "named"), [c[1:] for c in AGGREGATION], ids=[c[0] for c in AGGREGATION])
def test_the_robots_level_and_message(levels: tuple[int | None, ...], want: Level, named: tuple[int, ...]) -> None:
    sup = make(expected=(1, 2, 3))
    unplugged = [m for m, lv in enumerate(levels, 1) if lv is None]
    for m, level in enumerate(levels, 1):
        join(sup, m)
        report(sup, m, 0.1, level=2 if level is None else level)
    sup.on_topology(topology([m for m in (1, 2, 3) if m not in unplugged], unplugged), 0.1)
    snap = sup.health(0.2, 100.0)
    assert snap.level == want and snap.stamp == 100.0
    assert snap.message == ("all OK" if not named else "; ".join(f"module {m}: monitoring" for m in named))


def test_a_silent_module_never_hides_a_latched_fault() -> None:
    """The review's case: module 2's agent silent past the timeout, module 1's fault latched."""
    sup = make()
    join(sup, 1)
    join(sup, 2)
    report(sup, 2, 0.0)
    report(sup, 1, 0.5, level=2, state="fault", latched=True, t_det=0.4)
    assert kinds(sup.tick(1.2, 1.2)) == [("stale", 2)]
    report(sup, 1, 1.2, level=2, state="fault", latched=True, t_det=0.4)
    snap = sup.health(1.5, 1.5)
    assert (snap.level, sup.view(2, 1.5).level) == (Level.ERROR, Level.STALE)
    assert snap.message == "module 1: fault flagged; module 2: no health for 1.5 s"
    # both silent: the robot is STALE, and still names the latched fault's module first
    assert kinds(sup.tick(3.0, 3.0)) == [("stale", 1)]
    snap = sup.health(3.0, 3.0)
    assert snap.level == Level.STALE
    assert snap.message == "module 1: no health for 1.8 s; module 2: no health for 3.0 s"
    assert [v.fault_latched for v in snap.modules] == [True, False]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([0, 1, 2, 3, None]), min_size=1, max_size=6))
def test_aggregation_invariants(levels: list[int | None]) -> None:
    """Whatever the mix: an ERROR module makes the robot ERROR and is named; STALE only when all counted are."""
    views = [
        ModuleView(
            module=m,
            level=2 if lv is None else lv,
            state="removed" if lv is None else "monitoring",
            message=f"m{m}",
            present=True,
            expected=True,
        )
        for m, lv in enumerate(levels, 1)
    ]
    level, text = aggregate(views)
    counted = [lv for lv in levels if lv is not None]
    if Level.ERROR in counted:
        assert level == Level.ERROR
    assert (level == Level.STALE) == (bool(counted) and all(lv == Level.STALE for lv in counted))
    if Level.STALE not in counted:
        assert level == max(counted, default=Level.OK)  # without STALE, worst child wins
    elif not all(lv == Level.STALE for lv in counted):
        assert level == Level.ERROR
    named = [int(p.split(":")[0].removeprefix("module ")) for p in text.split("; ")] if text != "all OK" else []
    assert sorted(named) == [m for m, lv in enumerate(levels, 1) if lv not in (None, 0)]
    rank = {2: 0, 3: 1, 1: 2}  # ERROR, then STALE, then WARN
    order = [rank[lv] for m in named if (lv := levels[m - 1]) is not None]
    assert order == sorted(order)


def test_an_expected_module_without_an_agent_is_an_error_and_a_removed_one_is_not() -> None:
    sup = make(expected=(1, 2, 3))
    for m in (1, 2, 3):
        join(sup, m)
        report(sup, m, 0.0)
    sup.on_token(KEYS.agent(2), False, 0.5, 0.5)
    snap = sup.health(0.6, 0.0)
    assert snap.level == Level.ERROR and snap.message == "module 2: expected module missing"
    assert kinds(sup.on_topology(topology([1, 2], [3]), 0.7)) == [("removed", 3)]
    sup.on_token(KEYS.agent(3), False, 0.8, 0.8)
    v3 = sup.view(3, 0.9)
    assert (v3.level, v3.state, v3.message) == (Level.OK, "removed", "unplugged on purpose")


def test_a_removed_module_stays_ok_whatever_its_agent_still_says() -> None:
    sup = make(expected=(1,))
    join(sup, 3)
    report(sup, 3, 0.0, level=2, state="fault", latched=True, t_det=1.0)
    sup.on_topology(topology([1, 2], [3]), 0.1)
    assert sup.view(3, 0.2).level == Level.OK


# ---------------------------------------------------------------- topology
def test_topology_records_removed_once_and_a_replug_clears_it() -> None:
    sup = make(expected=())
    join(sup, 3)
    assert kinds(sup.on_topology(topology([1, 2], [3]), 1.0)) == [("removed", 3)]
    assert sup.on_topology(topology([1, 2], [3]), 2.0) == []  # republished every second: once
    assert sup.on_topology(topology([1, 2, 3], []), 3.0) == []  # plugged back
    assert sup.view(3, 3.0).state != "removed"
    assert kinds(sup.on_topology(topology([1, 2], [3]), 4.0)) == [("removed", 3)]  # and off again: recorded


def test_an_agent_that_joins_after_its_modules_unplug_leaves_it_unplugged() -> None:
    # a loaded machine started module 3's agent after the bus had unplugged the module again
    sup = make(expected=())
    assert kinds(sup.on_topology(topology([1, 2], [3]), 1.0)) == [("removed", 3)]
    join(sup, 3)
    assert sup.view(3, 1.5).state == "removed"
    sup.on_token(KEYS.agent(3), False, 2.0, 2.0)
    assert (sup.view(3, 2.5).state, sup.view(3, 2.5).level) == ("removed", Level.OK)
    sup.on_topology(topology([1, 2, 3], []), 3.0)  # plugged back: the topology alone undoes it
    join(sup, 3)
    assert sup.view(3, 3.5).state != "removed"


# ---------------------------------------------------------------- timeouts
def test_a_silent_agent_goes_stale_after_the_timeout_and_recovers() -> None:
    sup = make()
    for m in (1, 2):
        join(sup, m)
        report(sup, m, 0.0)
    report(sup, 1, 0.9)
    assert kinds(sup.tick(STALE, STALE)) == []  # exactly the timeout: not yet
    assert kinds(sup.tick(STALE + 0.01, 0.0)) == [("stale", 2)]
    assert kinds(sup.tick(STALE + 0.5, 0.0)) == []  # once
    assert sup.health(1.5, 0.0).level == Level.ERROR  # one STALE among others: ERROR, as diagnostic_aggregator has it
    assert report(sup, 2, 1.6) == [("recovered", 2)]
    assert sup.health(1.6, 0.0).level == Level.OK


def test_an_agent_that_reports_stale_samples_records_stale_then_recovered() -> None:
    sup = make(expected=(1,))
    join(sup, 1)
    report(sup, 1, 0.0)
    assert report(sup, 1, 0.1, level=3) == [("stale", 1)]
    assert report(sup, 1, 0.2, level=3) == []
    assert report(sup, 1, 0.3) == [("recovered", 1)]
    # an agent that never had a sample is STALE from the start: nothing to record
    join(sup, 2)
    assert report(sup, 2, 0.4, level=3, samples=0) == []


def test_an_events_sample_time_is_its_modules_last_sample_else_the_latest_known() -> None:
    sup = make(expected=(1, 2))
    joined = sup.on_token(KEYS.agent(1), True, 0.0, 0.0)
    assert joined[0].t is None  # no health yet: no sample time known
    sup.on_health(KEYS.health(1), health(1, last_t=12.5), 0.1, 0.1)
    # module 2 has reported nothing: its join takes the robot's newest sample time
    assert sup.on_token(KEYS.agent(2), True, 0.2, 0.2)[0].t == 12.5
    fault = sup.on_health(KEYS.health(2), health(2, 2, "fault", True, 13.0, last_t=13.01), 0.3, 0.3)
    assert [(e.kind, e.t, e.detection_time) for e in fault] == [("fault", 13.01, 13.0)]
    # a left agent's health is forgotten: the latest reported stands, even when it went back (a simulator
    # started again from 0)
    assert sup.on_token(KEYS.agent(1), False, 0.4, 0.4)[0].t == 13.01
    sup.on_health(KEYS.health(2), health(2, last_t=0.2), 0.5, 0.5)
    assert sup.on_token(KEYS.agent(1), True, 0.6, 0.6)[0].t == 0.2


def test_last_seen_is_an_age_at_the_replys_time() -> None:
    sup = make(expected=(1, 2))
    join(sup, 1)
    report(sup, 1, 10.0)
    views = {v.module: v for v in sup.health(10.25, 0.0).modules}
    assert views[1].last_seen_age == pytest.approx(0.25)
    assert views[2].last_seen_age is None  # never reported


def test_the_missing_check_runs_once_two_timeouts_after_the_start() -> None:
    sup = make(expected=(1, 2, 3), started=10.0)
    join(sup, 1, 10.0)
    report(sup, 1, 11.5)
    assert sup.tick(10.0 + 2 * STALE - 0.01, 0.0) == []  # the liveliness history may still be coming in
    events = sup.tick(10.0 + 2 * STALE, 0.0)
    assert kinds(events) == [("missing", 2), ("missing", 3)]
    assert events[0].detail == "expected module has no agent"
    report(sup, 1, 99.9)
    assert sup.tick(100.0, 0.0) == []  # once only


def test_no_missing_check_before_the_tokens_are_watched() -> None:
    # a supervisor whose session is still opening (its router not up yet) has seen no token: no module is missing
    sup = Supervisor(KEYS, EventHistory(None), expected=(1,), stale_timeout=STALE)
    assert sup.tick(1000.0, 0.0) == []
    sup.watching(1000.0)
    assert kinds(sup.tick(1000.0 + 2 * STALE, 0.0)) == [("missing", 1)]


# ---------------------------------------------------------------- faults
def test_a_fault_is_recorded_once_per_detection_time_and_its_reset() -> None:
    sup = make(expected=(1,))
    join(sup, 1)
    events = sup.on_health(KEYS.health(1), health(1, level=2, state="fault", latched=True, t_det=29.03), 0.1, 0.1)
    assert [(e.kind, e.module, e.detection_time) for e in events] == [("fault", 1, 29.03)]
    assert report(sup, 1, 0.2, level=2, state="fault", latched=True, t_det=29.03) == []  # every heartbeat: once
    assert report(sup, 1, 0.3) == [("reset", 1)]
    assert report(sup, 1, 0.4, level=2, state="fault", latched=True, t_det=31.5) == [("fault", 1)]  # a new one


def test_after_a_restart_a_known_fault_is_not_recorded_again_and_one_missed_is(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    first = make(expected=(1, 2), history=EventHistory(path))
    join(first, 1)
    report(first, 1, 0.1, level=2, state="fault", latched=True, t_det=29.03)
    first.history.close()
    # a new supervisor on the same history: agent 1 reports its latched fault again; agent 2's fault was
    # flagged while no supervisor ran, and reaches the history with its original detection time
    again = make(expected=(1, 2), history=EventHistory(path), started=50.0)
    join(again, 1, 50.0)
    join(again, 2, 50.0)
    assert report(again, 1, 50.1, level=2, state="fault", latched=True, t_det=29.03) == []
    events = again.on_health(KEYS.health(2), health(2, level=2, state="fault", latched=True, t_det=40.5), 50.2, 50.2)
    assert [(e.kind, e.module, e.detection_time) for e in events] == [("fault", 2, 40.5)]
    assert [e.seq for e in again.history.events] == [1, 2, 3, 4, 5]  # joined 1, fault 1, joined 1, joined 2, fault 2
    again.history.close()


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "payload",
    [
        b"\xc1",  # not msgpack
        msgpack.packb([1, 2]),  # not a map
        msgpack.packb({"module": 1}),  # fields missing
        health(2),  # module 2's health on module 1's key
        # a latched fault with a NaN detection time would be a new fault at every heartbeat (NaN != NaN)
        msgpack.packb({**msgpack.unpackb(health(1, 2, "fault", True, 1.0)), "detection_time": float("nan")}),
    ],
    ids=["not_msgpack", "not_a_map", "missing_fields", "other_module", "nan_detection_time"],
)
def test_a_bad_health_is_counted_reported_and_changes_nothing(payload: bytes) -> None:
    sup = make(expected=(1,))
    join(sup, 1)
    before = sup.view(1, 0.0)
    assert sup.on_health(KEYS.health(1), payload, 0.1, 0.1) == []
    assert sup.view(1, 0.0) == before
    assert sup.health(0.2, 0.0).rejected == {"health": 1}


def test_a_bad_topology_is_counted_and_changes_nothing() -> None:
    sup = make()
    assert sup.on_topology(msgpack.packb({"modules": [1], "unplugged": ["three"]}), 0.0) == []
    assert sup.on_topology(b"\xc1", 0.0) == []
    assert sup.health(0.0, 0.0).rejected == {"topology": 2}


def test_events_since_a_seq_and_a_bad_query_gets_them_all() -> None:
    sup = make(expected=(1, 2))
    join(sup, 1)
    join(sup, 2)
    assert [e.seq for e in sup.events(None).events] == [1, 2]
    assert [e.seq for e in sup.events(encode(EventsRequest(since=1))).events] == [2]
    assert isinstance(sup.events(b"\xc1"), EventList) and len(sup.events(b"\xc1").events) == 2
    assert sup.health(0.0, 0.0).rejected == {"events_query": 2}


def test_events_not_written_to_disk_show_in_the_health_message(tmp_path: Path) -> None:
    history = EventHistory(tmp_path / "events.jsonl")
    history._file = FullDisk()  # type: ignore[assignment]
    sup = make(expected=(1,), history=history)
    join(sup, 1)
    report(sup, 1, 0.0)
    assert sup.health(0.1, 0.0).message == "all OK; 1 event(s) not written to disk"


# ---------------------------------------------------------------- primary or consequential, and the diagnosis
def alarm(module: int, t_det: float, longest: float = 0.0, diagnosis: DiagnosisMsg | None = None) -> bytes:
    text = f"fault flagged at t={t_det:.3f} s; diagnosis pending"
    return encode(
        HealthMsg(
            module=module,
            level=2,
            state="fault",
            message=text,
            stamp=0.0,
            fault_latched=True,
            detection_time=t_det,
            samples=10,
            last_flag_t=t_det + longest,
            longest_flag=longest,
            diagnosis=diagnosis,
        )
    )


def free_swing(onset: float, ended: bool = False) -> DiagnosisMsg:
    return DiagnosisMsg(
        kind="free_swing",
        onset=onset,
        zeta=-0.21,
        zeta_ci=0.004,
        parameter=0.0,
        explained=0.99,
        ended=ended,
        end=onset + 2.0 if ended else None,
    )


def two_modules(history: EventHistory | None = None) -> Supervisor:
    sup = make(history=history)
    join(sup, 1)
    join(sup, 2)
    sup.on_topology(topology([1, 2], []), 0.0)
    return sup


def test_a_neighbours_jolt_is_consequential_warn_and_its_events_say_of_whom() -> None:
    sup = two_modules()
    ev = sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    assert [(e.kind, e.module, e.consequential_of) for e in ev] == [("fault", 2, None)]
    ev = sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)
    assert [(e.kind, e.module, e.consequential_of) for e in ev] == [("fault", 1, 2)]
    assert ev[0].detail.startswith("consequential of module 2; fault flagged at t=30.015 s")
    v1, v2 = sup.view(1, 1.0), sup.view(2, 1.0)
    assert (v2.level, v2.consequential_of) == (Level.ERROR, None)
    assert (v1.level, v1.consequential_of) == (Level.WARN, 2) and v1.message.startswith("consequential of module 2")
    snap = sup.health(1.0, 1.0)
    assert snap.level == Level.ERROR and snap.message.startswith("module 2: fault flagged")
    # the diagnosis comes: recorded once, with the onsets agreeing with the attribution
    ev = sup.on_health(KEYS.health(2), alarm(2, 30.010, 0.29, free_swing(30.000)), 1.3, 1.3)
    assert [(e.kind, e.module) for e in ev] == [("diagnosis", 2)] and ev[0].diagnosis == free_swing(30.000)
    assert ev[0].detail.startswith("free-swinging since 30.000 s, zeta about -0.21 Nm")
    assert sup.on_health(KEYS.health(2), alarm(2, 30.010, 0.49, free_swing(30.000)), 1.5, 1.5) == []
    assert sup.view(2, 1.5).diagnosis == free_swing(30.000)
    # its end is a second diagnosis event; module 1's role stays
    ev = sup.on_health(KEYS.health(2), alarm(2, 30.010, 1.89, free_swing(30.000, ended=True)), 3.0, 3.0)
    assert [(e.kind, e.module) for e in ev] == [("diagnosis", 2)] and "ended at about 32.000 s" in ev[0].detail
    assert sup.view(1, 3.0).consequential_of == 2


def test_a_consequential_alarm_whose_own_flag_persists_becomes_primary() -> None:
    sup = two_modules()
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)
    assert sup.on_health(KEYS.health(1), alarm(1, 30.015, longest=0.9), 1.9, 1.9) == []  # not yet 1 s
    ev = sup.on_health(KEYS.health(1), alarm(1, 30.015, longest=1.09), 2.1, 2.1)
    assert [(e.kind, e.module, e.consequential_of) for e in ev] == [("primary", 1, None)]
    assert ev[0].detail == "its own flag persisted: an episode of 1.09 s"
    assert sup.view(1, 2.1).level == Level.ERROR


def test_an_alarm_seen_first_becomes_consequential_when_the_earlier_one_arrives() -> None:
    sup = two_modules()
    # module 1's health comes in before module 2's, though module 2 flagged first
    assert kinds(sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)) == [("fault", 1)]
    ev = sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    assert [(e.kind, e.module, e.consequential_of) for e in ev] == [("fault", 2, None), ("consequential", 1, 2)]


def test_resetting_the_primary_leaves_its_consequence_consequential() -> None:
    sup = two_modules()
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)
    assert kinds(sup.on_health(KEYS.health(2), health(2), 2.0, 2.0)) == [("reset", 2)]
    assert sup.view(1, 2.0).consequential_of == 2


def test_a_reset_primary_that_flags_again_still_holds_its_consequence_and_is_primary() -> None:
    # the operator resets module 2 (the primary) while its fault goes on: it flags again at once, later than
    # module 1's jolt; module 1 stays consequential of module 2's first fault, module 2's new latch is primary
    sup = two_modules()
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)
    assert kinds(sup.on_health(KEYS.health(2), cleared(2, 33.0), 2.0, 2.0)) == [("reset", 2)]
    ev = sup.on_health(KEYS.health(2), alarm(2, 33.5), 2.5, 2.5)
    assert [(e.kind, e.module, e.consequential_of) for e in ev] == [("fault", 2, None)]
    assert sup.view(1, 2.5).consequential_of == 2 and sup.view(2, 2.5).consequential_of is None
    # the same when the reset and the new latch fall between two health reports (the clearing never seen)
    sup = two_modules()
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)
    ev = sup.on_health(KEYS.health(2), alarm(2, 33.5), 2.5, 2.5)
    assert [(e.kind, e.module, e.consequential_of) for e in ev] == [("fault", 2, None)]
    assert sup.view(1, 2.5).consequential_of == 2


def test_after_a_restart_a_reset_primary_that_flagged_again_still_holds_its_consequence(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    sup = two_modules(EventHistory(path))
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)
    sup.on_health(KEYS.health(2), cleared(2, 33.0), 2.0, 2.0)
    sup.on_health(KEYS.health(2), alarm(2, 33.5), 2.5, 2.5)
    sup.history.close()
    again = two_modules(EventHistory(path))  # its alarms rebuilt from the history, the earlier ones as past
    assert again.on_health(KEYS.health(1), alarm(1, 30.015), 5.0, 5.0) == []
    assert again.on_health(KEYS.health(2), alarm(2, 33.5), 5.0, 5.0) == []
    assert again.view(1, 5.0).consequential_of == 2 and again.view(2, 5.0).consequential_of is None


def test_after_a_restart_roles_and_diagnoses_are_not_recorded_again(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    sup = two_modules(EventHistory(path))
    sup.on_health(KEYS.health(2), alarm(2, 30.010, 0.29, free_swing(30.000)), 1.0, 1.0)
    sup.on_health(KEYS.health(1), alarm(1, 30.015), 1.0, 1.0)
    sup.history.close()
    again = two_modules(EventHistory(path))  # a restarted supervisor: the agents report the same faults
    # module 1's fault, on record while its diagnosis was pending, now comes with one: no second fault event
    assert kinds(again.on_health(KEYS.health(1), alarm(1, 30.015, 0.0, free_swing(30.004)), 5.0, 5.0)) == [
        ("diagnosis", 1)
    ]
    assert again.on_health(KEYS.health(2), alarm(2, 30.010, 0.29, free_swing(30.000)), 5.0, 5.0) == []
    assert again.view(1, 5.0).consequential_of == 2
    assert [(e.kind, e.module) for e in again.history.events if e.kind not in ("joined",)] == [
        ("fault", 2),
        ("diagnosis", 2),
        ("fault", 1),
        ("diagnosis", 1),
    ]


def cleared(module: int, last_t: float) -> bytes:
    """An agent's health with no fault latched, at sample time ``last_t``."""
    msg = HealthMsg(module=module, level=0, state="monitoring", message="monitoring", stamp=0.0, last_t=last_t)
    return encode(msg)


def test_a_fault_reset_ends_for_the_rule_so_a_later_flag_is_its_own() -> None:
    sup = two_modules()
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    assert kinds(sup.on_health(KEYS.health(2), cleared(2, 35.0), 2.0, 2.0)) == [("reset", 2)]
    ev = sup.on_health(KEYS.health(1), alarm(1, 40.0), 3.0, 3.0)  # 5 s after the reset
    assert [(e.kind, e.consequential_of) for e in ev] == [("fault", None)]


def test_an_agent_back_without_its_latch_ends_its_fault_for_the_rule() -> None:
    sup = two_modules()
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    sup.on_token(KEYS.agent(2), False, 2.0, 2.0)
    join(sup, 2, 3.0)
    assert kinds(sup.on_health(KEYS.health(2), cleared(2, 36.0), 3.1, 3.1)) == []  # no latch: no "reset"
    ev = sup.on_health(KEYS.health(1), alarm(1, 40.0), 4.0, 4.0)
    assert [(e.kind, e.consequential_of) for e in ev] == [("fault", None)]


def test_after_a_restart_a_fault_reset_before_it_holds_no_later_flag(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    sup = two_modules(EventHistory(path))
    sup.on_health(KEYS.health(2), alarm(2, 30.010), 1.0, 1.0)
    sup.on_health(KEYS.health(2), cleared(2, 35.0), 2.0, 2.0)
    assert sup.history.events[-1].kind == "reset" and sup.history.events[-1].detection_time == 30.010
    sup.history.close()
    again = two_modules(EventHistory(path))
    ev = again.on_health(KEYS.health(1), alarm(1, 40.0), 5.0, 5.0)
    assert [(e.kind, e.consequential_of) for e in ev] == [("fault", None)]
