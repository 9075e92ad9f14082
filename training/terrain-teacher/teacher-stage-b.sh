#!/usr/bin/env bash
# Stage B of the terrain teacher: PPO on the terrain curriculum from the DAgger warm start (stage A,
# runs/teacher-pipeline.sh), acting with a smaller noise than the distilled checkpoint's 0.53.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD"
.venv/bin/python -m prior_cli train --preset terrain-teacher --out runs/terrain-teacher --iterations 6000 --resume \
  --init runs/terrain-teacher-warmstart --init-std 0.25 \
  --set learner.entropy_coef=0.002 --set learner.desired_kl=0.005 >> runs/terrain-teacher.log 2>&1
