#!/usr/bin/env bash
# Stage B10 of the terrain teacher (session 2026-12-24, the second): B9's latest checkpoint (its optimiser and
# curriculum levels) resumed with the yaw term gated by the velocity tracking (track_ang_vel_z lin_gate_sigma 0.1).
# `prior eval --by-outcome` of B9's 10950 on level-5 pyramids: 18 of 20 episodes stood at the top and earned 0.0348
# per step (the yaw term 0.0280 of it, in full), the one that descended 0.0301 (yaw 0.0163, lin 0.0350, and
# foot_edge, stumble, joint_acc, joint_deviation and orientation -0.021 between them): standing paid more.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b10 20000 \
  training/terrain-teacher/b10/latest.pt training/terrain-teacher/b9/latest.pt -- --resume \
  --set rewards.terms.track_ang_vel_z.params.lin_gate_sigma=0.1
