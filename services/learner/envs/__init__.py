"""The envs the learner steps, all `ElasticVecEnv`s (base.py): in-process (local_env.py), every live sim
server over Zenoh as one env (remote_env.py), and a torch-only stand-in for tests (synthetic_env.py)."""
