#!/usr/bin/env bash
# Ships the detector files from the evaluation study (docs/evaluation.md):
# - configs/detectors/<robot>.yaml for each robot of the study: the per-module detector that did best on that
#   robot's held-out runs (results.json "recommended"), calibrated on the study's calibration runs;
#   configs/detectors/paper_two_link.yaml is the default of `mrr detect` and the agents;
# - configs/detectors/paper.yaml: the paper's settings as published (paper_settings.yaml), calibrated the same
#   way (what `mrr reproduce` runs);
# - configs/detectors/paper_two_link_plus.yaml: paper_two_link.yaml for the demo's hot-pluggable chain.
# Each file's header and calibration record hold how it did on the runs it never saw.
# Run from the repository root with `mrr` on PATH (./run demo installs it into .venv). STUDY_OUT names a
# finished study's folder (default out/evaluate); without its results.json the study runs (or resumes) there
# first. A finished study is left as it is, its report included.
set -euo pipefail
out=${STUDY_OUT:-out/evaluate}
[ -f "$out/results.json" ] || mrr evaluate --quiet --out "$out" > /dev/null
python - "$out" <<'EOF'
import json, sys
from pathlib import Path

out = Path(sys.argv[1])
results = json.loads((out / "results.json").read_text())
folder = Path("configs/detectors")
for robot, best in results["recommended"].items():
    text = (out / "calibration" / f"{robot}.{best['name']}.yaml").read_text()
    verdict = "meets" if best["meets_target"] else "does NOT meet"
    note = (
        f"# Shipped for {robot} by scripts/ship_detectors.sh: the best per-module detector on its held-out runs\n"
        f"# ({verdict} the target of no false alarm and no missed fault above the smallest detectable step; ranking:\n"
        f"# {', '.join(best['ranking'])}).\n"
    )
    (folder / f"{robot}.yaml").write_text(note + text)
    print(f"configs/detectors/{robot}.yaml: {best['name']}")
paper = (out / "calibration" / "paper_two_link.paper.yaml").read_text()
(folder / "paper.yaml").write_text(
    "# The paper's settings (paper_settings.yaml, theta_hat(0) at +-30 %) calibrated by the study; shipped by\n"
    "# scripts/ship_detectors.sh. `mrr reproduce` runs it; the default detector is paper_two_link.yaml.\n" + paper
)
print("configs/detectors/paper.yaml: paper")
EOF
python - <<'EOF'
# paper_two_link_plus.yaml: the shipped paper_two_link.yaml for the hot-pluggable chain, module 3 (joint 2's
# actuator) with module 2's t_c and rho_c
from mrr_contract.config import dump_detector_config, load_detector_config

cfg = load_detector_config("configs/detectors/paper_two_link.yaml")
modules = {**cfg.modules, 3: dict(cfg.modules[2])}
plus = cfg.model_copy(update={"modules": modules, "calibration": None})
header = (
    "The shipped detector of the paper's robot (paper_two_link.yaml) for the hot-pluggable chain of\n"
    "robots/paper_two_link_plus.yaml (what `mrr demo` runs). Module 3 carries joint 2's actuator and takes module\n"
    "2's calibrated t_c and rho_c: it was not calibrated on its own (its link is lighter).\n"
    "Written by scripts/ship_detectors.sh from paper_two_link.yaml."
)
open("configs/detectors/paper_two_link_plus.yaml", "w").write(dump_detector_config(plus, header))
print("configs/detectors/paper_two_link_plus.yaml: from paper_two_link.yaml")
EOF
