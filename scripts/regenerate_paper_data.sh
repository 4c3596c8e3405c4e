#!/usr/bin/env bash
# Regenerates the shipped calibration (configs/detectors/paper.yaml) from fault-free runs of the
# simulated two-link robot (several noise seeds, theta_hat(0) at +-30 %), and the bundled example
# log (examples/two_link_ramp_fault.csv.gz: the paper's ramp fault on joint 1 at t = 29 s).
# Run from the repository root with `mrr` on PATH (./run demo installs it into .venv).
set -euo pipefail
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for seed in 11 12 13; do
  mrr simulate --quiet --scenario configs/scenarios/paper_fault_free.yaml --seed "$seed" --duration 60 \
    --out "$work/fault_free_$seed.csv"
done
mrr calibrate --quiet \
  --samples "$work/fault_free_11.csv" --samples "$work/fault_free_12.csv" --samples "$work/fault_free_13.csv" \
  --detector configs/detectors/paper_settings.yaml \
  --initial-scale 1.3,0.7,1.3,0.7 --initial-scale 0.7,1.3,0.7,1.3 \
  --out configs/detectors/paper.yaml
# strip the temporary paths from the provenance so the file is reproducible
sed -i "s#$work/##g" configs/detectors/paper.yaml
mrr simulate --quiet --scenario configs/scenarios/paper_ramp_joint1.yaml --out examples/two_link_ramp_fault.csv.gz
