# The smallest real system for the fault-injection tests (tests/faults): 4 envs on one flat tile,
# no depth, a short rollout and a one-pass update, a checkpoint every iteration. Startup and an
# iteration take well under a second, so a test can kill and restart processes many times.
base: cpu-small
name: fault-tiny
env:
  num_envs: 4
  num_threads: 1
  curriculum: false
terrain:
  rows: 1
  cols: 1
  proportions: {pyramid_stairs: 0.0, inverted_stairs: 0.0, boxes: 0.0, plane: 1.0, gaps: 0.0}
  max_boxes: 1
sensors:
  depth: {enabled: false}
learner:
  device: cpu
  num_threads: 1
  use_depth: false
  num_steps_per_env: 4
  num_learning_epochs: 1
  num_mini_batches: 1
  save_interval: 1
  actor_hidden_dims: [32]
  critic_hidden_dims: [32]
  estimator:
    proprio_encoder_hidden_dims: [32]
    proprio_feature_dim: 32
    gru_dim: 32
    height_latent_dim: 32
    height_decoder_hidden_dims: [32]
    next_proprio_decoder_hidden_dims: [32]
