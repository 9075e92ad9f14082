#!/usr/bin/env bash
# Stage B7 of the terrain teacher (session 2026-12-21 c): B6's iteration 2200 (training/terrain-teacher/b6/latest.pt,
# its optimiser and curriculum levels) resumed with heading commands (commands.heading_fraction 0.8, 3ba43cf):
# B6 circled the centre platform of inverted stairs instead of climbing out. Otherwise B6's settings.
# Stopped at iteration 2700 and resumed (the same command) with track_ang_vel_z weight 2.5 in the preset: B7 still circled.
# Stopped at 3100 and resumed with foot_edge -0.5 (from -2): still circling at 3019, and climbing paid ~10 of edge penalty.
# Stopped at 3400 and resumed with terrain.stairs_platform 1.6 (from 3 m): at 3325 10 of 12 still circled the platform.
# Resumed 2026-12-21 23:42 UTC from 5250 (a fresh machine: the committed latest.pt) at fb64d7d, stopped at 5575 (mean level 3.67).
# a fresh machine continues from the committed checkpoint (b7/latest.pt); B7 itself started from B6's
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b7 8000 \
  training/terrain-teacher/b7/latest.pt training/terrain-teacher/b6/latest.pt -- --resume \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.005 --set learner.desired_kl=0.01 \
  --set learner.precision=auto --set learner.num_learning_epochs=3 --set learner.num_mini_batches=2
