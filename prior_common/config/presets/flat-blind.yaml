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
