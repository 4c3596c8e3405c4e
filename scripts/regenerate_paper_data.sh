#!/usr/bin/env bash
# Regenerates the shipped calibration (configs/detectors/paper.yaml) and the bundled
# example log (examples/two_link_ramp_fault.csv.gz) from prescribed-motion logs of the
# paper's two-link robot. Run from the repository root with `mrr` on PATH.
# (The closed-loop simulator of sim_bus will replace the prescribed motion here.)
set -euo pipefail
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
noise=(--velocity-noise 0.001 --torque-noise 0.001)
for seed in 1 2; do
  mrr synth --out "$work/fault_free_$seed.csv" --duration 60 --seed "$seed" "${noise[@]}"
done
# the paper's +-30 % initial estimates, both signs, on both fault-free logs
mrr calibrate --quiet \
  --samples "$work/fault_free_1.csv" --samples "$work/fault_free_2.csv" \
  --detector configs/detectors/paper_settings.yaml \
  --initial-scale 1.3,0.7,1.3,0.7 --initial-scale 0.7,1.3,0.7,1.3 \
  --out configs/detectors/paper.yaml
# strip the temporary paths from the provenance so the file is reproducible
sed -i "s#$work/##g" configs/detectors/paper.yaml
# the example: a ramp actuator fault of 1 Nm/s on joint 1 at t = 29 s (paper Section IV)
mrr synth --out examples/two_link_ramp_fault.csv.gz --duration 32 --seed 7 "${noise[@]}" --fault ramp:1:29:1.0
