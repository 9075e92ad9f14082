#!/usr/bin/env bash
# Stage S4 of the perceptive student (session 2026-12-24, the third): S3 continued (training/perceptive/s3/latest.pt:
# its weights, iteration 825 and curriculum levels; no optimiser state was kept, so Adam restarts) under the
# `perceptive` preset as it is now, DAgger from the shipped `terrain-teacher`, B10's 12500 (B12, pyramid stairs at 0.4
# and its action noise cut, was planned as the teacher but never shipped). Resumable: a run folder with a checkpoint,
# or the committed training/perceptive/s4/latest.pt on a fresh machine, is continued with --resume.
exec "$(dirname "$0")/../../stage.sh" perceptive perceptive-s4 3000 \
  training/perceptive/s4/latest.pt training/perceptive/s3/latest.pt -- --resume
