# Ablation "PRIOR with H2 = 1": the estimator sees one depth frame instead of a stack of two. Beside
# no-depth (no depth at all): the paper's "w/o d^{H2}" removes the temporally stacked depth, and this
# is the reading that keeps the current frame.
base: paper
name: h2-1
learner:
  depth_history_length: 1
