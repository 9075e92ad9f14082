"""Rollout storage that keeps each observation frame once (paper §III-C, "Heterogeneous Observation
Buffer Management": the buffer lives in host memory and stacks are formed by indexing).

rsl-rl's RolloutStorage holds actions, rewards, dones, values, log-probs, distribution parameters,
returns and advantages (its GAE in PPO.compute_returns works on them unchanged) and, in its
`observations` TensorDict, the per-step vectors: phase, height_scan, base_lin_vel and the
estimator targets next_proprio_clean / next_valid.

On top of it, this subclass keeps:
- `proprio_frames` (H1 - 1 + T, N, 45) fp32 and `depth_frames` ((H2 - 1)·3 + T, N, H, W) fp16: one
  frame per step plus the last frames of the previous rollout; H1 stacks and the H2 stacks of
  distinct camera frames are built by index at update time (history.py), episode boundaries included;
- `initial_hidden` (1, N, G): the GRU state entering step 0 only. rsl-rl saves the state at every
  step, but the GRU state is zeroed on done, so every later trajectory start is zero.

`recurrent_mini_batch_generator` overrides rsl-rl's, which pads the whole observation TensorDict
(depth included) into trajectories and reads per-step hidden states. It yields the same
`RolloutStorage.Batch` for all T steps of a group of env columns, with observations [T, n]
(stacks built by index), `hidden_states` = (GRU state entering step 0 (1, n, G), None) and
`dones` (T, n); the estimator runs the GRU over the columns zeroing the state after each done
(estimator.sequence), which equals the rollout's recurrence step for step.
"""

from __future__ import annotations

from collections.abc import Generator

import torch
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from services.learner.models.estimator import NEXT_PROPRIO, NEXT_VALID
from services.learner.models.history import distinct_history_index, episode_starts, gather_history, history_index
from services.learner.models.obs_layout import (BASE_LIN_VEL, DEPTH, DEPTH_HISTORY, HEIGHT_SCAN, PHASE, PROPRIO, PROPRIO_CLEAN,
                         PROPRIO_HISTORY, ObsDims)

DEPTH_STORAGE_DTYPE = torch.float16  # depth is normalised to [0, 1]: fp16 keeps ~5e-4 resolution
# A camera frame lasts at most this many control steps (30 Hz under 50 Hz control: 2); the depth prefix
# keeps (H2 - 1) × this many frames so that the previous distinct frames of step 0 are still there.
DEPTH_MAX_REPEAT = 3
VECTOR_KEYS = (PHASE, HEIGHT_SCAN, BASE_LIN_VEL, NEXT_PROPRIO, NEXT_VALID)
TEACHER_ACTIONS = "teacher_actions"  # distillation: the teacher's action at each visited state (DAgger labels)


def step_record(current: TensorDict, next_obs: TensorDict, done: torch.Tensor, with_depth: bool) -> TensorDict:
    """What the storage keeps of a step: its frames and vectors, and the estimator's next-step target
    o_{t+1} (valid only where the episode goes on)."""
    record = {key: current[key] for key in (PROPRIO, PHASE, HEIGHT_SCAN, BASE_LIN_VEL)}
    if with_depth:
        record[DEPTH] = current[DEPTH]
    record[NEXT_PROPRIO] = next_obs[PROPRIO_CLEAN]
    record[NEXT_VALID] = (~done).float().unsqueeze(-1).to(current[PROPRIO].device)
    return TensorDict(record, batch_size=current.batch_size)


