"""Where the learner's torch threads go (learner.num_threads, learner.update_threads).

Collection alternates policy inference with the sim's own thread pool (an in-process LocomotionEnv, or
sim servers on the same machine), so torch keeps to num_threads there: its OpenMP workers would
otherwise compete with the sim's. While the learner updates in turn the sim waits, so the update may
take more threads: update_threads (None: num_threads). With learner.overlap the update runs beside the
next collection and keeps num_threads. Not the default: on the 2-core machines here a second thread
did not pay for the depth presets' update (fp32 ≈ 1.1×, bf16 ≈ 0.93×; README, "Where the update's time goes").
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

from prior_common.config.learner import LearnerConfig


def update_threads(cfg: LearnerConfig) -> int | None:
    """The update's torch threads; None: as collection has them (num_threads)."""
    if cfg.overlap:
        return None
    return cfg.update_threads


@contextmanager
def torch_threads(count: int | None) -> Iterator[None]:
    """torch's intra-op threads set to `count` inside, restored after (None: unchanged)."""
    before = torch.get_num_threads()
    if count is None or count == before:
        yield
        return
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(before)
