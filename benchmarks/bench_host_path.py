"""What a host of agents pays per sample (reported, never asserted): its subscriptions, and its own Python path.

Run: ``./run bench`` (or ``python benchmarks/bench_host_path.py [--quick]``). Updates its section of
``docs/benchmarks.md``:

- 64 modules' samples at 1 kHz each (one publishing process, through the embedded router) received by
  one process that only decodes them: with a subscription per module, then with one subscription to
  ``module/*/sample`` (what a host of a quarter of the robot or more takes,
  :func:`module_agent.service.one_subscription`), then with what a host declares beside it (each module's
  residual publisher, and each module's sample key): the receiver's CPU, and the samples it got;
- a host's own path without any transport: 64 agents (``module_agent.service._Agent``) fed in turn, one
  sample each, as the host's callback feeds them; microseconds a sample, with every residual and with
  ``--residual-every 10`` and with every residual batched ten to a message (``--residual-batch 10``), on the
  monitors' pure path and on their compiled lane.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish  # noqa: E402
from mrr_cli.processes import ProcessGroup, free_port  # noqa: E402

MODULES = 64
# the receiver's ways, each its own run: a subscriber per module; one to module/*/sample; the same with each
# module's residual publisher declared on the session (a host's other keys); and with each module's sample key
# declared too (what a host does)
SUBSCRIPTIONS = {
    "per-module": "one per module",
    "one": "one to `module/*/sample`",
    "pubs": "one, and each module's residual publisher declared",
    "pubs+keys": "one, the publishers, and each module's sample key declared (`declare_keyexpr`): a host",
}

RECEIVER = """
import sys, time, json, zenoh, msgpack
endpoint, n, mode, seconds = sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
got = [0]
def take(sample):
    msgpack.unpackb(sample.payload.to_bytes())
    got[0] += 1
with zenoh.open(conf) as s:
    if mode in ("pubs", "pubs+keys"):  # what a host declares beside: each module's residual publisher
        pubs = [s.declare_publisher(f"mrr/scale_chain/module/{m}/residual") for m in range(1, n + 1)]
    if mode == "pubs+keys":  # and each module's sample key (module_agent.service.run_agent)
        keys = [s.declare_keyexpr(f"mrr/scale_chain/module/{m}/sample") for m in range(1, n + 1)]
    if mode == "per-module":
        subs = [s.declare_subscriber(f"mrr/scale_chain/module/{m}/sample", take) for m in range(1, n + 1)]
    else:
        subs = [s.declare_subscriber("mrr/scale_chain/module/*/sample", take)]
    time.sleep(2.5)
    c0, w0 = time.process_time(), time.perf_counter()
    time.sleep(seconds + 1.0)
    print(json.dumps({"cpu": (time.process_time() - c0) / (time.perf_counter() - w0), "got": got[0]}), flush=True)
"""

PUBLISHER = """
import sys, time, json, zenoh, msgpack
endpoint, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
with zenoh.open(conf) as s:
    pubs = [s.declare_publisher(f"mrr/scale_chain/module/{m}/sample") for m in range(1, n + 1)]
    time.sleep(3.0)
    start = time.perf_counter()
    for k in range(int(seconds * 1000)):
        payload = msgpack.packb({"t": k * 1e-3, "seq": k, "q": 0.0, "qd": 0.3, "tau_cmd": 0.01, "tau_s": 0.1})
        for pub in pubs:
            pub.put(payload)
        delay = start + (k + 1) / 1000 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    time.sleep(1.5)
"""


def subscriptions(seconds: float) -> dict[str, dict[str, Any]]:
    """The decoding receiver's CPU and samples, per way of subscribing (each its own run, same router)."""
    import json

    out: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        procs = ProcessGroup(Path(tmp))
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        procs.mrr("router", "router", "--listen", endpoint)
        time.sleep(0.5)
        try:
            for mode in SUBSCRIPTIONS:
                receiver = subprocess.Popen(
                    [sys.executable, "-c", RECEIVER, endpoint, str(MODULES), mode, str(seconds)],
                    stdout=subprocess.PIPE,
                    text=True,
                )
                subprocess.run(
                    [sys.executable, "-c", PUBLISHER, endpoint, str(MODULES), str(seconds)], check=True, timeout=120
                )
                stdout, _ = receiver.communicate(timeout=60)
                out[mode] = {**json.loads(stdout), "sent": int(seconds * 1000) * MODULES}
                print(f"  {mode}: {out[mode]}", file=sys.stderr, flush=True)
        finally:
            procs.stop_all()
    return out


def own_path(samples: int, residual_every: int, engine: str = "auto", residual_batch: int = 1) -> float:
    """Microseconds a sample of 64 agents' own path (decode, detect, checks, ring, residual), no transport.

    ``engine``: ``python`` runs the monitors' pure path (``MRR_ENGINE=python``), else the compiled lane where
    numba is installed.
    """
    import os

    before = os.environ.get("MRR_ENGINE")
    if engine == "python":
        os.environ["MRR_ENGINE"] = "python"
    try:
        return _own_path(samples, residual_every, residual_batch)
    finally:
        if before is None:
            os.environ.pop("MRR_ENGINE", None)
        else:
            os.environ["MRR_ENGINE"] = before


