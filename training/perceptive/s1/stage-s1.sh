#!/usr/bin/env bash
# Stage S1 of the perceptive student (session 2026-12-21 c): the `perceptive` preset as it is — PRIOR's
# policy (H1 = 10 proprio history, the 2-frame 30 Hz depth stack -> GRU estimator -> MLP) distilled by DAgger
# from the shipped `terrain-teacher` (the teacher's actions drive the env for the first 10 iterations, then
# the student's own). From scratch; resumable (`--resume`, the checkpoint keeps the curriculum's levels).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
mkdir -p runs/perceptive-s1/checkpoints
if [ ! -f runs/perceptive-s1/checkpoints/latest.pt ] && [ -f training/perceptive/s1/latest.pt ]; then
  cp training/perceptive/s1/latest.pt runs/perceptive-s1/checkpoints/latest.pt
fi
.venv/bin/python -m prior_cli train --preset perceptive --out runs/perceptive-s1 --iterations 3000 --resume \
  >> runs/perceptive-s1.log 2>&1
