# `training/stage.sh --convert` for stage B22 (stage-b22.sh): the shipped teacher (B19's 15000, kept without its
# optimiser) given the Adam second moments of B19's own 15725 (b19/latest.pt, same lineage, 725 iterations on).
# A fresh Adam's first steps move every weight by about the learning rate, whatever its gradient's noise: B20 and
# B21, resumed from the shipped checkpoint that way, lost a tenth to a half of the level-5 pyramid success within
# 50-200 iterations. The first moments are zeroed (B19's momentum points where 15725 was heading), the steps kept
# (so Adam's bias correction stays off and the first updates are as small as the gradients make them).
# Usage: .venv/bin/python training/terrain-teacher/b22/warm-optimizer.py SOURCE DEST (from the repository root).
import sys

import torch

from services.learner.serving.checkpoint import load_checkpoint

ckpt = load_checkpoint(sys.argv[1])
donor = load_checkpoint("training/terrain-teacher/b19/latest.pt")["optimizer_state_dict"]
for state in donor["state"].values():
    state["exp_avg"].zero_()
ckpt["optimizer_state_dict"] = donor
torch.save(ckpt, sys.argv[2])
