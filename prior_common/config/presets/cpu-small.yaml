# The perceptive PRIOR setting sized for a 2-core CPU: depth + estimator on the terrain
# curriculum, fewer envs and smaller networks.
base: paper
name: cpu-small
env:
  num_envs: 128
  num_threads: 2
learner:
  actor_hidden_dims: [256, 128, 128]
  critic_hidden_dims: [256, 128, 128]
  num_mini_batches: 4
  max_iterations: 3000
  save_interval: 25
  estimator:
    gru_dim: 128
