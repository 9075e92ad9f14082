#!/usr/bin/env bash
# Stage B21 of the terrain teacher (2026-12-25, the fifth session): the shipped B19 15000 (no optimiser state kept: Adam restarts) acting with less noise.
# The curriculum judges an env on episodes acted with exploration noise: B11's 14375 fell on 10 of 20 level-4
# pyramids acting as in training and on 1 of 20 on its mean, so the pyramids' training level (5.1-5.5) sits
# where the noisy policy fails, not the mean one. B12 cut the noise once (× 0.6, entropy 0.002) and the pyramid
# level rose 3.9 -> 4.5 in 375 iterations, but its level-5 stalls grew: that was before B19's bearing-frame
# velocity took away the pay for walking along the steps. Here the std bound goes 0.25 -> 0.15 (12 of B19's 12
# per-joint stds are at or near 0.25: it binds every joint) and the entropy bonus 0.005 -> 0.002.
# Result (stopped at 15364): the pyramids' training level fell 5.16 -> 4.2-4.4 within 130 iterations; level-5
# pyramids (seeds 0-3, 80 episodes) 0.73 at 15050 (pyramid-only env; the shipped 15000 there: 0.86), 0.34 at 15200
# (beside inverted stairs, 0.88). Not kept.
exec "$(dirname "$0")/../../stage.sh" terrain-teacher terrain-teacher-b21 20000 \
  training/terrain-teacher/b21/latest.pt prior_common/policies/terrain-teacher.pt -- --resume \
  --set learner.max_action_std=0.15 --set learner.entropy_coef=0.002
