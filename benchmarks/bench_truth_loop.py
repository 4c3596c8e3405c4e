"""The closed loop under each of the plant's truth models: does it stay sane, and at what cost to tracking.

Run: ``python benchmarks/bench_truth_loop.py [--quick]`` (also in ``./run bench``). Writes the ``loop`` section of
``docs/realism.md``: per robot and truth model, the largest tracking error ``|q - q_d|`` and the largest torque
sensor load ``|tau_s|`` against the in-class run's, over the default motion, with the controller as the
scenario has it (the paper's gains; ``load_feedforward`` where said).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import write_section  # noqa: E402
from mrr_contract.config import default_config_path, load_robot_config  # noqa: E402
from mrr_contract.realism import RealismConfig  # noqa: E402
from mrr_contract.scenario import ControllerConfig, PlantConfig, ScenarioConfig  # noqa: E402
from sim_bus.simulate import simulate  # noqa: E402

CONDITIONS: dict[str, dict[str, Any]] = {
    "in class": {},
    "LuGre, presliding 2e-4 rad, delta 1": {"friction": {"model": "lugre", "presliding": 2e-4, "stribeck_shape": 1.0}},
    "LuGre, presliding 1e-3 rad": {"friction": {"model": "lugre", "presliding": 1e-3, "stribeck_shape": 1.0}},
    "viscous +49 % (cold start, 60 s)": {"thermal": {"start": -25.0, "warm_up": 60.0, "coulomb": 0.0}},
    "viscous -33 % (warm)": {"thermal": {"start": 25.0, "operating": 25.0, "coulomb": 0.0}},
    "Coulomb +5 % (cold start)": {"thermal": {"start": -3.0, "warm_up": 60.0, "viscous": 0.0}},
    "Coulomb +10 % (cold start)": {"thermal": {"start": -6.0, "warm_up": 60.0, "viscous": 0.0}},
    "viscous and Coulomb +49 % (cold start)": {"thermal": {"start": -25.0, "warm_up": 60.0}},
    "viscous and Coulomb -33 % (warm)": {"thermal": {"start": 25.0, "operating": 25.0}},
    "ripple 0.2 + 0.1 Fc": {"ripple": {"wave_generator": 0.2, "output": 0.1}},
    "torque constant 0.9": {"actuator": {"torque_constant": 0.9}},
    "torque constant 1.1": {"actuator": {"torque_constant": 1.1}},
    "sensor gain 1.02, offset 10 mNm": {"torque_sensor": {"gain": 1.02, "offset": 0.01}},
    "encoder 2^14 counts": {"encoder": {"counts": 16384}},
    "jitter 20 us, 1 % lost": {"timing": {"jitter": 2e-5, "drop": 0.01}},
}
ROBOTS = {"paper_two_link": 30.0, "panda": 10.0}
CONTROLLERS = {"paper's law": ControllerConfig(), "load_feedforward 0.85": ControllerConfig(load_feedforward=0.85)}


def run(
    robot_name: str, duration: float, realism: dict[str, Any], ctrl: ControllerConfig
) -> tuple[float, float] | None:
    path = str(default_config_path(f"robots/{robot_name}.yaml"))
    sc = ScenarioConfig(
        robot=path,
        duration=duration,
        seed=3,
        controller=ctrl,
        plant=PlantConfig(realism=RealismConfig.model_validate(realism) if realism else None),
    )
    try:
        res = simulate(sc, load_robot_config(path))
    except Exception:  # a diverged plant is a row of its own
        return None
    return float(np.abs(res.q_link - res.q_des).max()), float(np.abs(res.tau_s).max())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs")
    ap.add_argument("--out", default=str(ROOT / "docs" / "realism.md"))
    args = ap.parse_args()
    lines = [
        f"Measured by `python benchmarks/bench_truth_loop.py{' --quick' if args.quick else ''}` "
        f"({time.strftime('%Y-%m-%d')}): the default motion, seed 3; the largest |q - q_d| [mrad] and the largest",
        "|tau_s| as a multiple of the in-class run's, over every joint.",
        "",
        "| truth | " + " | ".join(f"{r} ({c})" for r in ROBOTS for c in CONTROLLERS) + " |",
        "|---|" + "---|" * (len(ROBOTS) * len(CONTROLLERS)),
    ]
    ref: dict[tuple[str, str], float] = {}
    for name, realism in CONDITIONS.items():
        cells = []
        for robot_name, duration in ROBOTS.items():
            for cname, ctrl in CONTROLLERS.items():
                got = run(robot_name, duration / (5.0 if args.quick else 1.0), realism, ctrl)
                if got is None:
                    cells.append("diverged")
                    continue
                err, load = got
                if not realism:
                    ref[(robot_name, cname)] = load
                cells.append(f"{1e3 * err:.1f} mrad, {load / ref[(robot_name, cname)]:.2f} x")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        print(lines[-1], file=sys.stderr, flush=True)
    write_section(Path(args.out), "loop", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
