# `training/stage.sh --convert` for stage P1 (stage-p1.sh): the shipped `perceptive` made a PPO start, without the
# teacher's weights or the weight average's record and with PPO's learning rate.
# Usage: .venv/bin/python training/perceptive/p1/convert-start.py SOURCE DEST (from the repository root).
import sys, torch
from services.learner.serving.checkpoint import load_checkpoint
ckpt = load_checkpoint(sys.argv[1])
ckpt = {k: v for k, v in ckpt.items() if k not in ("teacher_state_dict", "averaged_from")}
ckpt["learning_rate"] = 1e-4
torch.save(ckpt, sys.argv[2])
