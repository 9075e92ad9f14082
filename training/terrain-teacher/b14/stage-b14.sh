#!/usr/bin/env bash
# Stage B14 of the terrain teacher (session 2026-12-24, the third): B10's latest checkpoint (13475, its optimiser and
# curriculum levels; B10's settings) resumed without the base_height term (weight 0), as Isaac Lab's H1 and G1
# rough-terrain configs have it. B13 measured the base above the height scan's mean instead of the point under it:
# in 625 iterations inverted stairs went to 1.0 at level 5 and pyramid stairs to 0.07 (falls 0.63; training level
# 4.2 -> 3.1) — the window's mean drops as the base nears a descent (it sees the steps below), so the term asks for
# a crouch with the feet still on the platform: the point's bias spread over the approach, not removed.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b14 20000 \
  training/terrain-teacher/b14/latest.pt training/terrain-teacher/b10/latest.pt -- --resume \
  --set rewards.terms.base_height.weight=0
