"""Benchmarks of the live views: what the dashboard, the Foxglove bridge and the recorder cost (reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_views.py [--quick]``). Updates its section of
``docs/benchmarks.md``. Every service is its own process on loopback through an embedded router: the
supervisor, two agents and ``mrr sim --modules 2`` (1 kHz per module: 2000 samples and 2000 residuals a
second), then each view in turn, alone and with a client:

- ``mrr dashboard``: no browser, then one stream reader (what a browser's ``EventSource`` gets):
  CPU, updates and bytes a second, decimated points a second;
- ``mrr foxglove``: no client, the shipped layout's topics subscribed, every topic subscribed, and every
  topic with ``--decimate 10``: CPU and messages a second received;
- ``mrr record``: CPU, messages and bytes a second written.

One agent's CPU in the same run is the yardstick: a view that costs about one agent is one more module.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import struct
import sys
import tempfile
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish  # noqa: E402
from benchmarks.bench_services import cpu_seconds  # noqa: E402
from live_view.foxglove_bridge import layout_topics  # noqa: E402
from mrr_cli.processes import ProcessGroup, free_port, wait_for_port  # noqa: E402

ROBOT_PLUS = str(ROOT / "configs" / "robots" / "paper_two_link_plus.yaml")
DETECTOR_PLUS = str(ROOT / "configs" / "detectors" / "paper_two_link_plus.yaml")
SUBPROTOCOL = "foxglove.sdk.v1"


def cpu_over(pids: list[int], seconds: float, during: Callable[[float], Any] | None = None) -> tuple[list[float], Any]:
    """Each process's CPU [share of a core] over ``seconds``; ``during(seconds)`` runs meanwhile (its result too)."""
    before = [cpu_seconds(p) for p in pids]
    t0 = time.monotonic()
    result = None
    if during is not None:
        result = during(seconds)
    else:
        time.sleep(seconds)
    wall = time.monotonic() - t0
    return [(cpu_seconds(p) - b) / wall for p, b in zip(pids, before, strict=True)], result


def read_stream(url: str) -> Callable[[float], dict[str, float]]:
    """A reader of the dashboard's event stream for the given seconds: updates, bytes and points a second."""

    def run(seconds: float) -> dict[str, float]:
        updates = points = 0
        size = 0
        first: float | None = None
        t0 = time.monotonic()
        with urllib.request.urlopen(url + "api/stream", timeout=10) as r:
            event = ""
            while time.monotonic() - t0 < seconds:
                line = r.readline().decode()
                size += len(line)
                if line.startswith("event: "):
                    event = line[7:].strip()
                elif line.startswith("data: ") and event == "update":
                    u = json.loads(line[6:])
                    if first is None:  # the whole window at once: not the steady rate
                        first = time.monotonic()
                        size = 0
                        continue
                    updates += 1
                    points += sum(len(tr["points"]) for tr in u.get("traces", {}).values())
        wall = time.monotonic() - (first or t0)
        return {"updates": updates / wall, "bytes": size / wall, "points": points / wall}

    return run


