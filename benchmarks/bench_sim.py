"""Benchmarks of the simulated plant and of `mrr reproduce` (not a test: targets are reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_sim.py``). Updates its section of
``docs/benchmarks.md``: simulated seconds per wall second for the paper's two-link robot
and for an 8-module chain, and the wall time of `mrr reproduce` as a user runs it.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish, verdict  # noqa: E402
from mrr_contract.config import RobotConfig, load_robot_config  # noqa: E402
from mrr_contract.scenario import ScenarioConfig  # noqa: E402
from sim_bus.simulate import simulate  # noqa: E402


def eight_module_chain() -> RobotConfig:
    """The paper's joint-1 module eight times, axes alternating z, y, x, light links."""
    base = load_robot_config().modules[0].model_dump()
    axes = ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    modules = []
    for i in range(8):
        m = dict(base, id=i + 1, name=f"module {i + 1}", joint_axis=axes[i % 3])
        m["link"] = {
            "mass": 0.3,
            "com": [0.05, 0.0, 0.02],
            "inertia": [1e-3, 1e-3, 1e-3],
            "child_offset": [0.1, 0.0, 0.0],
        }
        modules.append(m)
    return RobotConfig.model_validate({"name": "eight_module_chain", "modules": modules})


def rtf(robot: RobotConfig | None, duration: float, repeats: int) -> tuple[float, int]:
    rates, substeps = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(ScenarioConfig(duration=duration), robot)
        rates.append(duration / (time.perf_counter() - t0))
        substeps = r.substeps
    return statistics.median(rates), substeps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    dur, reps = (5.0, 1) if args.quick else (30.0, 3)
    print("two-link ...", file=sys.stderr, flush=True)
    two, two_sub = rtf(None, dur, reps)
    print("eight modules ...", file=sys.stderr, flush=True)
    eight, eight_sub = rtf(eight_module_chain(), dur / 3, reps)
    print("mrr reproduce ...", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "mrr_cli", "reproduce", "--out", tmp, "--quiet"],
            check=True,
            cwd=ROOT,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
    lines = [
        *header("Simulated plant and `mrr reproduce`", "bench_sim.py", args.quick),
        "Closed loop at 1 kHz per module: plant (pinocchio link side, torque-sensor springs, eq (1)-(3) rotors),",
        "one controller per module, sensor noise; median of runs.",
        "",
        "| what | measured | target | |",
        "|---|---|---|---|",
        f"| two-link robot, simulated s per wall s ({two_sub} sub-steps/sample) | {two:.1f} | >= 20 | {verdict(two >= 20)} |",
        f"| 8-module chain, axes z/y/x, simulated s per wall s ({eight_sub} sub-steps/sample) | {eight:.1f} | - | |",
        f"| `mrr reproduce` (7 runs of 30.5 s, detection, figures, logs), wall time | {wall:.1f} s | < 60 s | {verdict(wall < 60)} |",
        "",
    ]
    publish(args.out, "sim", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
