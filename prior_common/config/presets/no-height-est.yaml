# Ablation "PRIOR w/o m̂_t": no explicit terrain estimation (the height-map loss is off).
base: paper
name: no-height-est
learner:
  use_height_estimation: false
