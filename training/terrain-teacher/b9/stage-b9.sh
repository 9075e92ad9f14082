#!/usr/bin/env bash
# Stage B9 of the terrain teacher (session 2026-12-24): B8's latest checkpoint (its optimiser and curriculum levels)
# resumed with lin_vel_z 0 (from -1; Isaac Lab's H1/G1 rough-terrain configs have it at 0), B8's weights otherwise.
# A per-term trace of B8's 8875 on level-3/4 pyramids: the episodes that descended earned 0.033 per step, those that
# stood at the top 0.039 — descending paid lin_vel_z (-0.0025 per step: the base has to move down), foot_edge,
# stumble, double_air and the falls' termination, and standing kept the yaw term in full.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b9 20000 \
  training/terrain-teacher/b9/latest.pt training/terrain-teacher/b8/latest.pt -- --resume \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.005 --set learner.desired_kl=0.01 \
  --set learner.precision=auto --set learner.num_learning_epochs=3 --set learner.num_mini_batches=2 \
  --set rewards.terms.track_lin_vel_xy.weight=3.0 --set rewards.terms.track_ang_vel_z.weight=1.5 \
  --set rewards.terms.lin_vel_z.weight=0.0
