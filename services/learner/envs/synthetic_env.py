"""A torch-only stand-in for the locomotion env with the real observation shapes (tests, `bench learner`).

Observations follow the env contract (proprio 45, proprio_clean, phase, depth H x W in [0, 1],
height_scan 187, base_lin_vel 3, privileged). The task is a contextual bandit that PPO solves in a
few iterations: reward = -mean((a - target)^2) with target = tanh of the first 12 proprio entries,
so the per-step reward rises from about -(std^2 + 0.39) towards -std^2 as the policy learns. Episodes end at random
(terminations) or at `episode_length` (time-outs). Membership can be made elastic for tests:
`schedule` maps an iteration index (count of sync_membership calls) to a new num_envs, and
`kills` maps one to columns that die (valid_mask False) during that iteration's rollout.
Depth comes as from a camera slower than control: a new frame when the env's camera clock
(`camera_ratio` = camera rate / control rate, 0.6 for 30 Hz under 50 Hz) passes a tick, or at a
reset; in between the frame repeats exactly, as LocomotionEnv's does.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from services.learner.envs.base import ElasticVecEnv


class SyntheticVecEnv(ElasticVecEnv):
    def __init__(self, num_envs: int = 16, depth_shape: tuple[int, int] | None = (36, 64), episode_length: int = 50,
                 termination_prob: float = 0.01, seed: int = 0, device: str = "cpu",
                 schedule: dict[int, int] | None = None, kills: dict[int, list[int]] | None = None,
                 camera_ratio: float = 0.6) -> None:
        self.camera_ratio = camera_ratio
        self.num_envs = num_envs
        self.num_actions = 12
        self.max_episode_length = episode_length
        self.device = device
        self.cfg = {}
        self.depth_shape = depth_shape
        self.termination_prob = termination_prob
        self.schedule = schedule or {}
        self.kills = kills or {}
        self.generator = torch.Generator().manual_seed(seed)
        self.syncs = 0
        self.kill_columns: list[int] = []
        self._allocate()

    # ---- VecEnv --------------------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        return self._observations()

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        target = torch.tanh(self.state[:, :12])
        rewards = -(actions.float().cpu() - target).pow(2).mean(-1)
        self.episode_length_buf += 1
        truncated = self.episode_length_buf >= self.max_episode_length
        terminated = torch.rand(self.num_envs, generator=self.generator) < self.termination_prob
        dones = terminated | truncated
        self.previous_action = actions.float().cpu().clamp(-3, 3)
        self._advance(dones)
        extras = {"time_outs": truncated & ~terminated,
                  "log": {"reward/track": float(rewards.mean()), "terrain/level": 0.0, "terrain/level/plane": 0.0,
                          "episode/length": float(self.episode_length_buf.float().mean())}}
        if self.kill_columns:
            self.valid_mask[self.kill_columns] = False
        return self._observations(), rewards, dones, extras

    # ---- elastic membership (envs/base.py) --------------------------------------------------------
    def sync_membership(self) -> bool:
        self.syncs += 1
        new_size = self.schedule.get(self.syncs)
        self.valid_mask = torch.ones(self.num_envs, dtype=torch.bool)
        self.kill_columns = list(self.kills.get(self.syncs, []))
        if new_size is None or new_size == self.num_envs:
            return False
        self.num_envs = new_size
        self._allocate()
        return True

    def reset(self, stagger: bool = False) -> TensorDict:
        self._allocate()
        if stagger:
            self.episode_length_buf = torch.randint(0, self.max_episode_length, (self.num_envs,),
                                                    generator=self.generator)
        return self._observations()

    # ---- internals -----------------------------------------------------------------------------
    def _allocate(self) -> None:
        n = self.num_envs
        self.state = torch.randn(n, 45, generator=self.generator)
        self.previous_action = torch.zeros(n, 12)
        self.phase = torch.rand(n, 1, generator=self.generator)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self.valid_mask = torch.ones(n, dtype=torch.bool)
        self.camera_clock = torch.rand(n, generator=self.generator)
        self.depth_level = torch.sigmoid(self.state[:, 36])

    def _advance(self, dones: torch.Tensor) -> None:
        drift = 0.9 * self.state + 0.3 * torch.randn(self.state.shape, generator=self.generator)
        fresh = torch.randn(self.state.shape, generator=self.generator)
        self.state = torch.where(dones.unsqueeze(-1), fresh, drift)
        self.phase = torch.remainder(self.phase + 0.02, 1.0)
        self.episode_length_buf[dones] = 0
        ticks = self.camera_clock + self.camera_ratio
        new_frame = (ticks.floor() > self.camera_clock.floor()) | dones
        self.camera_clock = torch.remainder(ticks, 1.0)
        self.depth_level = torch.where(new_frame, torch.sigmoid(self.state[:, 36]), self.depth_level)

    def _observations(self) -> TensorDict:
        n = self.num_envs
        clean = torch.cat([self.state[:, :33], self.previous_action], dim=-1)
        noise = 0.01 * torch.randn(clean.shape, generator=self.generator)
        obs = {
            "proprio": clean + noise,
            "proprio_clean": clean,
            "phase": self.phase.clone(),
            "height_scan": torch.tanh(self.state[:, :11].repeat(1, 17)),
            "base_lin_vel": self.state[:, 33:36].clone(),
            "privileged": torch.zeros(n, 7),
        }
        if self.depth_shape is not None:
            h, w = self.depth_shape
            ramp = torch.linspace(0, 1, h).view(1, h, 1).expand(n, h, w)
            obs["depth"] = (ramp * self.depth_level.view(n, 1, 1)).clamp(0, 1)
        return TensorDict(obs, batch_size=[n], device=self.device)
