#!/usr/bin/env bash
# Stage S2 of the perceptive student (session 2026-12-24): the `perceptive` preset (PRIOR's policy, distilled by
# DAgger from the shipped `terrain-teacher`: B9's 10125, shipped as S2 ran) starting from S1's weights
# (training/perceptive/s1/latest.pt: a fresh optimiser, iteration 0, the teacher's actions for the first 10
# iterations). Resumable: a run folder with a checkpoint, or the committed training/perceptive/s2/latest.pt on a fresh
# machine, is continued with --resume.
exec "$(dirname "$0")/../../stage.sh" --init-when-fresh training/perceptive/s1/latest.pt perceptive perceptive-s2 3000 \
  training/perceptive/s2/latest.pt -- --resume
