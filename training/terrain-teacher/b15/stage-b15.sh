#!/usr/bin/env bash
# Stage B15 of the terrain teacher (session 2026-12-24, the fourth): B10's latest checkpoint (13475, its optimiser
# and curriculum levels; B10's settings) resumed with each action's std bounded at 0.25 (learner.max_action_std).
# B10's std had grown to 0.18-0.38 a joint and 0.66 / 0.64 at the ankle rolls; acting with it (mean + N(0, std)),
# its successor fell on 10 of 20 level-4 pyramids against 1 of 20 on the mean (std 0.2 everywhere: 4 of 20), so the
# curriculum held the pyramids at levels 3.4-4.6 while the other types sat at 6-7: it never trained at level 5.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b15 20000 \
  training/terrain-teacher/b15/latest.pt training/terrain-teacher/b10/latest.pt -- --resume \
  --set learner.max_action_std=0.25
