#!/usr/bin/env bash
# Stage S2 of the perceptive student (session 2026-12-24): the `perceptive` preset (PRIOR's policy, distilled by
# DAgger from the shipped `terrain-teacher`, now B8) starting from S1's weights (training/perceptive/s1/latest.pt:
# a fresh optimiser, iteration 0, the teacher's actions for the first 10 iterations). Resumable: a run folder with
# a checkpoint, or the committed training/perceptive/s2/latest.pt on a fresh machine, is continued with --resume.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
run=runs/perceptive-s2
mkdir -p $run/checkpoints
if [ ! -f $run/checkpoints/latest.pt ] && [ -f training/perceptive/s2/latest.pt ]; then
  cp training/perceptive/s2/latest.pt $run/checkpoints/latest.pt
fi
if [ -f $run/checkpoints/latest.pt ]; then start=(--resume); else start=(--init training/perceptive/s1/latest.pt); fi
.venv/bin/python -m prior_cli train --preset perceptive --out $run --iterations 3000 "${start[@]}" \
  >> $run.log 2>&1
