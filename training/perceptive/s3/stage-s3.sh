#!/usr/bin/env bash
# Stage S3 of the perceptive student (session 2026-12-24, the second): S2 continued (training/perceptive/s2/latest.pt:
# its weights, iteration 375 and curriculum levels; no optimiser state was kept, so Adam restarts) under the
# `perceptive` preset as it is, DAgger from the shipped `terrain-teacher` — now B9's later checkpoint, better on
# the stairs. Resumable: a run folder with a checkpoint, or the committed training/perceptive/s3/latest.pt on a
# fresh machine, is continued with --resume.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
run=runs/perceptive-s3
mkdir -p $run/checkpoints
if [ ! -f $run/checkpoints/latest.pt ]; then
  if [ -f training/perceptive/s3/latest.pt ]; then cp training/perceptive/s3/latest.pt $run/checkpoints/latest.pt
  else cp training/perceptive/s2/latest.pt $run/checkpoints/latest.pt; fi
fi
.venv/bin/python -m prior_cli train --preset perceptive --out $run --iterations 3000 --resume >> $run.log 2>&1
