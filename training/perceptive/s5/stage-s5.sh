#!/usr/bin/env bash
# Stage S5 of the perceptive student (session 2026-12-24, the fifth): S4's 1150 (S3's 825 + 325 DAgger iterations
# from B10) distilled further from the B19 teacher (shipped as terrain-teacher: level 5 0.84 / 0.93 / 0.99 / 1.0).
# The perceptive preset pins B10's settings for the shipped S3; this stage runs under the teacher's (the pins off).
exec "$(dirname "$0")/../../stage.sh" perceptive perceptive-s5 4000 \
  training/perceptive/s5/latest.pt training/perceptive/s4/latest.pt -- --resume \
  --set learner.max_action_std=0.25 \
  --set rewards.terms.track_lin_vel_xy.params.bearing_weight=1 \
  --set rewards.terms.track_ang_vel_z.params.bearing_weight=1
