#!/usr/bin/env bash
# Stage P1 of the perceptive student (issue 16's point 3, session 2026-12-24, the third): PPO with the paper's
# objective (the clipped surrogate, the value loss, the estimator's v̂ / m̂ / ô_{t+1} terms) from the distilled
# student, the shipped `perceptive` (S3's 750: its actor, estimator, the critic fitted during distillation and its
# curriculum levels), under the `perceptive` preset with learner.algorithm=ppo: the teacher's PPO settings
# (lr 1e-4, entropy 0.005, 3 x 2 update), no teacher. The checkpoint's distillation learning rate (5e-4) is set to
# PPO's 1e-4 before resuming, as the teacher's stages started (KL 0.77 at 1e-3). Resumable: a run folder with a
# checkpoint, or the committed training/perceptive/p1/latest.pt on a fresh machine, is continued.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
run=runs/perceptive-p1
mkdir -p $run/checkpoints
if [ ! -f $run/checkpoints/latest.pt ]; then
  if [ -f training/perceptive/p1/latest.pt ]; then cp training/perceptive/p1/latest.pt $run/checkpoints/latest.pt
  else
    .venv/bin/python - "$run/checkpoints/latest.pt" <<'PY'
import sys, torch
from services.learner.serving.checkpoint import load_checkpoint
ckpt = load_checkpoint("prior_common/policies/perceptive.pt")
ckpt = {k: v for k, v in ckpt.items() if k not in ("teacher_state_dict", "averaged_from")}
ckpt["learning_rate"] = 1e-4
torch.save(ckpt, sys.argv[1])
PY
  fi
fi
.venv/bin/python -m prior_cli train --preset perceptive --set learner.algorithm=ppo --out $run --iterations 3000 \
  --resume >> $run.log 2>&1
