#!/usr/bin/env bash
# Stage B13 of the terrain teacher (session 2026-12-24, the third): B10's latest checkpoint (13475, its optimiser and
# curriculum levels; B10's settings and proportions) resumed with base_height measured above the mean of the height
# scan (rewards.terms.base_height.params.scan_weight 1, legged_gym's reference) instead of the point under the base.
# A per-step trace of the shipped teacher (B10's 12500) on level-5 pyramids: 3 of its 4 falls were backwards, slowly
# (pitch growing over 0.5 s, both soles toes-up on the tread), each right after the base passed a nosing, where the
# point under it drops by the riser (base height 0.70 -> 0.85 in one step) and (h - 0.64)^2 at weight -10 asks for a
# 20 cm crouch with the feet still on the step above. B11 (pyramid stairs 0.4 of the envs) and B12 (its action noise
# cut) are not continued: both fell back on the level-5 stairs (B12's 14875: pyramid 0.30, inverted 0.47).
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b13 20000 \
  training/terrain-teacher/b13/latest.pt training/terrain-teacher/b10/latest.pt -- --resume \
  --set rewards.terms.base_height.params.scan_weight=1
