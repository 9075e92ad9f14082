#!/usr/bin/env bash
# Stage B5 of the terrain teacher (session 2026-12-21 b), resumed from B4's iteration 975 in steps, each a stop
# and `--resume` with the preset as it was at that commit:
#   976-1100  swing_height lookahead 0.15 m (clearance over the step ahead), 35 % inverted stairs (fcb5846)
#   1101-     the paper's gait-aware weights (15f4a36)
#   1426-     issue 18's cheaper update: 3 epochs x 2 mini-batches, precision auto (bf16 on AVX512-BF16)
#   1801-     forward commands only (725c679)
# Levels restart uniform in [0, 2] at every resumption.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b5 6000 \
  training/terrain-teacher/b4/latest.pt -- --resume \
  --set learner.learning_rate=0.0001 --set learner.entropy_coef=0.002 --set learner.desired_kl=0.01 \
  --set learner.precision=auto --set learner.num_learning_epochs=3 --set learner.num_mini_batches=2 \
  --set terrain.max_init_level=2
