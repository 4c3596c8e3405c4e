"""Soak: the demo's services for a set time, with faults, resets, hot-plugs and supervisor kills over and over.

Run: ``./run soak --minutes 30`` (or ``python benchmarks/soak.py --minutes 30``). Not part of CI.
Writes its section of ``docs/reliability.md``, the memory figure ``docs/soak_memory.png``, and
``memory.csv`` (and ``shape.csv``: each process's threads, anonymous reservations and RssAnon, to read a
memory step against), ``soak.json`` and the services' logs in ``--out`` (default ``out/soak``).

Every service is its own process on loopback, as in ``mrr demo``: an embedded router, the
supervisor (expecting modules 1 and 2), one agent per module and the simulated bus in real
time at 1 kHz. Every ``--cycle`` seconds (wall clock, which the bus follows):

- ``+0 s``: module 3 is plugged at the tip of the chain and its agent started;
- ``+5 s``: a short fault (ramp or free-swing, alternating) is injected on module 1 or 2
  (alternating); in every ``--kill-every``-th cycle the supervisor is SIGKILLed just before and
  restarted 4 s later, so that fault is flagged while no supervisor runs;
- ``+15 s``: every latched module is reset through its agent's ``reset`` query;
- ``+25 s``: module 3 is unplugged and its agent stopped (its counters read first).

Reported: memory (RSS) over time of every process; samples lost (gaps in ``seq`` the agents
counted) against samples received; and events lost, which are the events the soak caused
and expects (``fault`` on the injected module with a detection time after the onset,
``reset``, module 3 ``joined``, ``left`` and ``removed``) that are missing from the
supervisor's history file at the end. Events nobody asked for (a neighbour flagged by the
coupling when a fault ends, a re-flag after a reset, ``joined`` after a restart) are counted
apart as extra, not as lost.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import itertools
import json
import math
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import machine, write_section  # noqa: E402
from mrr_cli.processes import ProcessGroup, free_port, wait_for_port  # noqa: E402
from mrr_contract.client import AgentClient, NoAnswerError, RequestRefusedError, SimClient  # noqa: E402
from mrr_contract.wire import HealthMsg  # noqa: E402
from mrr_contract.zenoh_session import client_config  # noqa: E402

ROBOT = ROOT / "configs/robots/paper_two_link_plus.yaml"
DETECTOR = ROOT / "configs/detectors/paper_two_link_plus.yaml"
# short faults, so the plant stays in the range its friction model covers and recovers
FAULTS: tuple[dict[str, Any], ...] = ({"kind": "ramp", "rate": 1.0, "for_": 0.5}, {"kind": "free_swing", "for_": 0.25})
R = TypeVar("R")
FIRST_CYCLE_AT = 30.0  # [s] of simulated time: after the slowest module's convergence window (t_c 22 s)


def process_shape(pid: int) -> tuple[int, int, int] | None:
    """(threads, anonymous reservations, RssAnon kB) of ``pid``, to read a memory step against: a new thread or a
    new glibc malloc arena (64 MB of address space reserved, its unused part mapped with no access) shows as one
    more reservation, and a step in RssAnon is heap, not mapped files. ``None`` once it is gone."""
    try:
        status = dict(
            line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line
        )
        reserved = 0
        for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
            fields = line.split()
            if len(fields) == 5 and fields[1].startswith("---"):  # no path: anonymous; no access: reserved
                reserved += 1
        return int(status["Threads"]), reserved, int(status["RssAnon"].split()[0])
    except (OSError, KeyError, ValueError):
        return None


def rss_kb(pid: int) -> int | None:
    """Resident memory of ``pid`` [kB], or ``None`` once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


@dataclass
class Expected:
    """An event the soak caused: ``kind`` on ``module``, stamped at or after ``after`` (the supervisor's wall clock).

    A ``fault`` is expected with the detection time its agent reported (simulated time), and is
    found only with exactly that detection time.
    """

    kind: str
    module: int
    after: float
    cycle: int
    detection_time: float | None = None
    found: bool = False


@dataclass
class Tally:
    expected: list[Expected] = field(default_factory=list)
    agent_counts: list[dict[str, Any]] = field(default_factory=list)  # one per agent lifetime
    memory: list[dict[str, Any]] = field(default_factory=list)
    shapes: list[dict[str, Any]] = field(default_factory=list)  # threads, reservations, RssAnon, per sample
    sim_lag: list[float] = field(default_factory=list)  # wall - sim time drift [s], per check
    supervisor_kills: int = 0
    failed_queries: list[str] = field(default_factory=list)
    undetected: list[dict[str, Any]] = field(default_factory=list)  # injected faults no agent latched
    prelatched: int = 0  # injected on a module still latched from before: its detection cannot be seen


