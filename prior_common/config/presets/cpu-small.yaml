# The perceptive PRIOR setting sized for a 2-core CPU: depth + estimator on the terrain
# curriculum, fewer envs and smaller networks.
#
# Tuned for learning from scratch on a small budget, against the standing-still optimum (a policy
# that stands earns the stability terms and loses only the tracking): reference-gait tracking and contact agreement weigh more than in the
# paper's mix, so stepping pays from the first iterations; milder initial-state and CoM
# randomisation so early episodes last long enough to learn from. The first flat-blind run
# (iteration 875) settled into a splayed-leg shuffle (hip roll 0.8 rad, knee straight) where
# gait_pos = exp(−5·||θ − θ_d||²) was 0 and so pulled nothing: λ_pos 2 keeps that term's
# gradient alive far from the reference, and joint_deviation (the default −0.5 on hip
# roll/yaw) rules the splay out.
base: paper
name: cpu-small
env:
  num_envs: 128
  num_threads: 2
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
    gait_pos: {weight: 1.0, params: {lambda: 2.0}}
    gait_contact: {weight: 0.5}
    gait_delta: {weight: 0.2}
    gait_ankle: {weight: 0.2}
    gait_vel: {weight: 0.2}
learner:
  actor_hidden_dims: [256, 128, 128]
  critic_hidden_dims: [256, 128, 128]
  # Issue 18: 3 epochs x 2 mini-batches, not the paper preset's (Isaac Lab's) 5 x 4: on a CPU the update is
  # the bottleneck and this is 2.4x its samples/s. Side by side from scratch, same seed, 150 iterations
  # (training/cpu-small-update/): reward per step -0.041 against 5 x 4's -0.039 over iterations 101-150, KL
  # 0.011 against 0.013; the adaptive step kept 3 x 2's learning rate at 2e-4-5e-4 where 5 x 4's sat at
  # 1e-5-5e-5 (its twenty steps per rollout overshoot the KL target at almost any rate)
  num_learning_epochs: 3
  num_mini_batches: 2
  max_iterations: 3000
  save_interval: 25
  num_threads: 1  # torch: on 2 shared cores one thread updates faster than two (the env has its own pool)
  estimator:
    gru_dim: 128
