# A quick walking policy on 2 CPU cores: plane only, no depth (the estimator runs on proprio
# history), no curriculum. The policy a new user sees first in the viewer. The reward and
# randomisation tuning for learning on a small budget is cpu-small's.
base: cpu-small
name: flat-blind
env:
  num_envs: 384
  curriculum: false
terrain:
  proportions: {pyramid_stairs: 0.0, inverted_stairs: 0.0, boxes: 0.0, plane: 1.0, gaps: 0.0}
  cols: 1
  max_boxes: 1  # a plane needs no boxes; every slot costs ray and collision tests
sensors:
  depth: {enabled: false}
learner:
  use_depth: false
# Narrower tracking kernels than cpu-small's, applied in stages to the shipped run: it plateaued at
# 0.22 m/s error with exp(-e²/0.25), which pays 0.85 of its maximum there and barely pulls; σ 0.1
# from iteration 1525 brought it to ≈ 0.10, walking ≈ 15 % slow; σ 0.05 from iteration 2000
# doubles the pull at that error (README: "How it got there").
rewards:
  terms:
    track_lin_vel_xy: {weight: 2.0, params: {sigma: 0.05}}
    track_ang_vel_z: {weight: 1.0, params: {sigma: 0.15}}
