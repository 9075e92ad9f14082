# A quick walking policy on 2 CPU cores: plane only, no depth (the estimator runs on proprio
# history), no curriculum. The policy a new user sees first in the viewer.
#
# Tuned against the standing-still optimum (shared/NOTES.md): reference-gait tracking and
# contact agreement weigh more than in the paper's mix, so stepping pays from the first
# iterations; milder initial-state and CoM randomisation so early episodes last long enough
# to learn from. The first run (iteration 875) settled into a splayed-leg shuffle (hip roll
# 0.8 rad, knee straight) where gait_pos = exp(−5·||θ − θ_d||²) was 0 and so pulled nothing:
# λ_pos 2 keeps that term's gradient alive far from the reference, and joint_deviation (the
# default −0.5 on hip roll/yaw) rules the splay out.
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
commands:
  lin_vel_x: [-0.3, 1.0]
  lin_vel_y: [-0.2, 0.2]
  ang_vel_z: [-0.5, 0.5]
  standing_fraction: 0.05
randomization:
  com_shift: [-0.03, 0.03]
  init_joint_scale: [0.9, 1.1]
  init_lin_vel: [-0.1, 0.1]
  init_ang_vel: [-0.1, 0.1]
rewards:
  terms:
    track_lin_vel_xy: {weight: 2.0, params: {sigma: 0.25}}
    track_ang_vel_z: {weight: 1.0, params: {sigma: 0.25}}
    gait_pos: {weight: 1.0}
    gait_contact: {weight: 0.5}
    gait_delta: {weight: 0.2}
    gait_ankle: {weight: 0.2}
    gait_vel: {weight: 0.2}
gait:
  reward_lambdas: {pos: 2.0}
learner:
  use_depth: false
  max_iterations: 3000
  num_threads: 1  # torch: on 2 shared cores one thread updates faster than two (the env has its own pool)
