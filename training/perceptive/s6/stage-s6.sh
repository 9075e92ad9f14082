#!/usr/bin/env bash
# Stage S6 of the perceptive student (2026-12-25): S5 continued (from the B19 teacher, the perceptive preset's pins
# off) at a third of DAgger's learning rate. At 5e-4 consecutive S5 checkpoints scattered: level-5 inverted stairs
# 0.50-0.90 a checkpoint, while the weight average of 1400-1525 read 0.65-0.90 with a lower m̂ error (Adam's step
# noise, as flat-blind's PPO checkpoints); 1.5e-4 trades speed for a student nearer the teacher's actions.
exec "$(dirname "$0")/../../stage.sh" perceptive perceptive-s6 4000 \
  training/perceptive/s6/latest.pt training/perceptive/s5/latest.pt -- --resume \
  --set learner.max_action_std=0.25 \
  --set rewards.terms.track_lin_vel_xy.params.bearing_weight=1 \
  --set rewards.terms.track_ang_vel_z.params.bearing_weight=1 \
  --set learner.distillation.learning_rate=1.5e-4
