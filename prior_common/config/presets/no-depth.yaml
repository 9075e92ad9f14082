# Ablation "PRIOR w/o d^{H2}": the estimator gets no depth stack.
base: paper
name: no-depth
learner:
  use_depth: false
sensors:
  depth: {enabled: false}  # nothing reads it, so the sim does not cast it
