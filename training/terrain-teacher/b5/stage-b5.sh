#!/usr/bin/env bash
# Stage B5 of the terrain teacher (session 2026-12-21 b): B4's iteration 975 resumed with the preset's
# swing_height lookahead (clearance over the step ahead, 0.15 m) and 35 % inverted stairs, levels from [0, 2];
# from iteration 1101 (stopped and resumed) also the paper's gait-aware weights (commit 15f4a36).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
mkdir -p runs/terrain-teacher-b5/checkpoints
[ -f runs/terrain-teacher-b5/checkpoints/latest.pt ] || cp training/terrain-teacher/b4/latest.pt runs/terrain-teacher-b5/checkpoints/latest.pt
.venv/bin/python -m prior_cli train --preset terrain-teacher --out runs/terrain-teacher-b5 --iterations 6000 --resume \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.002 --set learner.desired_kl=0.01 \
  --set learner.precision=fp32 --set terrain.max_init_level=2 \
  >> runs/terrain-teacher-b5.log 2>&1
