#!/usr/bin/env bash
# Stage B8 of the terrain teacher (session 2026-12-24): B7's latest checkpoint (its optimiser and curriculum levels)
# resumed with track_lin_vel_xy 3.0 (2.0) and track_ang_vel_z 1.5 (2.5). A per-step trace of B7's 5575 on fixed
# pyramid tiles: it stood 0.2-0.3 m short of the first drop for the whole 20 s on every level-2 and level-4 pyramid
# (0 falls) and on 3 of 6 level-0 ones, earning the yaw term in full (standing paid ~2.7 of walking's ~4.5 per step).
# The weights are --set here, not yet in the preset, so that the shipped teacher (B7 4900) still matches its preset.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b8 20000 \
  training/terrain-teacher/b8/latest.pt training/terrain-teacher/b7/latest.pt -- --resume \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.005 --set learner.desired_kl=0.01 \
  --set learner.precision=auto --set learner.num_learning_epochs=3 --set learner.num_mini_batches=2 \
  --set rewards.terms.track_lin_vel_xy.weight=3.0 --set rewards.terms.track_ang_vel_z.weight=1.5
