"""The learner's env contract: rsl-rl's VecEnv, elastic.

Sim servers join and leave while the learner trains, so the env the runner steps can change size
between iterations and lose columns within one. Every env the learner steps is an `ElasticVecEnv`:

- rsl-rl's VecEnv: `num_envs`, `num_actions`, `max_episode_length`, `episode_length_buf`, `device`,
  `get_observations() -> TensorDict`, `step(actions) -> (obs, rewards, dones, extras)` with
  `extras = {"time_outs": (N,) bool, "log": {name: float}}`;
- `reset(stagger=False) -> TensorDict`: every env starts a new episode (called after membership changed);
  with `stagger` each env's episode clock starts at a random point of the episode (learner.stagger_episodes),
  so that the envs' episodes do not end together;
- `sync_membership() -> bool`: called at the start of every iteration, True when `num_envs` changed
  (the runner then rebuilds its storage and histories and calls `reset()`);
- `valid_mask` (N,) bool: False for envs whose server died during the current rollout (the runner
  leaves those columns out of the update);
- `step_dt`: seconds of sim time per step (0 while unknown), for playing at real time.
"""

from __future__ import annotations

from abc import abstractmethod

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict


class ElasticVecEnv(VecEnv):
    valid_mask: torch.Tensor
    step_dt: float = 0.0

    @abstractmethod
    def reset(self, stagger: bool = False) -> TensorDict:
        """Start a new episode in every env (their clocks at random points of an episode with `stagger`); the
        first observations."""

    def sync_membership(self) -> bool:
        """Take in joined and left members; True when num_envs changed. A fixed env never changes."""
        return False
