#!/usr/bin/env bash
# Stage C1 of the terrain teacher (session 2026-12-25, the third): a privileged MLP with the student's proprio
# history (H1 = 10 frames instead of o_t alone; the true base velocity, the height scan and the phase as before)
# distilled by DAgger from the shipped B19 15000 on the student's tile mix (pyramid stairs 0.4). The depth student
# passed its teacher on both stairs under DAgger (S8: level-5 pyramids 0.90 against 0.86) with a history the
# one-frame teacher lacks, and the teacher's falls come from the training's perturbations (noise and randomised
# physics) together, which a history can filter and a single frame cannot. From scratch; the teacher acts for the
# first 10 iterations.
exec "$(dirname "$0")/../../stage.sh" --fresh-ok terrain-teacher terrain-teacher-c1 3000 \
  training/terrain-teacher/c1/latest.pt -- --resume \
  --set learner.algorithm=distillation --set learner.distillation.teacher=terrain-teacher \
  --set learner.distillation.teacher_action_iterations=10 --set learner.symmetry_coef=0.0 \
  --set learner.proprio_history_length=10 --set terrain.proportions.pyramid_stairs=0.4
