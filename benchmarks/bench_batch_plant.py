"""The batch plant (what `mrr evaluate` simulates with), compiled and in numpy, under the truth models.

Run: ``python benchmarks/bench_batch_plant.py [--quick]`` (also in ``./run bench``). Writes the ``batch-plant``
section of ``docs/benchmarks.md``: per robot and truth, simulated seconds per wall second of one process stepping
32 runs together (:func:`sim_bus.batch.simulate_batch`), with the compiled sub-steps (numba, the default path) and
with numpy and pinocchio's ``aba`` (``MRR_ENGINE=python``); and one commissioning (`mrr identify` on a 120 s
excitation of the Panda) with identification's loops compiled and not. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish  # noqa: E402
from experiments.commissioning import commission  # noqa: E402
from experiments.draw import draw_study  # noqa: E402
from mrr_contract.config import default_config_path, load_robot_config  # noqa: E402
from mrr_contract.realism import RealismConfig  # noqa: E402
from mrr_contract.scenario import PlantConfig, ScenarioConfig  # noqa: E402
from mrr_contract.study import load_study_config  # noqa: E402
from sim_bus.batch import simulate_batch  # noqa: E402

# the outside study's mix (configs/studies/outside.yaml), at mid-range values
MIX = {
    "friction": {"model": "lugre", "presliding": 5e-4, "stribeck_shape": 1.2},
    "thermal": {"start": -12.0, "warm_up": 300.0, "coulomb": 0.002},
    "ripple": {"wave_generator": 0.1, "output": 0.05},
    "actuator": {"torque_constant": 0.95},
    "torque_sensor": {"gain": 1.01, "offset": 0.001},
    "encoder": {"counts": 16384},
}
ROBOTS = ("paper_two_link", "spatial_chain_gravity", "panda")


def batch_rate(robot_name: str, realism: dict[str, object] | None, runs: int, duration: float, engine: str) -> float:
    os.environ["MRR_ENGINE"] = engine
    path = str(default_config_path(f"robots/{robot_name}.yaml"))
    robot = load_robot_config(path)
    plant = PlantConfig(realism=RealismConfig.model_validate(realism)) if realism else PlantConfig()
    scenarios = [ScenarioConfig(robot=path, duration=duration, seed=k, plant=plant) for k in range(runs)]
    simulate_batch(scenarios[:1], robot.model_copy()) if engine != "python" else None  # load numba's cache
    t0 = time.perf_counter()
    res = simulate_batch(scenarios, robot)
    wall = time.perf_counter() - t0
    assert res.engine == ("python" if engine == "python" else "compiled")
    return runs * duration / wall


def identify_seconds(engine: str, duration: float) -> float:
    """One Panda instance's `mrr identify` on a ``duration`` s excitation and as long a validation run."""
    os.environ["MRR_ENGINE"] = engine
    study = load_study_config(default_config_path("studies/outside.yaml"))
    entry = study.robots["panda"]
    assert entry.commissioning is not None
    how = entry.commissioning.model_copy(update={"duration": duration})
    study = study.model_copy(update={"robots": {"panda": entry.model_copy(update={"commissioning": how})}})
    by = {s.id: s for s in draw_study(study) if s.role in ("excitation", "validation")}
    robot = load_robot_config(entry.robot)
    t0 = time.perf_counter()
    commission(robot, [(by["panda#0/excitation"], by["panda#0/validation"])], how, study.rate)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    runs, duration = (8, 2.0) if args.quick else (32, 10.0)
    rows = []
    for name in ROBOTS:
        for truth, realism in (("in class", None), ("every truth model", MIX)):
            print(f"{name}, {truth} ...", file=sys.stderr, flush=True)
            fast = batch_rate(name, realism, runs, duration, "")
            slow = batch_rate(name, realism, runs, duration / 2, "python")
            rows.append(f"| {name} | {truth} | {fast:.1f} | {slow:.1f} | {fast / slow:.1f} |")
    excitation = 20.0 if args.quick else 120.0
    print("commissioning ...", file=sys.stderr, flush=True)
    com_fast = identify_seconds("", excitation)
    com_slow = identify_seconds("python", excitation)
    lines = [
        *header("The batch plant and commissioning", "bench_batch_plant.py", args.quick),
        f"One process, {runs} runs of {duration:g} s stepped together (the study's batches), 1 kHz, the sub-steps "
        "each robot's springs need; simulated seconds per wall second of all runs together. Compiled: the sub-step "
        "loop in numba (`sim_bus._plant_kernels`); numpy: the same arithmetic with pinocchio's `aba` per run "
        "(`MRR_ENGINE=python`, over half as long).",
        "",
        "| robot | plant truth | compiled | numpy | ratio |",
        "|---|---|---|---|---|",
        *rows,
        "",
        f"Commissioning one Panda instance (`mrr excite`'s design, {excitation:g} s of excitation and as much to "
        f"validate, 16 sub-steps; `mrr identify` on 7 modules): {com_fast:.0f} s with identification's loops compiled, "
        f"{com_slow:.0f} s in numpy.",
        "",
    ]
    publish(args.out, "batch-plant", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
