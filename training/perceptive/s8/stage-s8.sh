#!/usr/bin/env bash
# Stage S8 of the perceptive student (session 2026-12-25, the second): the shipped S5 1400 distilled further from
# the B19 teacher with twice the pyramid-stairs tiles (proportion 0.4 of 1.05, from 0.2 of 0.85). S5 1400's level-5
# pyramids were 0.74 over seeds 0-3 against the teacher's 0.84 (its other types within 5 points), every failure a
# fall on a descent: DAgger labels only the states the student reaches, so more pyramid descents are more of the
# labels it lacks. A fresh Adam (the shipped checkpoint has none) at S5's learning rate.
exec "$(dirname "$0")/../../stage.sh" perceptive perceptive-s8 4000 \
  training/perceptive/s8/latest.pt prior_common/policies/perceptive.pt -- --resume \
  --set terrain.proportions.pyramid_stairs=0.4
