#!/usr/bin/env bash
# Stage B20 of the terrain teacher (session 2026-12-25, the second): the shipped B19 15000 with pyramid stairs 0.35
# of the tiles (from 0.2). The student's S8 (the same change under DAgger) went from 0.76 to 0.90 on level-5
# pyramids over 160 episodes, past the teacher's 0.86; B11 had tried 0.4 under PPO from B10 and the pyramids' level
# fell, but B10 still stalled on them (walking along the steps paid in full), which B19's bearing term ended.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b20 20000 \
  training/terrain-teacher/b20/latest.pt prior_common/policies/terrain-teacher.pt -- --resume \
  --set terrain.proportions.pyramid_stairs=0.35
