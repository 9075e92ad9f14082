#!/usr/bin/env bash
# Stage B19 of the terrain teacher (session 2026-12-24, the fourth): B15's latest (14150, std bound 0.25) with the
# velocity command taken along the way the base has come from its start (bearing_weight 1 on track_lin_vel_xy and
# the yaw gate; no heading frame). B16-B18 tracked it along the target heading: the pyramid stalls (walking along
# the steps) ended, but the robots then had to climb out of the pits at the heading's angle to the risers, and
# inverted stairs fell to 0.3-0.5 at level 5 (circling or standing in the pit). Away-from-the-start lets a robot
# meet the risers square and still pays nothing for walking along them or in circles.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b19 20000 \
  training/terrain-teacher/b19/latest.pt training/terrain-teacher/b15/latest.pt -- --resume \
  --set learner.max_action_std=0.25 \
  --set rewards.terms.track_lin_vel_xy.params.bearing_weight=1 \
  --set rewards.terms.track_ang_vel_z.params.bearing_weight=1