def _own_path(samples: int, residual_every: int, residual_batch: int = 1) -> float:
    from benchmarks.bench_services import DETECTOR_QUIET, ROBOT_N, write_scale_robot
    from module_agent.service import _Agent
    from mrr_contract.config import load_detector_config, load_robot_config
    from mrr_contract.wire import Keys, SampleMsg, encode

    write_scale_robot(MODULES)
    robot, cfg = load_robot_config(ROBOT_N), load_detector_config(DETECTOR_QUIET)
    keys = Keys(robot.name)

    class Discard:  # a publisher that sends nothing: the transport is not measured here
        def put(self, payload: bytes) -> None:
            pass

    class Payload:
        def __init__(self, data: bytes) -> None:
            self.data = data

        def to_bytes(self) -> bytes:
            return self.data

    class Sample:  # what the host's callback gets from Zenoh, without a timestamp
        timestamp = None

        def __init__(self, key: str, data: bytes) -> None:
            self.key_expr, self.payload = key, Payload(data)

    by_key = {}
    for m in range(1, MODULES + 1):
        agent = _Agent(m, robot, cfg, keys, 1.0, None, 1.0, 300.0, residual_every, None, residual_batch)
        agent._residuals = agent._healths = Discard()  # type: ignore[assignment]
        by_key[keys.sample(m)] = agent.on_sample
    steps = samples // MODULES
    bursts = [
        [
            Sample(
                keys.sample(m),
                encode(SampleMsg(t=k * 1e-3, seq=k, q=0.0, qd=0.3 + 0.2 * math.sin(k * 1e-3), tau_cmd=0.01, tau_s=0.1)),
            )
            for m in range(1, MODULES + 1)
        ]
        for k in range(steps)
    ]
    t0 = time.perf_counter()
    for burst in bursts:
        for sample in burst:  # as the host's dispatch: the module's agent by the sample's key
            by_key[str(sample.key_expr)](sample)  # type: ignore[arg-type]
    return (time.perf_counter() - t0) / (steps * MODULES) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    print("subscriptions ...", file=sys.stderr, flush=True)
    subs = subscriptions(3.0 if args.quick else 10.0)
    print("the host's own path ...", file=sys.stderr, flush=True)
    n = 64_000 if args.quick else 192_000
    from module_agent import compiled

    engines = ["python", "compiled"] if compiled.available() else ["python"]
    # (every, batch): every residual, one in 10, every residual ten to a message
    ways = ((1, 1), (10, 1), (1, 10))
    own = {(e, w): min(own_path(n, w[0], e, w[1]) for _ in range(3)) for e in engines for w in ways}
    lines = [
        *header("A host's cost per sample", "bench_host_path.py", args.quick),
        f"{MODULES} modules' samples at 1 kHz each, one publishing process, through the embedded router, received by "
        "one process that only decodes them (msgpack):",
        "",
        "| subscriptions | receiver's CPU | per sample | samples got / sent |",
        "|---|---|---|---|",
        *(
            f"| {SUBSCRIPTIONS[mode]} | {100 * r['cpu']:.0f} % of a core | {r['cpu'] / (MODULES * 1000) * 1e6:.1f} us | "
            f"{r['got']:,} / {r['sent']:,} |"
            for mode, r in subs.items()
        ),
        "",
        "A key declared under `module/<id>/` (a publisher here; in runs by hand a queryable, a subscriber or a bare "
        "`declare_keyexpr` did the same) made each of that module's samples dearer to deliver to the one "
        "subscription; declaring each sample's own key as well took that cost away, and a little more. Why, in "
        "Zenoh's routing, was not looked into: these are measurements.",
        "",
        f"A host's own path without transport: {MODULES} agents fed one sample each in turn, as a host's callback "
        "feeds them (decoding, the checks, the detector, the latch's ring, the residual's window; its put discarded):",
        "",
        "| residuals | " + " | ".join(f"{e} path" for e in engines) + " |",
        "|---|" + "---|" * len(engines),
        "| every one | " + " | ".join(f"{own[e, (1, 1)]:.2f} us" for e in engines) + " |",
        "| `--residual-every 10` | " + " | ".join(f"{own[e, (10, 1)]:.2f} us" for e in engines) + " |",
        "| every one, `--residual-batch 10` | " + " | ".join(f"{own[e, (1, 10)]:.2f} us" for e in engines) + " |",
        "",
        "The compiled path is the monitor's lane (`ModuleMonitor`, numba): the usual sample decoded, checked, "
        "detected, ringed and windowed (or batched: the kernel encodes the batch's message) in one compiled call; "
        "the pure path takes the rest.",
        "",
    ]
    publish(args.out, "host-path", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
