# Ablation "PRIOR with H1 = 6": a shorter proprioceptive history.
base: paper
name: h1-6
learner:
  proprio_history_length: 6
