#!/usr/bin/env bash
# Stage B24 of the terrain teacher (2026-12-25, the fifth session): the shipped B19 15000 resumed as B19 itself
# ran, with nothing changed but what a resumption had done to it: the episodes staggered (learner.stagger_episodes)
# and Adam's moments warmed (b22/warm-optimizer.py). B19 ran 850 iterations from its last resumption to 15000, so
# its envs' episodes had drifted apart (each fall moves one); every resumption (B20-B22) put them back in step.
# Result (stopped at 15865): level-5 pyramids / inverted stairs (seeds 0-3, 80 episodes) 0.80 (pyramid-only env) at
# 15050, 0.85 at 15100, 0.79 / 0.89 at 15200, 0.73 / 0.89 at 15400, 0.78 / 0.94 at 15600, 0.64 / 0.84 at 15750: no
# better than the shipped 15000 (0.84 / 0.93). Not kept.
exec "$(dirname "$0")/../../stage.sh" --convert training/terrain-teacher/b22/warm-optimizer.py \
  terrain-teacher terrain-teacher-b24 20000 \
  training/terrain-teacher/b24/latest.pt prior_common/policies/terrain-teacher.pt -- --resume \
  --set learner.stagger_episodes=true
