#!/usr/bin/env bash
# Stage S7 of the perceptive student (2026-12-25): S6 continued with noise on the acting actions (DART's remedy for
# compounding errors: the teacher labels the states a perturbed student drifts into). S6's 1800 fell on 45-65 % of
# level-5 inverted pyramids at 0.5 m/s under the training's domain randomisation, on none with it off and on none
# at 0.8 m/s: it recovers less well than the teacher it imitates (action error 0.067 rms).
exec "$(dirname "$0")/../../stage.sh" perceptive perceptive-s7 4000 \
  training/perceptive/s7/latest.pt training/perceptive/s6/latest.pt -- --resume \
  --set learner.max_action_std=0.25 \
  --set rewards.terms.track_lin_vel_xy.params.bearing_weight=1 \
  --set rewards.terms.track_ang_vel_z.params.bearing_weight=1 \
  --set learner.distillation.learning_rate=1.5e-4 \
  --set learner.distillation.action_noise_std=0.1
