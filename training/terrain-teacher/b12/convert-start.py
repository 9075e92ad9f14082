# `training/stage.sh --convert` for stage B12 (stage-b12.sh): B11's checkpoint with its action noise cut to
# 0.6 x its std, at most 0.25.
# Usage: .venv/bin/python training/terrain-teacher/b12/convert-start.py SOURCE DEST (from the repository root).
import sys, torch
from services.learner.serving.checkpoint import load_checkpoint
ckpt = load_checkpoint(sys.argv[1])
std = ckpt["actor_state_dict"]["distribution.std_param"]
ckpt["actor_state_dict"]["distribution.std_param"] = torch.clamp(0.6 * std, max=0.25)
torch.save(ckpt, sys.argv[2])
