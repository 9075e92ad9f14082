#!/usr/bin/env bash
# Stage B20 of the terrain teacher (session 2026-12-25, the second): the shipped B19 15000 with pyramid stairs 0.35
# of the tiles (from 0.2). The student's S8 (the same change under DAgger) went from 0.76 to 0.90 on level-5
# pyramids over 160 episodes, past the teacher's 0.86; B11 had tried 0.4 under PPO from B10 and the pyramids' level
# fell, but B10 still stalled on them (walking along the steps paid in full), which B19's bearing term ended.
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
run=runs/terrain-teacher-b20
mkdir -p $run/checkpoints
start=training/terrain-teacher/b20/latest.pt
[ -f "$start" ] || start=prior_common/policies/terrain-teacher.pt
[ -f $run/checkpoints/latest.pt ] || cp "$start" $run/checkpoints/latest.pt
.venv/bin/python -m prior_cli train --preset terrain-teacher --out $run --iterations 20000 --resume \
  --set terrain.proportions.pyramid_stairs=0.35 \
  >> $run.log 2>&1
