#!/usr/bin/env bash
# Stage P1 of the perceptive student (issue 16's point 3, session 2026-12-24, the third): PPO with the paper's
# objective (the clipped surrogate, the value loss, the estimator's v̂ / m̂ / ô_{t+1} terms) from the distilled
# student, the shipped `perceptive` (S3's 750: its actor, estimator, the critic fitted during distillation and its
# curriculum levels), under the `perceptive` preset with learner.algorithm=ppo: the teacher's PPO settings
# (lr 1e-4, entropy 0.005, 3 x 2 update), no teacher. The checkpoint's distillation learning rate (5e-4) is set to
# PPO's 1e-4 before resuming, as the teacher's stages started (KL 0.77 at 1e-3). Resumable: a run folder with a
# checkpoint, or the committed training/perceptive/p1/latest.pt on a fresh machine, is continued.
exec "$(dirname "$0")/../../stage.sh" --convert training/perceptive/p1/convert-start.py perceptive perceptive-p1 3000 \
  training/perceptive/p1/latest.pt prior_common/policies/perceptive.pt -- --set learner.algorithm=ppo --resume
