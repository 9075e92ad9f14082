"""How the learner learns: PPO with PRIOR's estimator loss and the mirror loss (ppo.py), DAgger from a
privileged teacher (distillation.py), and the rollout storage both train from (storage.py)."""
