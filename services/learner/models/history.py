"""Observation histories o_t^{H1} and d_t^{H2}, in the two places they are formed.

Both follow one rule at episode boundaries: **a frame from before a reset is replaced by the first
frame of the new episode** (the stack of a fresh episode is its first frame repeated). Zeros would
be an input the policy never sees in the middle of an episode; repeating the first frame is what
a deployed robot can do at start-up, and it is what InferencePolicy and the ONNX user do.

The depth stack d^{H2} holds **distinct camera frames**: the camera refreshes at 30 Hz and control
runs at 50 Hz, so the env repeats a frame (bit for bit, noise included) until the next one comes; a
frame equal to the newest one in the stack is the same camera frame and is not pushed (`distinct`).
Without this about 40 % of 2-frame stacks would hold one frame twice. A deployed robot does the same
with its camera's frames (DEPLOY.md).

- `FrameHistory`: rolling per-env stacks for acting (training rollouts, eval, the policy API).
- `episode_starts` / `history_index` / `distinct_history_index` / `gather_history`: the rollout
  storage keeps every step's frame once and rebuilds the same stacks by index at update time
  (tests check that both agree).

Time in the storage runs over an extended axis: `prefix = H - 1` frames carried over from the
previous rollout, then the rollout's T frames. Rollout step t is extended index prefix + t.
"""

from __future__ import annotations

import torch


class FrameHistory:
    """The last `length` frames per env, oldest first; `push` returns (N, length, *frame_shape)."""

    def __init__(self, num_envs: int, length: int, frame_shape: tuple[int, ...], dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu", distinct: bool = False) -> None:
        self.frames = torch.zeros(num_envs, length, *frame_shape, dtype=dtype, device=device)
        self.distinct = distinct  # push only frames that differ from the newest one (camera frames)

    def push(self, frame: torch.Tensor, new_episode: torch.Tensor) -> torch.Tensor:
        """Append this step's frame (N, *frame_shape); envs flagged `new_episode` restart their stack."""
        frame = frame.to(self.frames.device, self.frames.dtype)
        shifted = torch.cat([self.frames[:, 1:], frame.unsqueeze(1)], dim=1)
        if self.distinct:
            fresh = (frame != self.frames[:, -1]).flatten(1).any(1)
            shifted = torch.where(fresh.view(-1, *[1] * (shifted.dim() - 1)), shifted, self.frames)
        self.frames = shifted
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


def distinct_history_index(frames: torch.Tensor, starts: torch.Tensor, length: int) -> torch.Tensor:
    """Extended-axis indices (T, N, length), oldest first, of the stacks of distinct frames at every step.

    frames (prefix + T, N, ...): every step's frame; a step whose frame equals the previous step's
    repeats it. The frame before the newest frame's first step is the previous distinct one, and so on,
    never reaching before the episode's start (a fresh episode repeats its first frame, as FrameHistory
    does). The prefix must hold (length - 1) × the longest repeat (storage.DEPTH_MAX_REPEAT)."""
    total, steps = frames.shape[0], starts.shape[0]
    prefix = total - steps
    differs = (frames[1:] != frames[:-1]).flatten(2).any(-1)  # (prefix + T - 1, N)
    new = torch.cat([torch.ones_like(differs[:1]), differs], dim=0)
    t = torch.arange(steps, device=starts.device).unsqueeze(1)
    new[prefix:] |= starts == t  # an episode's first frame is new
    position = torch.arange(total, device=frames.device).unsqueeze(1).expand_as(new)
    newest = torch.where(new, position, torch.zeros_like(position)).cummax(dim=0).values  # first step of each frame
    floor = (starts + prefix).clamp_min(0)
    j = (t + prefix).expand(-1, starts.shape[1])
    index = [j]
    for _ in range(length - 1):
        j = torch.maximum(newest.gather(0, j) - 1, floor)
        index.insert(0, j)
    return torch.stack(index, dim=-1)


def gather_history(frames: torch.Tensor, index: torch.Tensor, columns: torch.Tensor) -> torch.Tensor:
    """Stacks (T, n, length, *frame_shape) of env `columns` (n,) from frames (prefix + T, N, *frame_shape)
    and the full index (T, N, length) of `history_index`."""
    env = torch.arange(columns.numel(), device=frames.device).view(1, -1, 1)
    return frames[:, columns][index[:, columns], env]
