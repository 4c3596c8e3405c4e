"""Benchmark: a host of 64 modules that all flag within the same second (a common cause: a power dip, an e-stop).

Run: ``./run bench`` (or ``python benchmarks/bench_flag_storm.py [--quick]``). Updates its section of
``docs/benchmarks.md`` (reported, never asserted). On loopback through an embedded router: ``mrr agent --module
1-64 --residual-every 10`` (every module joint 1 of the paper's robot, a threshold above its own residual on the
stream; one residual per 10 samples, a flag change at once: what a host of 64 holds unflagged) fed at 1 kHz per module by this
process, every module's command stepped by the same amount at the same sample (``STEP_AT``): every module flags
within a few samples of it, and each one's diagnosis is asked for 0.3 s later. Measured, per module: its samples
accepted (its health's count at the end against those sent), the sample its fault latched at against the one the
same detector flags offline on the same samples (``mrr detect``'s path), the time from the publication of that
sample to the latched health's arrival, and from it to the first health carrying a diagnosis. The issue's
targets: no sample unaccepted, no latch late by more than one sample, and a stated bound on the diagnoses.

The same run without the step comes first, for reference: the publisher puts with congestion control BLOCK, so a
host that falls behind holds it back rather than losing samples, and how far it is held back without a flag is
this machine's own (64 puts a millisecond from Python, the router and the host on two cores).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import msgpack  # noqa: E402
import yaml  # noqa: E402
import zenoh  # noqa: E402

from benchmarks._report import header, publish, verdict  # noqa: E402
from benchmarks.bench_services import publish_paced, sample_publishers  # noqa: E402
from mrr_cli.processes import ProcessGroup, free_port, wait_for_port  # noqa: E402
from mrr_contract.wire import Keys, SampleMsg, encode  # noqa: E402
from mrr_contract.zenoh_session import client_config  # noqa: E402

KEYS = Keys("storm_chain")
RATE = 1000.0  # [Hz] per module
STEP_AT = 3.0  # [s] the sample time every module's command steps at
STEP = 1.0  # [Nm, rotor side] the step: past the threshold within tens of samples
MARGIN = 3.0  # the threshold over the largest |e| before the step
# one residual per 10 samples (its largest |e|; a flag change at once): what a host of 64 holds without a flag
# (docs/benchmarks.md, "Many modules"), so that what is measured here is the flags' own load
EVERY = 10
# the stated bound on a first diagnosis (module_agent/diagnosis_queue.py): every module's first look ahead of it
# and its own, a job's time at most JOB_MAX on this machine, after its look is due (fit_span after the flag, then
# the next heartbeat)
JOB_MAX = 0.3  # [s]
FIT_SPAN, BEAT = 0.3, 0.25  # [s]


def stream(n: int, step: float = STEP) -> list[dict[str, Any]]:
    """The samples every module publishes (the same for all): a slow swing, the command stepped by ``step`` at
    ``STEP_AT``."""
    out = []
    for k in range(n):
        t = k / RATE
        qd = 0.3 + 0.2 * float(np.sin(t))
        tau_cmd = 0.01 + 0.005 * float(np.cos(t)) + (step if t >= STEP_AT else 0.0)
        out.append({"t": t, "seq": k, "q": 0.0, "qd": qd, "tau_cmd": tau_cmd, "tau_s": 0.1})
    return out


def _log(samples: list[dict[str, Any]]) -> Any:
    from mrr_contract.logs import SampleLog

    cols = {c: np.array([s[c] for s in samples], dtype=np.float64) for c in ("t", "q", "qd", "tau_cmd", "tau_s")}
    ones = np.ones(len(samples), dtype=np.int64)
    return SampleLog("storm", cols["t"], ones, cols["q"], cols["qd"], cols["tau_cmd"], cols["tau_s"])


def write_robot(tmp: Path, modules: int, samples: list[dict[str, Any]]) -> tuple[Path, Path, float, int]:
    """A chain of ``modules`` copies of the paper robot's joint 1, and joint 1's detector for each with a threshold
    ``MARGIN`` times the largest |e| the stream gives before the step (the hand-made motion is not the model's:
    the calibrated 1 mNm would flag it at once); that threshold and the sample the same detector flags offline
    (``mrr detect``'s path) on it."""
    from module_agent.offline import detect_log
    from mrr_contract.config import load_detector_config, load_robot_config

    m = load_robot_config().modules[0].model_dump()
    robot = tmp / "storm_chain.yaml"
    mods = [{**m, "id": i, "name": None} for i in range(1, modules + 1)]
    robot.write_text(yaml.safe_dump({"name": "storm_chain", "modules": mods}))
    r = load_robot_config(robot)
    one = r.model_copy(update={"modules": r.modules[:1]})
    joint1 = load_detector_config().settings_for(1).model_dump(exclude_none=True)
    detector = tmp / "storm_detector.yaml"
    detector.write_text(yaml.safe_dump({"defaults": {**joint1, "rho_c": 1000.0}}))
    rows, _ = detect_log(_log(samples), one, load_detector_config(detector, r))
    t, e = np.array([row[0] for row in rows]), np.array([row[2] for row in rows])
    rho_c = MARGIN * float(np.abs(e[t < STEP_AT]).max())
    detector.write_text(yaml.safe_dump({"defaults": {**joint1, "rho_c": rho_c}}))
    _, summaries = detect_log(_log(samples), one, load_detector_config(detector, r))
    first = summaries[0].first_fault_time
    if first is None or first < STEP_AT:
        raise SystemExit(f"the stream flags offline at {first}, not after the step at {STEP_AT} s")
    return robot, detector, rho_c, round(first * RATE)


def run(modules: int, seconds: float, step: float = STEP) -> dict[str, Any]:
    """One run; with ``step`` 0 the reference: the same host, threshold and stream, without a flag."""
    n = int(seconds * RATE)
    samples = stream(n)
    payloads = [encode(SampleMsg(**s)) for s in (samples if step == STEP else stream(n, step))]
    with tempfile.TemporaryDirectory(prefix="mrr-bench-storm-") as tmp_name:
        tmp = Path(tmp_name)
        robot, detector, rho_c, want = write_robot(tmp, modules, samples)
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        procs = ProcessGroup(tmp)
        sent = np.zeros(n, dtype=np.float64)
        latched_at: dict[int, int] = {}  # module -> seq of its first flagged residual
        health_latched: dict[int, float] = {}
        diagnosed: dict[int, float] = {}
        last_health: dict[int, dict[str, Any]] = {}
        lock = threading.Lock()

        residuals = [0]

        def on_residual(smp: Any) -> None:
            residuals[0] += 1
            r = msgpack.unpackb(smp.payload.to_bytes())
            if r["fault"]:
                with lock:
                    latched_at.setdefault(r["module"], r["seq"])

        def on_health(smp: Any) -> None:
            now = time.perf_counter()
            h = msgpack.unpackb(smp.payload.to_bytes())
            m = h["module"]
            with lock:
                last_health[m] = h
                if h["fault_latched"]:
                    health_latched.setdefault(m, now)
                    if h.get("diagnosis") or "no diagnosis" in h.get("message", ""):
                        diagnosed.setdefault(m, now)

        try:
            procs.mrr("router", "router", "--listen", endpoint)
            wait_for_port(port, 15)
            host = procs.mrr(
                "host", "agent", "--module", f"1-{modules}", "--robot", str(robot), "--detector", str(detector),
                "--connect", endpoint, "--residual-every", str(EVERY),
            )  # fmt: skip
            with zenoh.open(client_config(endpoint)) as s:
                s.declare_subscriber(KEYS.residual("*"), on_residual)
                s.declare_subscriber(KEYS.health("*"), on_health)
                pubs = sample_publishers(s, KEYS, modules)
                deadline = time.monotonic() + 60
                while len(last_health) < modules and time.monotonic() < deadline:
                    time.sleep(0.2)
                time.sleep(1.0)
                start = publish_paced(pubs, payloads.__getitem__, sent, RATE, time.perf_counter)
                behind = time.perf_counter() - start - seconds
                time.sleep(3.0)  # the last samples, and two heartbeats' health
            if host.poll() is not None:
                raise SystemExit(f"the host stopped: {(tmp / 'host.log').read_text()[-2000:]}")
        finally:
            procs.stop_all()
    with lock:
        accepted = {m: int(h["samples"]) for m, h in last_health.items()}
        missed = sum(int(h["missed"]) for h in last_health.values())
        rejected = sum(sum(h["rejected"].values()) for h in last_health.values())
        seqs = dict(latched_at)
        latch_ms = [1e3 * (health_latched[m] - sent[seqs[m]]) for m in health_latched if m in seqs]
        diag_s = [diagnosed[m] - sent[seqs[m]] for m in diagnosed if m in seqs]
    late = [seqs[m] - want for m in seqs]
    return {
        "modules": modules,
        "seconds": seconds,
        "rho_c": rho_c,
        "sent": n * modules,
        "accepted": sum(accepted.values()),
        "missed": missed,
        "rejected": rejected,
        "want": want,
        "latched": len(seqs),
        "late_max": max(late) if late else None,
        "early_min": min(late) if late else None,
        "latch_p50": float(np.percentile(latch_ms, 50)) if latch_ms else float("nan"),
        "latch_max": max(latch_ms) if latch_ms else float("nan"),
        "diagnosed": len(diag_s),
        "diag_p50": float(np.percentile(diag_s, 50)) if diag_s else float("nan"),
        "diag_max": max(diag_s) if diag_s else float("nan"),
        "behind": behind,
        "residuals": residuals[0],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 modules instead of 64")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    modules, seconds = (16, 10.0) if args.quick else (64, 15.0)
    # the reference first: what the same host, stream and publisher do on this machine without a flag
    ref = run(modules, seconds, step=0.0)
    print("without the step:", ref, file=sys.stderr)
    r = run(modules, seconds)
    print(r, file=sys.stderr)
    unaccepted = r["sent"] - r["accepted"]
    bound = modules * JOB_MAX + FIT_SPAN + BEAT
    lines = header("A host whose every module flags at once", "bench_flag_storm.py", args.quick)
    lines += [
        f"`mrr agent --module 1-{modules}` (each module joint 1 of the paper's robot, rho_c {r['rho_c'] * 1e3:.1f} mNm: "
        f"{MARGIN:g} times the stream's largest |e| before the step; `--residual-every {EVERY}`, what a host of 64 "
        "holds unflagged), fed "
        f"{RATE:g} Hz per module for {seconds:g} s; every module's command stepped by {STEP:g} Nm at t = {STEP_AT:g} s, "
        f"which the same detector flags offline at sample {r['want']}. The host's diagnoses run one at a time in a "
        "worker process of its own (numpy's BLAS on one thread), each module waiting at most once, first looks "
        f"before later ones (module_agent/diagnosis_queue.py): a first diagnosis within {modules} x {JOB_MAX:g} s + "
        f"{FIT_SPAN:g} s + a heartbeat ({BEAT:g} s) of its flag = {bound:.1f} s, the bound stated. The publisher puts "
        "with congestion control BLOCK: a host that falls behind holds it back rather than losing samples; the "
        "last row, the same run without the step, is what this machine does without a flag.",
        "",
        "| what | measured | target | |",
        "|---|---|---|---|",
        f"| samples not accepted, of {r['sent']:,} | {unaccepted:,} | 0 | {verdict(unaccepted == 0)} |",
        f"| modules latched | {r['latched']} of {modules} | all | {verdict(r['latched'] == modules)} |",
        f"| latch's sample against the offline flag's (latest, earliest) | {r['late_max']:+d} / {r['early_min']:+d} "
        f"| at most +1 | {verdict(r['late_max'] is not None and r['late_max'] <= 1)} |",
        f"| tripping sample's put to its latched health, p50 / max | {r['latch_p50']:.0f} / {r['latch_max']:.0f} ms | - | |",
        f"| ... to its first diagnosis, p50 / max ({r['diagnosed']} of {modules} modules) | {r['diag_p50']:.1f} / "
        f"{r['diag_max']:.1f} s | {bound:.1f} s | {verdict(r['diagnosed'] == modules and r['diag_max'] <= bound)} |",
        f"| the publisher behind its schedule at the end | {r['behind']:.2f} s | - | |",
        f"| without the step (no flag): samples not accepted; the publisher behind | "
        f"{ref['sent'] - ref['accepted']:,}; {ref['behind']:.2f} s | - | |",
    ]
    publish(args.out, "bench-flag-storm", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
