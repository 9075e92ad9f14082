#!/usr/bin/env bash
# Stage B16 of the terrain teacher (session 2026-12-24, the fourth): B15's latest checkpoint (its std bound at 0.25
# kept) resumed with the planar velocity tracked in the heading frame (track_lin_vel_xy and the yaw term's gate,
# heading_weight 1; run as frame=heading, the parameter's first name). B15 fell less on level-5 pyramids than B10 (0.40 against 0.57-0.63) and stalled more (0.30-0.37):
# its stalled robots walk at the commanded speed along the steps, which the base-frame term pays in full.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b16 20000 \
  training/terrain-teacher/b16/latest.pt training/terrain-teacher/b15/latest.pt -- --resume \
  --set learner.max_action_std=0.25 \
  --set rewards.terms.track_lin_vel_xy.params.heading_weight=1 --set rewards.terms.track_ang_vel_z.params.heading_weight=1
