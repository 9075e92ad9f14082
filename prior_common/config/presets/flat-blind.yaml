# A quick walking policy: plane only, no depth (the estimator runs on proprio history), no
# curriculum. The starting point a new user sees in the viewer.
base: cpu-small
name: flat-blind
env:
  num_envs: 512
  curriculum: false
terrain:
  proportions: {pyramid_stairs: 0.0, inverted_stairs: 0.0, boxes: 0.0, plane: 1.0, gaps: 0.0}
  cols: 1
  max_boxes: 1  # a plane needs no boxes; every slot costs ray and collision tests
sensors:
  depth: {enabled: false}
commands:
  lin_vel_x: [0.0, 1.0]
  lin_vel_y: [-0.2, 0.2]
  ang_vel_z: [-0.5, 0.5]
  standing_fraction: 0.05
learner:
  use_depth: false
  max_iterations: 1500
