#!/usr/bin/env bash
# Stage S8 of the perceptive student (session 2026-12-25, the second): the shipped S5 1400 distilled further from
# the B19 teacher with twice the pyramid-stairs tiles (proportion 0.4 of 1.05, from 0.2 of 0.85). S5 1400's level-5
# pyramids were 0.74 over seeds 0-3 against the teacher's 0.84 (its other types within 5 points), every failure a
# fall on a descent: DAgger labels only the states the student reaches, so more pyramid descents are more of the
# labels it lacks. A fresh Adam (the shipped checkpoint has none) at S5's learning rate.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
run=runs/perceptive-s8
mkdir -p $run/checkpoints
start=training/perceptive/s8/latest.pt
[ -f "$start" ] || start=prior_common/policies/perceptive.pt
[ -f $run/checkpoints/latest.pt ] || cp "$start" $run/checkpoints/latest.pt
.venv/bin/python -m prior_cli train --preset perceptive --out $run --iterations 4000 --resume \
  --set terrain.proportions.pyramid_stairs=0.4 \
  >> $run.log 2>&1
