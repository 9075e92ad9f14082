#!/usr/bin/env bash
# Stage B12 of the terrain teacher (session 2026-12-24, the third): B11's latest checkpoint (14500) with its action
# noise cut and the entropy bonus lowered. On level-4 pyramids B11's 14375 acting on its mean fell in 1 of 20
# episodes (stalled in 10); acting as in training, mean + N(0, 0.33), it fell in 10 of 20 — the noise, not the
# policy, is what demotes pyramid envs (training level 3.4-4.2 while the mean action crosses level 5 half the time).
# Its per-joint std was 0.18-0.37, 0.67 at both ankle rolls (entropy 0.005 had raised the mean from 0.25 to 0.33):
# now 0.6 x that, at most 0.25, with entropy 0.002. B11's proportions stay (pyramid stairs 0.4).
exec "$(dirname "$0")/../../stage.sh" --convert training/terrain-teacher/b12/convert-start.py \
  terrain-teacher terrain-teacher-b12 20000 \
  training/terrain-teacher/b12/latest.pt \
  runs/terrain-teacher-b11/checkpoints/latest.pt \
  training/terrain-teacher/b11/latest.pt \
  -- --resume \
  --set terrain.proportions.pyramid_stairs=0.4 --set terrain.proportions.inverted_stairs=0.3 \
  --set terrain.proportions.boxes=0.15 --set learner.entropy_coef=0.002
