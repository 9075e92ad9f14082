#!/usr/bin/env bash
# Stage S1 of the perceptive student (session 2026-12-21 c): the `perceptive` preset as it is — PRIOR's
# policy (H1 = 10 proprio history, the 2-frame 30 Hz depth stack -> GRU estimator -> MLP) distilled by DAgger
# from the shipped `terrain-teacher` (the teacher's actions drive the env for the first 10 iterations, then
# the student's own). From scratch; resumable (`--resume`, the checkpoint keeps the curriculum's levels).
exec "$(dirname "$0")/../../stage.sh" --fresh-ok perceptive perceptive-s1 3000 \
  training/perceptive/s1/latest.pt -- --resume
