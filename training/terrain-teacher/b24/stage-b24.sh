#!/usr/bin/env bash
# Stage B24 of the terrain teacher (2026-12-25, the fifth session): the shipped B19 15000 resumed as B19 itself
# ran, with nothing changed but what a resumption had done to it: the episodes staggered (learner.stagger_episodes)
# and Adam's moments warmed (b22/warm-optimizer.py). B19 ran 850 iterations from its last resumption to 15000, so
# its envs' episodes had drifted apart (each fall moves one); every resumption (B20-B22) put them back in step.
exec "$(dirname "$0")/../../stage.sh" --convert training/terrain-teacher/b22/warm-optimizer.py \
  terrain-teacher terrain-teacher-b24 20000 \
  training/terrain-teacher/b24/latest.pt prior_common/policies/terrain-teacher.pt -- --resume \
  --set learner.stagger_episodes=true
