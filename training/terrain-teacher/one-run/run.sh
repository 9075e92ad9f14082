#!/usr/bin/env bash
# The terrain teacher in one run, from the shipped flat-blind, with the `terrain-teacher` preset as it is now
# (every fix of stages B3-B19 in it): does the recipe reach level 5 within issue 16's 3 hours without the
# lineage's stops? Stage A: DAgger from flat-blind, 250 iterations (PPO from scratch learned to stand);
# then PPO from A's weights with the exploration noise at 0.25. Run it again to continue where it stopped
# (from runs/, else from the checkpoint kept here).
# Measured (2026-12-25, fourth session): no. At its 3 hours alone (iteration 4950, 47.9 M env steps) the mean
# level was 2.60 and level-5 success 0.00 / 0.02 / 0.41 / 0.99 (training/terrain-teacher/README.md, one-run).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
a=runs/terrain-teacher-1run-a
b=runs/terrain-teacher-1run
kept=training/terrain-teacher/one-run/latest.pt
mkdir -p $b/checkpoints
[ -f $b/checkpoints/latest.pt ] || [ ! -f $kept ] || cp $kept $b/checkpoints/latest.pt
if [ -f $b/checkpoints/latest.pt ]; then
  exec .venv/bin/python -m prior_cli train --preset terrain-teacher --out $b --iterations 20000 --resume >> $b.log 2>&1
fi
.venv/bin/python -m prior_cli train --preset terrain-teacher --out $a --iterations 250 \
  --set learner.algorithm=distillation --set learner.distillation.teacher=flat-blind \
  --set learner.distillation.teacher_action_iterations=10 --set learner.distillation.num_learning_epochs=5 \
  >> $a.log 2>&1
.venv/bin/python -m prior_cli train --preset terrain-teacher --out $b --iterations 20000 \
  --init $a --init-std 0.25 >> $b.log 2>&1
