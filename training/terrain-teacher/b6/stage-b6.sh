#!/usr/bin/env bash
# Stage B6 of the terrain teacher (session 2026-12-21 b): B5's iteration 2425 (training/terrain-teacher/b5/latest.pt)
# with its action noise raised back to 0.25 (B5 had let it decay to 0.13 and stood at the drop of a 7 cm step
# rather than step down) and entropy 0.005; otherwise B5's last settings. A fresh optimiser, iteration 0.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b6 6000 -- --resume \
  --init training/terrain-teacher/b5/latest.pt --init-std 0.25 \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.005 --set learner.desired_kl=0.01 \
  --set learner.precision=auto --set learner.num_learning_epochs=3 --set learner.num_mini_batches=2 \
  --set terrain.max_init_level=2