class Soak:
    def __init__(self, args: argparse.Namespace) -> None:

        self.args = args
        self.out = Path(args.out)
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        self.events_file = self.out / "events.jsonl"
        self.events_file.unlink(missing_ok=True)
        for old in (self.out / "logs").glob("*.log"):
            old.unlink()
        self.procs = ProcessGroup(self.out / "logs")
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.common = ["--robot", str(ROBOT), "--connect", self.endpoint]
        self.tally = Tally()
        self.lifetimes: dict[str, int] = {}  # starts per process name
        self._conf = client_config(self.endpoint)
        self.session: zenoh.Session | None = None
        self._next_mem = 0.0  # when memory is sampled next (monotonic) [s]
        self._supervisor_down = False

    # ---- processes
    def start(self, name: str, *args: str) -> None:
        self.procs.mrr(name, *args)
        self.lifetimes[name] = self.lifetimes.get(name, 0) + 1

    def start_agent(self, module: int) -> None:
        self.start(f"agent{module}", "agent", "--module", str(module), "--detector", str(DETECTOR), *self.common)

    def agent_name(self, module: int) -> str:
        """The process that serves ``module``: its own, or with ``--host-agents`` the host of modules 1 and 2."""
        return "agents" if self.args.host_agents and module in (1, 2) else f"agent{module}"

    def start_supervisor(self) -> None:
        self.start("supervisor", "supervisor", *self.common, "--expect", "1,2", "--events-file", str(self.events_file))

    # ---- queries
    def ask(self, what: str, call: Callable[[], R], count: bool = True) -> R | None:
        """``call()``'s answer; ``None`` if the service refused, or (counted as unanswered, if ``count``) was silent."""
        try:
            return call()
        except RequestRefusedError:
            return None
        except NoAnswerError:
            if count:
                self.tally.failed_queries.append(what)
            return None

    def sim_time(self, count: bool = True) -> float:
        st = self.ask("sim/state", self.sim.state, count=count)
        return st.t if st is not None else float("nan")

    def agent_health(self, module: int) -> HealthMsg | None:
        st = self.ask(f"module/{module}/status", lambda: self.agents.status(module))
        return st.health if st is not None else None

    # ---- the run
    def sample_memory(self, t0: float) -> None:
        row: dict[str, Any] = {"wall": round(time.monotonic() - t0, 1)}
        for name, proc in self.procs.procs.items():
            kb = rss_kb(proc.pid)
            if kb is not None:
                row[name] = kb
                row[f"{name}@"] = self.lifetimes.get(name, 1)  # which lifetime of that process
        row["soak"] = rss_kb(os.getpid())
        self.tally.memory.append(row)
        shape: dict[str, Any] = {"wall": row["wall"]}
        for name, pid in [*((n, p.pid) for n, p in self.procs.procs.items()), ("soak", os.getpid())]:
            got = process_shape(pid)
            if got is not None:
                shape[name] = got
        self.tally.shapes.append(shape)

    def wait_until(self, deadline: float, t0: float) -> None:
        """Sleep until ``deadline`` (monotonic), sampling memory on the way and failing if a service died."""
        while True:
            now = time.monotonic()
            if self._next_mem <= now:
                self.sample_memory(t0)
                self._next_mem = now + self.args.memory_every
            dead = [n for n in self.procs.exited() if n != "supervisor" or not self._supervisor_down]
            if dead:
                raise RuntimeError(f"service(s) {', '.join(dead)} stopped on their own; see {self.out / 'logs'}")
            if now >= deadline:
                return
            time.sleep(min(0.5, deadline - now, max(0.0, self._next_mem - now)))

    def run(self) -> dict[str, Any]:
        args = self.args
        self.start("router", "router", "--listen", self.endpoint)
        wait_for_port(self.port, 15.0)
        self.start_supervisor()
        if args.host_agents:  # modules 1 and 2 in one process (the plugged module 3 keeps one of its own)
            self.start("agents", "agent", "--module", "1,2", "--detector", str(DETECTOR), *self.common)
        else:
            for m in (1, 2):
                self.start_agent(m)
        self.session = zenoh.open(self._conf)
        self.sim = SimClient(self.session, timeout=3.0)
        self.agents = AgentClient(self.session, timeout=3.0)
        time.sleep(1.5)
        total = args.minutes * 60.0
        self.start("sim", "sim", *self.common, "--modules", "2", "--duration", str(total + FIRST_CYCLE_AT + 120))
        t0 = time.monotonic()
        self._next_mem = t0
        while not self.sim_time(count=False) >= FIRST_CYCLE_AT:  # NaN until the bus answers
            if time.monotonic() - t0 > FIRST_CYCLE_AT + 30:
                raise RuntimeError(f"the simulator did not start; see {self.out / 'logs' / 'sim.log'}")
            self.wait_until(time.monotonic() + 0.5, t0)
        sim0, wall0 = self.sim_time(), time.monotonic()
        cycle = 0
        progress_at = time.monotonic()
        while time.monotonic() - wall0 + args.cycle <= total:
            cycle += 1
            c0 = time.monotonic()
            t_sim = self.sim_time()
            if math.isfinite(t_sim):
                self.tally.sim_lag.append((time.monotonic() - wall0) - (t_sim - sim0))
            # +0: plug module 3 and start its agent
            before = time.time()
            plugged = self.ask("sim/plug", self.sim.plug)
            if plugged is not None and plugged.module is not None:
                self.start_agent(plugged.module)
                self.tally.expected.append(Expected("joined", 3, before, cycle))
            # +5: a fault, maybe with the supervisor down
            self.wait_until(c0 + 5.0, t0)
            module = 1 + (cycle - 1) % 2
            fault = FAULTS[((cycle - 1) // 2) % len(FAULTS)]
            kill = args.kill_every > 0 and cycle % args.kill_every == 0
            if kill:
                self.procs.stop("supervisor", signal.SIGKILL)
                self._supervisor_down = True
                self.tally.supervisor_kills += 1
            injected = self.ask("sim/inject", lambda: self.sim.inject(module, in_=0.5, **fault))  # noqa: B023
            onset = injected.fault.onset if injected is not None and injected.fault is not None else None
            if kill:
                self.wait_until(c0 + 9.0, t0)
                self.start_supervisor()
                self._supervisor_down = False
            # +15: what the agent latched is expected in the history; then reset whatever is latched
            self.wait_until(c0 + 15.0, t0)
            for m in (1, 2, 3):
                h = self.agent_health(m)
                if m == module and onset is not None:
                    det = h.detection_time if h and h.fault_latched else None
                    if det is not None and det >= onset:
                        self.tally.expected.append(Expected("fault", m, 0.0, cycle, detection_time=float(det)))
                    elif det is not None:
                        self.tally.prelatched += 1
                    else:
                        self.tally.undetected.append({"cycle": cycle, "module": m, "onset": onset, **fault})
                if h and h.fault_latched:
                    before = time.time()
                    if self.ask(f"module/{m}/reset", lambda: self.agents.reset(m)) is not None:  # noqa: B023
                        self.tally.expected.append(Expected("reset", m, before, cycle))
            # +25: unplug module 3, its agent's counters first
            self.wait_until(c0 + 25.0, t0)
            h = self.agent_health(3)
            if h:
                self.tally.agent_counts.append({"agent": f"agent3#{self.lifetimes['agent3']}", **h.model_dump()})
            before = time.time()
            if self.ask("sim/unplug", lambda: self.sim.unplug(3)) is not None:
                self.procs.stop("agent3")
                self.tally.expected.append(Expected("left", 3, before, cycle))
                self.tally.expected.append(Expected("removed", 3, before, cycle))
            self.wait_until(c0 + args.cycle, t0)
            if time.monotonic() - progress_at >= 60.0:
                progress_at = time.monotonic()
                mem = self.tally.memory[-1]
                print(
                    f"soak: {(time.monotonic() - wall0) / 60:5.1f} of {args.minutes:g} min, cycle {cycle}, "
                    + ", ".join(f"{k} {v / 1024:.0f} MB" for k, v in mem.items() if k != "wall" and "@" not in k),
                    flush=True,
                )
        # the end: the long-lived agents' counters, then the history on disk
        time.sleep(2.0)
        for m in (1, 2):
            h = self.agent_health(m)
            if h:
                name = self.agent_name(m)
                self.tally.agent_counts.append({"agent": f"{name}:{m}#{self.lifetimes[name]}", **h.model_dump()})
        self.sample_memory(t0)
        # the history as it stands before the shutdown (whose left events are no part of the soak)
        history = [json.loads(line) for line in self.events_file.read_text().splitlines() if line.strip()]
        return {"cycles": cycle, "wall": time.monotonic() - wall0, "history": history}

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
        order = {"sim": 0, "supervisor": 2, "router": 3}
        self.procs.stop_all(lambda n: order.get(n, 1))


def fault_roles(expected: list[Expected], history: list[dict[str, Any]]) -> dict[str, Counter[str]]:
    """The supervisor's last word on each latched fault (primary, or consequential of another module's), for the
    injected ones and for the others (a neighbour's flag): ``{"injected": ..., "other": ...}``."""
    injected = {(e.module, e.detection_time) for e in expected if e.kind == "fault" and e.detection_time is not None}
    last: dict[tuple[int, float], str] = {}
    for ev in history:  # oldest first: the last role event wins
        if ev["kind"] in ("fault", "primary", "consequential") and ev.get("detection_time") is not None:
            role = "consequential" if ev.get("consequential_of") is not None else "primary"
            last[(ev["module"], ev["detection_time"])] = role
    out: dict[str, Counter[str]] = {"injected": Counter(), "other": Counter()}
    for key, role in last.items():
        out["injected" if key in injected else "other"][role] += 1
    return out


def match_events(expected: list[Expected], history: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mark each expected event found in ``history`` (each history event used once); the rest is extra."""
    used: set[int] = set()
    for exp in expected:
        for i, ev in enumerate(history):
            if i in used or ev["kind"] != exp.kind or ev["module"] != exp.module:
                continue
            if exp.detection_time is not None:
                det = ev.get("detection_time")
                if det is None or abs(det - exp.detection_time) > 1e-9:
                    continue
            elif ev.get("stamp", 0.0) < exp.after - 0.05:  # same machine, same clock; 50 ms for rounding
                continue
            exp.found = True
            used.add(i)
            break
    return [ev for i, ev in enumerate(history) if i not in used]


def memory_summary(rows: list[dict[str, Any]], warmup: float) -> list[dict[str, Any]]:
    """Per long-lived process: RSS after the warm-up, at the end, the peak, and the growth per hour.

    The growth is measured over the process's longest lifetime (the supervisor is restarted now
    and then), from ``warmup`` seconds into it.
    """
    out = []
    for name in ("router", "supervisor", "agent1", "agent2", "agents", "sim", "soak"):
        lives: dict[int, list[tuple[float, int]]] = {}
        for r in rows:
            if r.get(name) is not None:
                lives.setdefault(int(r.get(f"{name}@", 1)), []).append((r["wall"], r[name]))
        if not lives:
            continue
        pts = max(lives.values(), key=lambda p: p[-1][0] - p[0][0])
        after = [p for p in pts if p[0] - pts[0][0] >= warmup] or pts
        if len(after) < 2:
            continue
        (w0, m0), (w1, m1) = after[0], after[-1]
        half = [p for p in after if p[0] >= (w0 + w1) / 2.0]
        # a leak grows steadily, in both halves; a one-off allocation is one step, then flat
        steps = [(b[1] - a[1], b[0]) for a, b in itertools.pairwise(after)]
        step, step_at = max(steps, default=(0, w0))
        out.append(
            {
                "process": name,
                "lifetimes": len(lives),
                "measured_min": (w1 - w0) / 60.0,
                "after_warmup_mb": m0 / 1024,
                "end_mb": m1 / 1024,
                "peak_mb": max(m for p in lives.values() for _, m in p) / 1024,
                "growth_mb_per_h": (m1 - m0) / 1024 / max((w1 - w0) / 3600.0, 1e-9),
                "last_half_growth_mb_per_h": (half[-1][1] - half[0][1]) / 1024 / max((w1 - half[0][0]) / 3600.0, 1e-9),
                "largest_step_mb": step / 1024,
                "largest_step_at_min": step_at / 60.0,
            }
        )
    return out


def plot_memory(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for name in ("router", "supervisor", "agent1", "agent2", "agents", "agent3", "sim", "soak"):
        pts = [(r["wall"] / 60, r[name] / 1024) for r in rows if r.get(name) is not None]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, ".-" if name != "agent3" else ".", ms=2, lw=1, label=name)
    ax.set_xlabel("wall time [min]")
    ax.set_ylabel("resident memory [MB]")
    ax.set_title("mrr soak: memory per process (agent3 lives one plug cycle at a time)")
    ax.grid(alpha=0.3)
    ax.legend(ncol=4, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(args: argparse.Namespace, soak: Soak, meta: dict[str, Any], started: str) -> dict[str, Any]:
    tally = soak.tally
    history = meta["history"]
    extra = match_events(tally.expected, history)
    lost = [e for e in tally.expected if not e.found]
    received = sum(int(c["samples"]) for c in tally.agent_counts)
    missed = sum(int(c.get("missed", 0)) for c in tally.agent_counts)
    rejected = sum(sum(c.get("rejected", {}).values()) for c in tally.agent_counts)
    mem = memory_summary(tally.memory, warmup=args.warmup)
    with open(soak.out / "memory.csv", "w", newline="") as fh:
        names = sorted({k for r in tally.memory for k in r if "@" not in k} - {"wall"})
        w = csv.writer(fh)
        w.writerow(["wall_s", *[f"{n}_kb" for n in names]])
        for r in tally.memory:
            w.writerow([r["wall"], *[r.get(n, "") for n in names]])
    with open(soak.out / "shape.csv", "w", newline="") as fh:
        # what to read a memory step against: did a thread or a malloc arena come with it
        names = sorted({k for r in tally.shapes for k in r} - {"wall"})
        w = csv.writer(fh)
        w.writerow(["wall_s", *[f"{n}_{x}" for n in names for x in ("threads", "reserved_maps", "rss_anon_kb")]])
        for r in tally.shapes:
            w.writerow([r["wall"], *[v for n in names for v in (r.get(n) or ("", "", ""))]])
    fig = ROOT / "docs" / "soak_memory.png"
    plot_memory(tally.memory, fig)
    kinds: dict[str, list[int]] = {}
    for e in tally.expected:
        k = kinds.setdefault(e.kind, [0, 0])
        k[0] += 1
        k[1] += int(e.found)
    extra_kinds = Counter(f"{ev['kind']} {ev['module']}" for ev in extra)
    roles = fault_roles(tally.expected, history)
    result = {
        "started": started,
        "minutes": args.minutes,
        "cycles": meta["cycles"],
        "wall_s": meta["wall"],
        "supervisor_kills": tally.supervisor_kills,
        "expected_events": {k: {"expected": v[0], "found": v[1]} for k, v in kinds.items()},
        "events_lost": [e.__dict__ for e in lost],
        "faults_undetected": tally.undetected,
        "faults_on_a_latched_module": tally.prelatched,
        "extra_events": dict(extra_kinds),
        "fault_roles": {k: dict(v) for k, v in roles.items()},
        "history_events": len(history),
        "samples_received": received,
        "samples_missed": missed,
        "samples_rejected": rejected,
        "agent_lifetimes": len(tally.agent_counts),
        "max_sim_lag_s": max(tally.sim_lag, default=0.0),
        "failed_queries": tally.failed_queries,
        "memory": mem,
    }
    (soak.out / "soak.json").write_text(json.dumps(result, indent=2))
    hosted = " --host-agents" if args.host_agents else ""
    lines = [
        "## Soak (`benchmarks/soak.py`)",
        "",
        f"Machine: {machine()}.  ",
        f"Started {started}; command: `./run soak --minutes {args.minutes:g}{hosted}` "
        f"(cycle {args.cycle:g} s, supervisor SIGKILLed every {args.kill_every} cycles).",
        "",
        f"- {meta['cycles']} cycles in {meta['wall'] / 60:.1f} min: module 3 plugged and unplugged "
        f"{meta['cycles']} times, {meta['cycles']} faults injected (ramp 1 Nm/s for 0.5 s and free-swing for 0.25 s, "
        f"on modules 1 and 2 in turn), the supervisor SIGKILLed and restarted {tally.supervisor_kills} time(s), "
        "each time just before a fault.",
        f"- The agents latched {kinds.get('fault', [0])[0]} of the {meta['cycles']} injected faults; "
        f"{len(tally.undetected)} went undetected"
        + (
            " ("
            + ", ".join(f"{u['kind']} on module {u['module']} at t={u['onset']:.1f} s" for u in tally.undetected)
            + ")"
            if tally.undetected
            else ""
        )
        + f" and {tally.prelatched} hit a module still latched from before. That is the detector's own figure; "
        "what the monitoring must not lose is below.",
        f"- **Events lost: {len(lost)}** of {len(tally.expected)} expected (every latched fault with its agent's "
        "detection time, and every reset, module 3 joined, left and removed; "
        + ", ".join(f"{k} {v[1]}/{v[0]}" for k, v in kinds.items())
        + f"); {len(history)} events in the history in all.",
        "- Extra events (not caused on purpose, not losses): "
        + (", ".join(f"{k}: {v}" for k, v in sorted(extra_kinds.items())) or "none")
        + ".",
        f"- Primary or consequential (the supervisor's last word): the injected faults "
        f"{roles['injected']['primary']} primary, {roles['injected']['consequential']} consequential; the other "
        f"modules' flags {roles['other']['consequential']} consequential, {roles['other']['primary']} primary.",
        f"- **Samples lost: {missed}** (gaps in `seq`) of {received} received over {len(tally.agent_counts)} "
        f"agent lifetimes; {rejected} rejected.",
        f"- The bus's lag behind real time at most {max(max(tally.sim_lag, default=0.0), 0.0) * 1e3:.0f} ms; "
        f"queries unanswered within 3 s: {len(tally.failed_queries)}"
        + (f" ({', '.join(sorted(set(tally.failed_queries)))})" if tally.failed_queries else "")
        + ".",
        "",
        f"Memory (RSS), over each process's longest lifetime from {args.warmup:g} s into it (the supervisor "
        "is restarted with every kill, so its lifetimes are short; agent3 lives one plug cycle at a time and "
        "is only in the figure):",
        "",
        "| process | lifetimes | measured over [min] | after warm-up [MB] | end [MB] | peak, all lifetimes [MB] "
        "| growth [MB/h] | growth, last half [MB/h] | largest step [MB] (at [min]) |",
        "|---|---|---|---|---|---|---|---|---|",
        *[
            f"| {m['process']} | {m['lifetimes']} | {m['measured_min']:.1f} | {m['after_warmup_mb']:.1f} "
            f"| {m['end_mb']:.1f} | {m['peak_mb']:.1f} | {m['growth_mb_per_h']:+.1f} "
            f"| {m['last_half_growth_mb_per_h']:+.1f} | {m['largest_step_mb']:+.1f} ({m['largest_step_at_min']:.1f}) |"
            for m in mem
        ],
        "",
        "A leak shows as growth in both halves; a one-off allocation as one step, then a flat last half.",
        "",
        "![memory per process over the soak](soak_memory.png)",
        "",
    ]
    write_section(ROOT / "docs" / "reliability.md", "soak", lines)
    print("\n".join(lines))
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--minutes", type=float, default=30.0, help="how long to run [min] (default 30)")
    p.add_argument("--cycle", type=float, default=40.0, help="one plug/fault/reset/unplug cycle [s] (>= 30)")
    p.add_argument("--kill-every", type=int, default=5, help="SIGKILL the supervisor every N cycles (0: never)")
    p.add_argument("--memory-every", type=float, default=10.0, help="memory sampling period [s]")
    p.add_argument("--warmup", type=float, default=120.0, help="memory growth is measured from here [s]")
    p.add_argument("--out", default=str(ROOT / "out" / "soak"), help="directory for logs and results")
    p.add_argument(
        "--host-agents", action="store_true", help="modules 1 and 2 in one host process (mrr agent --module 1,2)"
    )
    args = p.parse_args(argv)
    if args.cycle < 30.0:
        p.error(f"--cycle {args.cycle:g}: one cycle needs at least 30 s")
    if args.minutes * 60.0 < args.cycle:
        p.error(f"--minutes {args.minutes:g}: shorter than one cycle ({args.cycle:g} s)")
    started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    soak = Soak(args)
    signal.signal(signal.SIGTERM, lambda _s, _f: (_ for _ in ()).throw(KeyboardInterrupt()))
    try:
        meta = soak.run()
    except KeyboardInterrupt:
        print("soak: interrupted; no report written", file=sys.stderr)
        return 130
    except Exception as exc:  # a service died, a port, Zenoh: say what, the services are stopped below
        print(f"soak: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    finally:
        soak.close()
    result = report(args, soak, meta, started)
    return 0 if not result["events_lost"] and result["samples_missed"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
