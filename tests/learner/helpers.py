"""Small learner configs and a synthetic rollout, so the learner tests run in seconds on 2 cores."""

from __future__ import annotations

import torch

from prior_common.config.learner import EstimatorConfig, LearnerConfig
from services.learner.runner import LearnerRunner
from services.learner.envs.synthetic_env import SyntheticVecEnv

SMALL_ESTIMATOR = dict(proprio_encoder_hidden_dims=[64], depth_channels=[8, 8, 8], gru_dim=32,
                       height_decoder_hidden_dims=[64], next_proprio_decoder_hidden_dims=[64])


def small_config(**overrides) -> LearnerConfig:
    """Paper-shaped interfaces (e_t 163, actor input 209) with small hidden layers; one torch thread
    (small ops gain nothing from two, and two threads degrade badly on a shared, busy CPU)."""
    estimator = dict(SMALL_ESTIMATOR, **overrides.pop("estimator", {}))
    base = dict(actor_hidden_dims=[64, 64], critic_hidden_dims=[64, 64], num_steps_per_env=8, num_learning_epochs=2,
                num_mini_batches=2, device="cpu", num_threads=1, seed=0, max_iterations=1000,
                precision="fp32")  # exact replays and rsl-rl comparisons; "auto" is bf16 on AMX / AVX512-BF16 CPUs
    base.update(overrides)
    return LearnerConfig(estimator=EstimatorConfig(**estimator), **base)


def small_runner(num_envs: int = 8, depth: bool = True, seed: int = 0, env_kwargs: dict | None = None,
                 **cfg_overrides) -> LearnerRunner:
    cfg = small_config(use_depth=depth, seed=seed, **cfg_overrides)
    env = SyntheticVecEnv(num_envs, depth_shape=(36, 64) if depth else None, seed=seed, **(env_kwargs or {}))
    return LearnerRunner(env, cfg, print_progress=False, **{})


def collect(runner: LearnerRunner, steps: int | None = None):
    """One rollout into the runner's storage (no update); returns the actor inputs seen at act time."""
    alg, env = runner.alg, runner.env
    obs = runner._obs
    seen = []
    with torch.no_grad():
        for _ in range(steps or runner.cfg.num_steps_per_env):
            alg.act(obs)
            seen.append(runner.policy.last_inputs)
            obs, rewards, dones, extras = env.step(alg.transition.actions)
            alg.process_env_step(obs, rewards, dones, extras)
    runner._obs = obs
    return seen