class PriorRolloutStorage(RolloutStorage):
    def __init__(self, num_envs: int, num_steps: int, dims: ObsDims, proprio_history_length: int,
                 depth_history_length: int, gru_dim: int, use_depth: bool, device: str = "cpu",
                 extra_vectors: dict[str, int] | None = None) -> None:
        """extra_vectors: more per-step vectors to keep, name -> size (distillation's teacher actions)."""
        sizes = {PHASE: dims.phase, HEIGHT_SCAN: dims.height_scan, BASE_LIN_VEL: dims.base_lin_vel,
                 NEXT_PROPRIO: dims.proprio, NEXT_VALID: 1, **(extra_vectors or {})}
        self.vector_keys = tuple(sizes)
        template = TensorDict({k: torch.zeros(num_envs, d) for k, d in sizes.items()}, batch_size=[num_envs])
        super().__init__("rl", num_envs, num_steps, template, [dims.num_actions], device)
        self.proprio_history_length = proprio_history_length
        self.depth_history_length = depth_history_length
        self.depth_prefix = (depth_history_length - 1) * DEPTH_MAX_REPEAT
        self.proprio_frames = torch.zeros(proprio_history_length - 1 + num_steps, num_envs, dims.proprio,
                                          device=device)
        self.depth_frames: torch.Tensor | None = None
        if use_depth:
            assert dims.depth is not None
            self.depth_frames = torch.zeros(self.depth_prefix + num_steps, num_envs, *dims.depth,
                                            dtype=DEPTH_STORAGE_DTYPE, device=device)
        # Rollout step (<= 0) at which the episode running at step 0 began; 0 = step 0 is a first frame.
        self.episode_start_carry = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.initial_hidden = torch.zeros(1, num_envs, gru_dim, device=device)
        # Gaussian (mean, std), allocated now (rsl-rl would on the first transition) so sizes are known.
        self.distribution_params = tuple(torch.zeros(num_steps, num_envs, dims.num_actions, device=device)
                                         for _ in range(2))

    # ---- writing -------------------------------------------------------------------------------
    def add_transition(self, transition: RolloutStorage.Transition) -> None:
        """`transition.observations` holds proprio, phase, height_scan, base_lin_vel, next_proprio_clean,
        next_valid and (with depth) depth, for this step."""
        obs = transition.observations
        assert obs is not None
        t = self.step
        if t >= self.num_transitions_per_env:
            raise OverflowError("rollout storage is full; call clear() first")
        self.proprio_frames[self.proprio_history_length - 1 + t].copy_(obs[PROPRIO])
        if self.depth_frames is not None:
            self.depth_frames[self.depth_prefix + t].copy_(obs[DEPTH])
        transition.observations = obs.select(*self.vector_keys)
        super().add_transition(transition)

    def _save_hidden_states(self, hidden_states: tuple) -> None:
        actor_hidden = hidden_states[0]
        if self.step == 0 and actor_hidden is not None:
            self.initial_hidden.copy_(actor_hidden)

    def clear(self) -> None:
        """Start the next rollout, carrying the last H - 1 frames and the episode starts over."""
        self.continue_from(self)

    def continue_from(self, previous: PriorRolloutStorage) -> None:
        """Start a rollout that follows `previous` (a full storage of the same envs, possibly this one):
        its last H - 1 frames and episode starts carry over. learner.overlap writes two storages in
        turn this way (runner.py); clear() is continue_from(self)."""
        steps = self.num_transitions_per_env
        if previous.step == steps:
            starts = previous.episode_starts()
            longest_prefix = max(self.proprio_history_length - 1, self.depth_prefix)
            last_done = previous.dones[-1, :, 0].bool()
            carried = (starts[-1] - steps).clamp_min(-longest_prefix)
            self.episode_start_carry = torch.where(last_done, torch.zeros_like(carried), carried)
            for frames, source in ((self.proprio_frames, previous.proprio_frames),
                                   (self.depth_frames, previous.depth_frames)):
                if frames is not None and source is not None and frames.shape[0] > steps:
                    frames[: frames.shape[0] - steps] = source[steps:].clone()
        super().clear()

    def keep_columns(self, columns: torch.Tensor) -> None:
        """Drop env columns from this rollout (envs whose server died): only `columns` are updated on."""
        columns = columns.to(self.device)
        for name in ("rewards", "actions", "dones", "values", "actions_log_prob", "returns", "advantages",
                     "proprio_frames", "depth_frames", "initial_hidden"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, value[:, columns])  # env is dim 1 everywhere (initial_hidden: (1, N, G))
        self.observations = self.observations[:, columns]
        if self.distribution_params is not None:
            self.distribution_params = tuple(p[:, columns] for p in self.distribution_params)
        self.episode_start_carry = self.episode_start_carry[columns]
        self.num_envs = int(columns.numel())

    def compute_gae(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        """rsl-rl's GAE into `returns` and `advantages` (not normalised), time-outs bootstrapped in the rewards."""
        advantage = 0
        for step in reversed(range(self.num_transitions_per_env)):
            next_values = last_values if step == self.num_transitions_per_env - 1 else self.values[step + 1]
            next_is_not_terminal = 1.0 - self.dones[step].float()
            delta = self.rewards[step] + next_is_not_terminal * gamma * next_values - self.values[step]
            advantage = delta + next_is_not_terminal * gamma * lam * advantage
            self.returns[step] = advantage + self.values[step]
        self.advantages = self.returns - self.values

    # ---- reading -------------------------------------------------------------------------------
    def episode_starts(self) -> torch.Tensor:
        return episode_starts(self.dones[..., 0].bool(), self.episode_start_carry)

    def history_stacks(self, columns: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """proprio_history (T, n, H1, 45) and depth_history (T, n, H2, H, W) (fp32) of env `columns`."""
        if columns is None:
            columns = torch.arange(self.num_envs, device=self.device)
        starts = self.episode_starts()
        stacks = {PROPRIO_HISTORY: gather_history(self.proprio_frames,
                                                  history_index(starts, self.proprio_history_length), columns)}
        if self.depth_frames is not None:
            index = distinct_history_index(self.depth_frames, starts, self.depth_history_length)
            stacks[DEPTH_HISTORY] = gather_history(self.depth_frames, index, columns).float()
        return stacks

    def recurrent_mini_batch_generator(self, num_mini_batches: int,
                                       num_epochs: int = 8) -> Generator[RolloutStorage.Batch, None, None]:
        """Mini-batches of whole env columns (all T steps), a fresh column shuffle every epoch."""
        starts = self.episode_starts()
        proprio_index = history_index(starts, self.proprio_history_length)
        depth_index = (distinct_history_index(self.depth_frames, starts, self.depth_history_length)
                       if self.depth_frames is not None else None)
        num_mini_batches = min(num_mini_batches, self.num_envs)
        for _ in range(num_epochs):
            for columns in torch.tensor_split(torch.randperm(self.num_envs, device=self.device), num_mini_batches):
                yield self._column_batch(columns, proprio_index, depth_index)

    def _column_batch(self, columns: torch.Tensor, proprio_index: torch.Tensor,
                      depth_index: torch.Tensor | None) -> RolloutStorage.Batch:
        obs = self.observations[:, columns]
        obs[PROPRIO_HISTORY] = gather_history(self.proprio_frames, proprio_index, columns)
        obs[PROPRIO] = self.proprio_frames[self.proprio_history_length - 1:, columns]
        if depth_index is not None:
            assert self.depth_frames is not None
            # kept in the storage's fp16: the depth encoder converts only the distinct stacks it encodes
            obs[DEPTH_HISTORY] = gather_history(self.depth_frames, depth_index, columns)
        hidden = self.initial_hidden[:, columns]
        assert self.distribution_params is not None
        return RolloutStorage.Batch(
            observations=obs,  # type: ignore[arg-type]
            actions=self.actions[:, columns],
            values=self.values[:, columns],
            advantages=self.advantages[:, columns],
            returns=self.returns[:, columns],
            old_actions_log_prob=self.actions_log_prob[:, columns],
            old_distribution_params=tuple(p[:, columns] for p in self.distribution_params),
            hidden_states=(hidden, None),
            dones=self.dones[:, columns, 0].bool(),
        )

    # ---- accounting ----------------------------------------------------------------------------
    def nbytes_by_buffer(self) -> dict[str, int]:
        """Bytes held per buffer (distribution params counted once the first transition is in)."""
        sizes = {k: v.numel() * v.element_size() for k, v in self.observations.items()}
        for name in ("rewards", "actions", "dones", "values", "actions_log_prob", "returns", "advantages",
                     "proprio_frames", "depth_frames", "initial_hidden", "episode_start_carry"):
            value = getattr(self, name)
            if value is not None:
                sizes[name] = value.numel() * value.element_size()
        for i, p in enumerate(self.distribution_params or ()):
            sizes[f"distribution_param_{i}"] = p.numel() * p.element_size()
        return sizes

    def bytes_per_sample(self) -> float:
        """Stored bytes per env step (frame prefix and GRU state amortised over the rollout)."""
        return sum(self.nbytes_by_buffer().values()) / (self.num_envs * self.num_transitions_per_env)
