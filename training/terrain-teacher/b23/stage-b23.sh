#!/usr/bin/env bash
# Stage B23 of the terrain teacher (2026-12-25, the fifth session): B22 (the shipped B19 15000, warmed Adam
# moments, termination -200) with its envs' episodes staggered (learner.stagger_episodes, on since this stage).
# Every run and resumption of the lineage started all 384 episodes at once, and since ~90 % of them time out they
# stayed in step: each 24-step rollout held one half second of episode time (every env just spawned, every env at
# its 10 s command change, ...) rather than a spread of them. B21 and B22, resumed from the shipped checkpoint that
# way, both fell from 0.86 to 0.73 on level-5 pyramids within 50 iterations.
exec "$(dirname "$0")/../../stage.sh" --convert training/terrain-teacher/b22/warm-optimizer.py \
  terrain-teacher terrain-teacher-b23 20000 \
  training/terrain-teacher/b23/latest.pt prior_common/policies/terrain-teacher.pt -- --resume \
  --set rewards.terms.termination.weight=-200