async def _foxglove(url: str, seconds: float, pick: Callable[[str], bool]) -> dict[str, float]:
    import websockets
    from websockets.typing import Subprotocol

    channels: dict[str, int] = {}
    received = 0
    async with websockets.connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None) as ws:
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:  # the advertisements of what is there
            try:
                msg = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m.get("op") == "advertise":
                    channels.update({c["topic"]: c["id"] for c in m["channels"]})
        wanted = [cid for topic, cid in channels.items() if pick(topic)]
        subs = [{"id": i, "channelId": cid} for i, cid in enumerate(wanted, 1)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            if isinstance(frame, bytes) and struct.unpack_from("<B", frame)[0] == 0x01:
                received += 1
        wall = time.monotonic() - t0
    return {"topics": len(wanted), "messages": received / wall}


def foxglove_client(url: str, pick: Callable[[str], bool]) -> Callable[[float], dict[str, float]]:
    return lambda seconds: asyncio.run(_foxglove(url, seconds, pick))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    seconds = 3.0 if args.quick else 15.0
    rows: list[tuple[str, float, float, str]] = []  # what, view's CPU, an agent's CPU, what the client got
    with tempfile.TemporaryDirectory() as tmp:
        procs = ProcessGroup(Path(tmp))
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        common = ["--connect", endpoint, "--robot", ROBOT_PLUS]
        try:
            procs.mrr("router", "router", "--listen", endpoint)
            wait_for_port(port, 15)
            procs.mrr("supervisor", "supervisor", *common, "--expect", "1,2")
            for m in (1, 2):
                procs.mrr(f"agent{m}", "agent", "--module", str(m), "--detector", DETECTOR_PLUS, *common)
            time.sleep(2.0)
            procs.mrr("sim", "sim", *common, "--modules", "2", "--duration", str(20 * seconds + 60))
            time.sleep(3.0)
            agent = procs.procs["agent1"].pid

            def measure(what: str, pid: int, client: Callable[[float], Any] | None, got: Callable[[Any], str]) -> None:
                print(f"{what} ...", file=sys.stderr, flush=True)
                (view, one_agent), result = cpu_over([pid, agent], seconds, client)
                rows.append((what, view, one_agent, got(result)))
                print(f"  {rows[-1]}", file=sys.stderr, flush=True)

            # the dashboard
            dport = free_port()
            dash = procs.mrr("dashboard", "dashboard", *common, "--port", str(dport))
            wait_for_port(dport, 20)
            time.sleep(2.0)
            url = f"http://127.0.0.1:{dport}/"
            measure("`mrr dashboard`, no browser", dash.pid, None, lambda _r: "-")
            measure(
                "`mrr dashboard`, one browser's stream",
                dash.pid,
                read_stream(url),
                lambda r: f"{r['updates']:.1f} updates/s, {r['points']:.0f} points/s, {r['bytes'] / 1e3:.1f} kB/s",
            )
            procs.stop("dashboard")
            # the Foxglove bridge
            layout = layout_topics()
            for label, extra, pick in (
                ("no client", [], None),
                ("the layout's topics", [], lambda t: t in layout),
                ("every topic", [], lambda _t: True),
                ("every topic, `--decimate 10`", ["--decimate", "10"], lambda _t: True),
            ):
                fport = free_port()
                bridge = procs.mrr("foxglove", "foxglove", *common, "--port", str(fport), *extra)
                wait_for_port(fport, 20)
                time.sleep(2.0)
                client = foxglove_client(f"ws://127.0.0.1:{fport}", pick) if pick is not None else None
                measure(
                    f"`mrr foxglove`, {label}",
                    bridge.pid,
                    client,
                    lambda r: "-" if r is None else f"{r['messages']:.0f} messages/s on {r['topics']} topics",
                )
                procs.stop("foxglove")
            # the recorder
            out = Path(tmp) / "bench.mcap"
            t_rec = time.monotonic()
            rec = procs.mrr("record", "record", *common, "--out", str(out))
            time.sleep(2.0)
            measure("`mrr record`", rec.pid, None, lambda _r: "-")
            procs.stop("record")
            wall = time.monotonic() - t_rec
            summary = [ln for ln in (procs.logdir / "record.log").read_text().splitlines() if "messages in" in ln]
            size = out.stat().st_size if out.exists() else 0
            counted = re.search(r"(\d+) messages in ([0-9.]+) s", summary[-1]) if summary else None
            rate = f", {int(counted.group(1)) / float(counted.group(2)):.0f} messages/s" if counted else ""
            rows[-1] = (*rows[-1][:3], f"{size / wall / 1e3:.0f} kB/s of MCAP written (zstd){rate}")
        finally:
            procs.stop_all()
    lines = [
        *header("Live views", "bench_views.py", args.quick),
        "Router, supervisor, two agents and `mrr sim --modules 2` (2000 samples and 2000 residuals a second), each",
        f"its own process on loopback; each view then runs alone beside them for {seconds:.0f} s, with and without a",
        "client. CPU is the view process's own (user + system) over the run; one agent's in the same run is the",
        "yardstick. The clients are the benchmark's: an HTTP reader of the dashboard's event stream (what a browser's",
        "`EventSource` receives; rendering is the browser's) and a WebSocket client of Foxglove's protocol.",
        "",
        "| view, client | CPU of the view | CPU of one agent | what the client received |",
        "|---|---|---|---|",
    ]
    lines += [f"| {what} | {100 * v:.1f} % | {100 * a:.1f} % | {got} |" for what, v, a, got in rows]
    lines.append("")
    publish(args.out, "views", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
