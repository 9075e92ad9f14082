"""learner.overlap: collect rollout k + 1 while the update runs on rollout k (runner.py `_learn_overlapped`).

With the sim servers in other processes or on other machines, the learner's update and the servers'
stepping need not take turns: the servers step the next rollout with the previous weights while the
learner updates, one iteration of policy lag (as in Sample Factory and IMPALA-style learners; PPO's
ratio clip bounds the step from the behaviour policy).

`LaggedActing` is the acting side. Its `view` is a shallow copy of the algorithm (PriorPPO or
PriorDistillation) whose rollout methods — act, process_env_step, compute_returns — run unchanged on
  - a copy of the actor and critic, loaded with the live weights before every rollout (`begin`); a
    rollout collected beside an update therefore acts with the weights from before it, and what it
    stores (actions, log-probs, distribution parameters, values, the GRU state entering step 0) is that
    behaviour policy's: the update's ratio is π_new / π_behaviour and its KL is measured from it;
  - its own InferencePolicy on that copy (proprio/depth histories, GRU state), which carries on from
    rollout to rollout as the live one does without overlap (only its weights change in between);
  - two rollout storages in turn: the collector writes one while the update reads the other, and each
    continues the one before (storage.continue_from: frame prefix and episode starts), so an update
    sees exactly what a single storage would hold. Cost: one more storage, i.e. bytes_per_sample ×
    num_envs × num_steps_per_env more host memory (`prior bench learner` gives bytes_per_sample).
The update, the optimiser and the checkpoints stay the algorithm's own: the live weights.

The rollout runs on one worker thread (torch ops and Zenoh calls release the GIL). Its exception is
re-raised in the runner's thread by `Future.result()`; `stop` cancels it at its next step (an error
in the update, an interrupt), `close` also ends the thread.
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

import torch
from rsl_rl.storage import RolloutStorage

from services.learner.algorithms.storage import PriorRolloutStorage
from services.learner.serving.policy import InferencePolicy

T = TypeVar("T")


class CollectionCancelled(Exception):
    """The runner stopped a rollout in the middle (see LaggedActing.stop)."""


class LaggedActing:
    def __init__(self, alg: Any) -> None:
        """alg: the runner's PriorPPO or PriorDistillation (before any forward pass: its models are deep-copied)."""
        self.alg = alg
        self.actor = copy.deepcopy(alg.actor)
        self.critic = copy.deepcopy(alg.critic)
        for p in (*self.actor.parameters(), *self.critic.parameters()):
            p.requires_grad_(False)  # acting only: the update trains alg's own models
        self.view = copy.copy(alg)  # shares the hyper-parameters; the models, storage and policy are its own
        self.view.actor, self.view.critic = self.actor, self.critic
        self.storages: tuple[PriorRolloutStorage, PriorRolloutStorage] | None = None
        self.cancel = threading.Event()
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="prior-collector")

    @property
    def policy(self) -> InferencePolicy:
        return self.view.policy

    def rebuild(self, storages: tuple[PriorRolloutStorage, PriorRolloutStorage], policy: InferencePolicy) -> None:
        """New buffers for a new membership: two storages of the same envs and a policy on `self.actor`."""
        self.storages = storages
        self.view.storage = storages[0]
        self.view.policy = policy  # (distillation: also a fresh teacher policy for the view)
        self.view.transition = RolloutStorage.Transition()

    def begin(self) -> Any:
        """Before a rollout, in the runner's thread with nothing running: the live weights into the copies
        and, when the last rollout filled the current storage (the update takes that one), the other
        storage continuing from it. Returns the view to collect with."""
        with torch.no_grad():
            for acting, live in ((self.actor, self.alg.actor), (self.critic, self.alg.critic)):
                acting.load_state_dict(live.state_dict())
                acting.train(live.training)
        assert self.storages is not None, "rebuild() first"
        current = self.view.storage
        if current.step == current.num_transitions_per_env:
            following = self.storages[1] if current is self.storages[0] else self.storages[0]
            following.continue_from(current)
            self.view.storage = following
        return self.view

    def submit(self, fn: Callable[..., T], *args: Any) -> Future[T]:
        """Run fn(*args) on the collector thread."""
        return self._worker.submit(fn, *args)

    def check_cancelled(self) -> None:
        """Called by the collection loop at every step."""
        if self.cancel.is_set():
            raise CollectionCancelled("rollout stopped by the runner")

    def stop(self, future: Future | None) -> None:
        """Cancel a running rollout and wait for it to end (its exception, if any, is dropped: the caller
        is already handling one)."""
        if future is None:
            return
        self.cancel.set()
        future.exception()  # waits; returns the rollout's exception instead of raising it
        self.cancel.clear()

    def close(self) -> None:
        self.cancel.set()
        self._worker.shutdown(wait=True)
