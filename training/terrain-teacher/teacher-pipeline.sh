#!/usr/bin/env bash
# The terrain teacher in two stages (see the README): A) DAgger from the shipped flat-blind walker on the
# teacher's env, B) PPO on the terrain curriculum from A's weights.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD"
PY=.venv/bin/python
$PY -m prior_cli train --preset terrain-teacher --out runs/terrain-teacher-warmstart --iterations 250 --resume \
  --set learner.algorithm=distillation --set learner.distillation.teacher=flat-blind \
  --set learner.distillation.teacher_action_iterations=10 --set learner.distillation.num_learning_epochs=5 >> runs/terrain-teacher-warmstart.log 2>&1
$PY -m prior_cli train --preset terrain-teacher --out runs/terrain-teacher --init runs/terrain-teacher-warmstart \
  --iterations 6000 --resume > runs/terrain-teacher.log 2>&1
