#!/usr/bin/env bash
# Stage B18 of the terrain teacher (session 2026-12-24, the fourth): B16's 14500 (std bound 0.25) with the velocity
# command turned half way to the heading (heading_weight 0.5 on track_lin_vel_xy and the yaw gate; B16: 1).
# B16 ended the pyramid stalls (walking along the steps) but from 14600 on its inverted stairs fell to 0.33-0.43 at
# level 5 and their training level 6.8 -> 4.6; B17 (heading_fraction 1) stood in the pit. In the full heading frame
# a robot climbs at the heading's angle to the risers; half way, facing them square costs a third of the term.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b18 20000 \
  training/terrain-teacher/b18/latest.pt training/terrain-teacher/b16/model_014500.pt -- --resume \
  --set learner.max_action_std=0.25 \
  --set rewards.terms.track_lin_vel_xy.params.heading_weight=0.5 \
  --set rewards.terms.track_ang_vel_z.params.heading_weight=0.5
