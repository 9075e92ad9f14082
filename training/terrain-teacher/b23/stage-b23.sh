#!/usr/bin/env bash
# Stage B23 of the terrain teacher (2026-12-25, the fifth session): B22 (the shipped B19 15000, warmed Adam
# moments, termination -200) with its envs' episodes staggered (learner.stagger_episodes).
# Every run and resumption of the lineage started all 384 episodes at once, and since ~90 % of them time out they
# stayed in step: each 24-step rollout held one half second of episode time (every env just spawned, every env at
# its 10 s command change, ...) rather than a spread of them. B21 and B22, resumed from the shipped checkpoint that
# way, both fell from 0.86 to 0.73 on level-5 pyramids within 50 iterations.
# Result (stopped at 15555): level-5 pyramids (seeds 0-3, 80 episodes, pyramid-only env) 0.81 at 15050, 0.63 at
# 15250, 0.16 at 15500 with 0.70 of them stalls: at -200 a fall costs more than standing at the top forgoes.
# Not kept. B22 at 15200: 0.78 (falls 0.05-0.3 a seed).
exec "$(dirname "$0")/../../stage.sh" --convert training/terrain-teacher/b22/warm-optimizer.py \
  terrain-teacher terrain-teacher-b23 20000 \
  training/terrain-teacher/b23/latest.pt prior_common/policies/terrain-teacher.pt -- --resume \
  --set rewards.terms.termination.weight=-200 --set learner.stagger_episodes=true
