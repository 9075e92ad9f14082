#!/usr/bin/env bash
# Stage B12 of the terrain teacher (session 2026-12-24, the third): B11's latest checkpoint (14500) with its action
# noise cut and the entropy bonus lowered. On level-4 pyramids B11's 14375 acting on its mean fell in 1 of 20
# episodes (stalled in 10); acting as in training, mean + N(0, 0.33), it fell in 10 of 20 — the noise, not the
# policy, is what demotes pyramid envs (training level 3.4-4.2 while the mean action crosses level 5 half the time).
# Its per-joint std was 0.18-0.37, 0.67 at both ankle rolls (entropy 0.005 had raised the mean from 0.25 to 0.33):
# now 0.6 x that, at most 0.25, with entropy 0.002. B11's proportions stay (pyramid stairs 0.4).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export PYTHONPATH="$PWD"
run=runs/terrain-teacher-b12
mkdir -p $run/checkpoints
if [ ! -f $run/checkpoints/latest.pt ]; then
  if [ -f training/terrain-teacher/b12/latest.pt ]; then cp training/terrain-teacher/b12/latest.pt $run/checkpoints/latest.pt
  else
    src=runs/terrain-teacher-b11/checkpoints/latest.pt
    [ -f "$src" ] || src=training/terrain-teacher/b11/latest.pt
    .venv/bin/python - "$src" "$run/checkpoints/latest.pt" <<'PY'
import sys, torch
from services.learner.serving.checkpoint import load_checkpoint
ckpt = load_checkpoint(sys.argv[1])
std = ckpt["actor_state_dict"]["distribution.std_param"]
ckpt["actor_state_dict"]["distribution.std_param"] = torch.clamp(0.6 * std, max=0.25)
torch.save(ckpt, sys.argv[2])
PY
  fi
fi
.venv/bin/python -m prior_cli train --preset terrain-teacher --out $run --iterations 20000 --resume \
  --set terrain.proportions.pyramid_stairs=0.4 --set terrain.proportions.inverted_stairs=0.3 \
  --set terrain.proportions.boxes=0.15 --set learner.entropy_coef=0.002 \
  >> $run.log 2>&1
