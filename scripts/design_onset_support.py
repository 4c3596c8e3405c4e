"""How wide the onset intervals must be: the design behind ``module_agent.core.diagnosis.ONSET_SUPPORT`` (issue 21).

The fault runs of a finished *design* study (configs/studies/outside_design.yaml: another seed than the report's,
so the report never sees them) simulated once and diagnosed again at each deviance bound given; per fault kind,
how often the interval held the fault's own onset and how wide it was. Each bound's records go to
``OUT/onset_support_<robots>_<bound>.json`` (for scripts/design_attribution.py). One process, about 4 min per
robot and bound on this project's 2-core machine::

    mrr evaluate --study configs/studies/outside_design.yaml --out out/design
    python scripts/design_onset_support.py out/design configs/studies/outside_design.yaml \\
        --robots paper_two_link --detectors fixed_model,adaptive --bounds 3.84,15,30,50,80

It reads the study's private pieces (its batch task and its scoring), as a design tool may; the study itself
reports the coverage at the shipped bound (its report's "Onset intervals").
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import experiments.study as st
from experiments.draw import unit_of
from module_agent.core import diagnosis
from mrr_contract.config import DetectorConfig
from mrr_contract.study import load_study_config


def _tasks(folder: Path, study: Any, robots: list[str], names: list[str]) -> list[Any]:
    draw = json.loads((folder / "draw.json").read_text())["runs"]
    specs = [st.RunSpec.model_validate_json(json.dumps(r)) for r in draw]
    cal = json.loads((folder / "calibration.json").read_text())
    tasks = []
    for key in robots:
        batch = [s for s in specs if s.robot == key and s.role in ("fault", "two_faults")]
        units = {}
        for unit in {unit_of(s) for s in batch}:
            candidates = {n: DetectorConfig.model_validate_json(json.dumps(cal[unit]["configs"][n])) for n in names}
            tau_ref = {int(m): v for m, v in cal[unit]["tau_ref"].items()}
            units[unit] = st._UnitDetectors(candidates, tau_ref, str(st._robot_file(folder / "commissioning", unit)))
        for share in st._shares(batch, max(1, len(batch) // 40)):
            mine = {u: units[u] for u in {unit_of(s) for s in share}}
            tasks.append(st._BatchTask(key, study.robots[key].robot, share, study, mine))
    return tasks


def _coverage(records: list[dict[str, Any]]) -> dict[str, list[tuple[bool, float]]]:
    out: dict[str, list[tuple[bool, float]]] = collections.defaultdict(list)
    for r in records:
        if r.get("diverged") or r["fault"] is None or (r.get("effect") is not None and r["effect"] <= 1e-6):
            continue
        for det in r["detectors"].values():
            diag = det.get("diagnosis") or {}
            for f in [r["fault"], *([r["second"]] if r.get("second") else [])]:
                m = diag.get(str(f["module"]))
                if m and m.get("onset_covered") is not None:
                    out[f["kind"]].append((m["onset_covered"], m["onset_width"] if m["onset_width"] else np.inf))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", type=Path, help="the finished design study's folder")
    p.add_argument("study", help="its study file")
    p.add_argument("--robots", required=True, help="comma-separated")
    p.add_argument("--detectors", required=True, help="comma-separated candidates of the study")
    p.add_argument("--bounds", required=True, help="comma-separated deviance bounds to try")
    args = p.parse_args()
    study = load_study_config(args.study)
    robots, names = args.robots.split(","), args.detectors.split(",")
    cache: dict[tuple[str, ...], Any] = {}
    simulate = st._simulated

    def simulated_once(scenarios: Any, robot: Any, key: str) -> Any:
        k = tuple(s.name for s in scenarios)
        if k not in cache:
            cache[k] = simulate(scenarios, robot, key)
        return cache[k]

    st._simulated = simulated_once  # the plant once; each bound diagnoses the same runs
    tasks = _tasks(args.folder, study, robots, names)
    for bound in (float(b) for b in args.bounds.split(",")):
        diagnosis.ONSET_SUPPORT = bound
        t0 = time.perf_counter()
        records = [r for task in tasks for r in st._evaluate(task)]
        print(f"deviance bound {bound:g} ({time.perf_counter() - t0:.0f} s):", flush=True)
        for kind, pairs in sorted(_coverage(records).items()):
            covered = np.array([c for c, _ in pairs])
            widths = np.array([w for _, w in pairs])
            print(
                f"  {kind:11s} {covered.mean():6.1%} of {covered.size:3d} held the onset; width p50 "
                f"{np.median(widths) * 1e3:7.1f} ms, p95 {np.quantile(widths, 0.95) * 1e3:7.1f} ms (inf: unbounded)",
                flush=True,
            )
        out = args.folder / f"onset_support_{'+'.join(robots)}_{bound:g}.json"
        out.write_text(json.dumps(records))


if __name__ == "__main__":
    main()
