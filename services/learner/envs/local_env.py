"""The in-process env as an rsl_rl VecEnv, and the obs → TensorDict conversion every VecEnv
of the learner uses (RemoteVecEnv converts the decoded replies the same way)."""

from __future__ import annotations

from typing import Mapping

import numpy as np
import torch
from tensordict import TensorDict

from services.learner.envs.base import ElasticVecEnv


def obs_to_tensordict(obs: Mapping[str, np.ndarray], device: torch.device | str = "cpu") -> TensorDict:
    """numpy obs dict (N, ...) → TensorDict of float32 tensors with batch size [N]."""
    n = next(iter(obs.values())).shape[0]
    return TensorDict({k: torch.as_tensor(np.ascontiguousarray(v), dtype=torch.float32, device=device)
                       for k, v in obs.items()}, batch_size=[n], device=device)


def log_scalars(log: Mapping[str, float]) -> dict[str, float]:
    return {k if k.startswith("/") else f"/{k}": float(v) for k, v in log.items()}


class LocalVecEnv(ElasticVecEnv):
    """A LocomotionEnv stepped in this process. Membership never changes; every env is valid."""

    def __init__(self, env, device: torch.device | str = "cpu"):
        self.env = env
        self.cfg = env.cfg
        self.device = torch.device(device)
        self.num_envs = env.num_envs
        self.num_actions = 12
        self.max_episode_length = env.max_episode_length
        self.step_dt = float(env.dt)
        self.valid_mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self._obs = obs_to_tensordict(env.reset(), self.device)
        self.last_log: dict[str, float] = {}

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return torch.as_tensor(self.env.episode_length, device=self.device)

    def terrain_levels(self) -> dict[str, list[int]] | None:
        return self.env.terrain_levels()

    def restore_terrain_levels(self, saved: dict[str, list[int]]) -> int:
        return self.env.restore_terrain_levels(saved)

    def get_observations(self) -> TensorDict:
        return self._obs

    def reset(self, stagger: bool = False) -> TensorDict:
        self._obs = obs_to_tensordict(self.env.reset(stagger), self.device)
        return self._obs

    def step(self, actions: torch.Tensor):
        obs, reward, terminated, truncated, info = self.env.step(actions.detach().to("cpu", torch.float32).numpy())
        self._obs = obs_to_tensordict(obs, self.device)
        dones = torch.as_tensor(terminated | truncated, device=self.device)
        self.last_log = info["log"]
        extras = {"time_outs": torch.as_tensor(truncated, device=self.device), "log": log_scalars(info["log"])}
        return self._obs, torch.as_tensor(reward, device=self.device), dones, extras
