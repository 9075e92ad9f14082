#!/usr/bin/env bash
# Stage B11 of the terrain teacher (session 2026-12-24, the third): B10's latest checkpoint (13475, its optimiser and
# curriculum levels) resumed with twice the envs on pyramid stairs. B10's training levels per type at 12500: pyramid
# stairs 3.8, inverted stairs 6.6, boxes 5.8, plane 6.0 — descending is the skill the curriculum holds back (level-5
# pyramid success 0.55, every failure a fall on a 15 cm descent), and it had a fifth of the envs. Now pyramid 0.4,
# inverted 0.3, boxes 0.15, plane 0.1 (normalised: 42 / 32 / 16 / 11 %, from 24 / 41 / 24 / 12 %); a type whose
# env count changed draws its envs' levels from the saved ones (TerrainCurriculum.restore_levels).
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b11 20000 \
  training/terrain-teacher/b11/latest.pt training/terrain-teacher/b10/latest.pt -- --resume \
  --set terrain.proportions.pyramid_stairs=0.4 --set terrain.proportions.inverted_stairs=0.3 \
  --set terrain.proportions.boxes=0.15
