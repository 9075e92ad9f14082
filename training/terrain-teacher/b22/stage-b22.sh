#!/usr/bin/env bash
# Stage B22 of the terrain teacher (2026-12-25, the fifth session): the shipped B19 15000, its remaining failure
# on level-5 pyramids being falls (0.14 of 160 episodes, every one a fall: the slow backward topple past a
# nosing), with a fall costing twice as much: `termination` -200 (-100), Isaac Lab's H1 and G1 rough-terrain
# weight. It resumes with warmed Adam moments (warm-optimizer.py says why): B21, the same checkpoint resumed with a
# fresh optimiser and the std bound cut to 0.15, went 0.86 -> 0.73 on level-5 pyramids in 50 iterations and 0.34
# in 200 (stopped).
exec "$(dirname "$0")/../../stage.sh" --convert training/terrain-teacher/b22/warm-optimizer.py \
  terrain-teacher terrain-teacher-b22 20000 \
  training/terrain-teacher/b22/latest.pt prior_common/policies/terrain-teacher.pt -- --resume \
  --set rewards.terms.termination.weight=-200
