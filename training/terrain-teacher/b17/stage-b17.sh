#!/usr/bin/env bash
# Stage B17 of the terrain teacher (session 2026-12-24, the fourth): B16's 14500 (the std bound 0.25 and the
# heading-frame velocity kept) with every walking command steered to a heading (heading_fraction 1, from 0.8).
# In B16 the pyramids went to 0.70-0.93 at level 5 (stalls 0.3 -> 0) while inverted stairs fell 0.87 -> 0.33: the
# failed robots circled in the pit at the commanded speed under the evaluation's fixed yaw-rate 0 command. The
# unsteered fifth of the training commands still paid that in the base frame; with all steered, a command of
# yaw rate 0 means "on heading": straight ahead.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b17 20000 \
  training/terrain-teacher/b17/latest.pt training/terrain-teacher/b16/model_014500.pt -- --resume \
  --set learner.max_action_std=0.25 --set commands.heading_fraction=1.0 \
  --set rewards.terms.track_lin_vel_xy.params.heading_weight=1 --set rewards.terms.track_ang_vel_z.params.heading_weight=1
