"""A short seeded learning run on the real in-process LocomotionEnv: the paper's reward set on a flat
plane, 32 envs, no depth, no randomisation.

The early gains of PPO there are the robot falling less and moving less jerkily as the action
noise shrinks. Measured over seeds 0-5 (40 iterations, 30 k env steps, 15-25 s on 2 shared
cores): the mean per-step reward of the last 10 iterations exceeds that of iterations 2-11 by
0.012-0.023 (seed 0: 0.017, from about -0.076), and the action std falls from 1.0 to 0.80-0.83.
The test asserts half the smallest rise.
"""

import numpy as np
import pytest

from prior_common.config import load_preset
from prior_common.env import LocomotionEnv
from services.learner.runner import LearnerRunner
from services.learner.envs.local_env import LocalVecEnv
from tests.learner.helpers import small_config

pytestmark = pytest.mark.slow  # real processes or a learning curve: `-m "not slow"` skips them

REWARD_RISE = 0.006
ITERATIONS = 40


def test_per_step_reward_rises_on_the_flat_plane():
    seed = 0
    plane = {"pyramid_stairs": 0.0, "inverted_stairs": 0.0, "boxes": 0.0, "plane": 1.0, "gaps": 0.0}
    cfg = load_preset("paper", {"seed": seed, "terrain": {"rows": 2, "cols": 1, "proportions": plane},
                                "sensors": {"depth": {"enabled": False}}, "env": {"num_threads": 1, "curriculum": False},
                                "randomization": {"enabled": False}})
    env = LocalVecEnv(LocomotionEnv(cfg, num_envs=32))
    learner = small_config(use_depth=False, num_steps_per_env=24, num_learning_epochs=4, num_mini_batches=2,
                           seed=seed, entropy_coef=0.0, schedule="fixed", learning_rate=3e-3)
    stats = []
    runner = LearnerRunner(env, learner, on_iteration=stats.append, print_progress=False)
    runner.learn(ITERATIONS)
    rewards = np.array([s["mean_step_reward"] for s in stats])
    window = ITERATIONS // 4
    rise = rewards[-window:].mean() - rewards[1 : window + 1].mean()
    assert rise > REWARD_RISE, np.round(rewards, 4)
    assert stats[-1]["losses"]["action_std"] < 0.9
    assert "reward/track_lin_vel_xy" in stats[-1]["env_log"] and "terrain/level/plane" in stats[-1]["env_log"]
