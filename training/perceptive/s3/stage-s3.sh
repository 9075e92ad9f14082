#!/usr/bin/env bash
# Stage S3 of the perceptive student (session 2026-12-24, the second): S2 continued (training/perceptive/s2/latest.pt:
# its weights, iteration 375 and curriculum levels; no optimiser state was kept, so Adam restarts) under the
# `perceptive` preset as it is, DAgger from the shipped `terrain-teacher` — B10's 12500 when it ran (shipped 13:28),
# better on the stairs. Resumable: a run folder with a checkpoint, or the committed training/perceptive/s3/latest.pt
# on a fresh machine, is continued with --resume.
exec "$(dirname "$0")/../../stage.sh" perceptive perceptive-s3 3000 \
  training/perceptive/s3/latest.pt training/perceptive/s2/latest.pt -- --resume
