"""Observation histories o_t^{H1} and d_t^{H2}, in the two places they are formed.

Both follow one rule at episode boundaries: **a frame from before a reset is replaced by the first
frame of the new episode** (the stack of a fresh episode is its first frame repeated). Zeros would
be an input the policy never sees in the middle of an episode; repeating the first frame is what
a deployed robot can do at start-up, and it is what InferencePolicy and the ONNX user do.

- `FrameHistory`: rolling per-env stacks for acting (training rollouts, eval, the policy API).
- `episode_starts` / `history_index` / `gather_history`: the rollout storage keeps every frame once
  and rebuilds the same stacks by index at update time (tests check that both agree).

Time in the storage runs over an extended axis: `prefix = H - 1` frames carried over from the
previous rollout, then the rollout's T frames. Rollout step t is extended index prefix + t.
"""

from __future__ import annotations

import torch


class FrameHistory:
    """The last `length` frames per env, oldest first; `push` returns (N, length, *frame_shape)."""

    def __init__(self, num_envs: int, length: int, frame_shape: tuple[int, ...], dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu") -> None:
        self.frames = torch.zeros(num_envs, length, *frame_shape, dtype=dtype, device=device)

    def push(self, frame: torch.Tensor, new_episode: torch.Tensor) -> torch.Tensor:
        """Append this step's frame (N, *frame_shape); envs flagged `new_episode` restart their stack."""
        frame = frame.to(self.frames.device, self.frames.dtype)
        self.frames = torch.cat([self.frames[:, 1:], frame.unsqueeze(1)], dim=1)
        if bool(new_episode.any()):
            self.frames[new_episode] = frame[new_episode].unsqueeze(1).expand_as(self.frames[new_episode])
        return self.frames


def episode_starts(dones: torch.Tensor, carry: torch.Tensor) -> torch.Tensor:
    """Rollout step at which each (t, env)'s episode began: (T, N) long.

    dones (T, N) bool: done after step t (so step t + 1 is a new episode's first frame).
    carry (N,) long, <= 0: start of the episode running at step 0, from the previous rollout
    (0 when step 0 is itself a first frame)."""
    steps, num_envs = dones.shape
    marks = torch.full((steps, num_envs), torch.iinfo(torch.long).min, dtype=torch.long, device=dones.device)
    step_ids = torch.arange(1, steps, device=dones.device).unsqueeze(1).expand(-1, num_envs)
    marks[1:] = torch.where(dones[:-1], step_ids, marks[1:])
    return torch.maximum(marks.cummax(dim=0).values, carry.unsqueeze(0))


def history_index(starts: torch.Tensor, length: int) -> torch.Tensor:
    """Extended-axis indices (T, N, length), oldest first, of the stacks at every step."""
    steps = starts.shape[0]
    prefix = length - 1
    t = torch.arange(steps, device=starts.device).view(steps, 1, 1)
    lag = torch.arange(length - 1, -1, -1, device=starts.device).view(1, 1, length)
    source = torch.maximum(t - lag, starts.unsqueeze(-1)).clamp_min(-prefix)
    return source + prefix


def gather_history(frames: torch.Tensor, index: torch.Tensor, columns: torch.Tensor) -> torch.Tensor:
    """Stacks (T, n, length, *frame_shape) of env `columns` (n,) from frames (prefix + T, N, *frame_shape)
    and the full index (T, N, length) of `history_index`."""
    env = torch.arange(columns.numel(), device=frames.device).view(1, -1, 1)
    return frames[:, columns][index[:, columns], env]
