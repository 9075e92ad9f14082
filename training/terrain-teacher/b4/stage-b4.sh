#!/usr/bin/env bash
# Stage B4 of the terrain teacher (session 2026-12-21): B3's iteration 875 (mean level ~1.4) loaded at
# learner.height_scan_scale 5 (the same function; B3 had left its scan weights at their initial values),
# otherwise B3's settings; the curriculum starts with levels uniform in [0, 2].
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b4 6000 -- --init training/terrain-teacher/b3/latest.pt --init-std 0.2 \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.002 --set learner.desired_kl=0.01 \
  --set learner.precision=fp32 --set terrain.max_init_level=2
