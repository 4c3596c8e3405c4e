#!/usr/bin/env bash
# Regenerates the bundled example log (examples/two_link_ramp_fault.csv.gz: the paper's ramp fault on joint 1
# at t = 29 s, from a closed-loop simulation). The shipped detector files (configs/detectors/paper.yaml and the
# others) come from the evaluation study: scripts/ship_detectors.sh.
# Run from the repository root with `mrr` on PATH (./run demo installs it into .venv).
set -euo pipefail
mrr simulate --quiet --scenario configs/scenarios/paper_ramp_joint1.yaml --out examples/two_link_ramp_fault.csv.gz
