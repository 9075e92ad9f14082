#!/usr/bin/env bash
# Stage B10 of the terrain teacher (session 2026-12-24, the second): B9's latest checkpoint (its optimiser and
# curriculum levels) resumed with the yaw term gated by the velocity tracking (track_ang_vel_z lin_gate_sigma 0.1).
# `prior eval --by-outcome` of B9's 10950 on level-5 pyramids: 18 of 20 episodes stood at the top and earned 0.0348
# per step (the yaw term 0.0280 of it, in full), the one that descended 0.0301 (yaw 0.0163, lin 0.0350, and
# foot_edge, stumble, joint_acc, joint_deviation and orientation -0.021 between them): standing paid more.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
mkdir -p runs/terrain-teacher-b10/checkpoints
start=training/terrain-teacher/b10/latest.pt
[ -f "$start" ] || start=training/terrain-teacher/b9/latest.pt
[ -f runs/terrain-teacher-b10/checkpoints/latest.pt ] || cp "$start" runs/terrain-teacher-b10/checkpoints/latest.pt
.venv/bin/python -m prior_cli train --preset terrain-teacher --out runs/terrain-teacher-b10 --iterations 20000 --resume \
  --set rewards.terms.track_ang_vel_z.params.lin_gate_sigma=0.1 \
  >> runs/terrain-teacher-b10.log 2>&1
