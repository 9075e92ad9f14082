# The perceptive PRIOR policy distilled from the terrain teacher (issue 16's second stage): the
# teacher's env and curriculum with the 30 Hz depth camera on, PRIOR's actor (proprio history H1 = 10
# and depth d^{H2} -> GRU estimator -> MLP), trained by DAgger against the frozen teacher: the student's
# own actions drive the env, loss = MSE to the teacher's mean action + the estimator's terms.
# At inference it reads proprio, phase and depth only.
base: terrain-teacher
name: perceptive
env:
  num_envs: 256
terrain:
  # the pyramid-stairs weight doubled (S8; 38 % of the tiles, the teacher's 24 %): DAgger labels only the states the student reaches, and the
  # pyramids' descents were where it fell (S5 1400: 0.76 over 160 level-5 episodes against the teacher's 0.86);
  # 150 iterations from S5 1400 with them: 0.90 (training/perceptive/README.md, stage S8)
  proportions: {pyramid_stairs: 0.4}
sensors:
  depth: {enabled: true}
learner:
  actor: estimator
  use_depth: true
  proprio_history_length: 10
  symmetry_coef: 0.0  # no PPO loss to add it to; the teacher's labels are mirror-averaged
  num_threads: 1  # depth collection needs the env's second core (cpu-small's setting)
  algorithm: distillation
  distillation:
    teacher: terrain-teacher
    teacher_action_iterations: 10
