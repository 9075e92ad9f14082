#!/usr/bin/env bash
# Stage B3 of the terrain teacher: PPO from the DAgger warm start (stage A) again, with the curriculum fix
# (29f35df) and a fresh optimiser at 1e-4 (B started at the config's 1e-3: its first update's KL was 0.77).
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b3 6000 -- --init training/terrain-teacher/warmstart/latest.pt --init-std 0.25 \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.002 --set learner.desired_kl=0.01
