# The paper's setting (PRIOR, §III and Table II): 1024 envs, H1 10, H2 2, 36×64 depth at 30 Hz,
# the terrain curriculum over pyramid stairs / inverted stairs / boxes / plane (0.2/0.2/0.2/0.1),
# Isaac Lab's humanoid rough-terrain PPO settings.
name: paper
env:
  num_envs: 1024
terrain:
  proportions: {pyramid_stairs: 0.2, inverted_stairs: 0.2, boxes: 0.2, plane: 0.1, gaps: 0.0}
learner:
  num_steps_per_env: 24
  num_learning_epochs: 5
  num_mini_batches: 4
  learning_rate: 1.0e-3
  schedule: adaptive
  desired_kl: 0.01
  clip_param: 0.2
  entropy_coef: 0.008
  gamma: 0.99
  lam: 0.95
  max_grad_norm: 1.0
  # each env's first episode starts at a random point of it (Isaac Lab's and legged_gym's training scripts do)
  stagger_episodes: true
  value_loss_coef: 1.0
  actor_hidden_dims: [512, 256, 128]
  critic_hidden_dims: [512, 256, 128]
  proprio_history_length: 10
  depth_history_length: 2
  max_iterations: 12000
