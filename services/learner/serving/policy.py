"""The one inference path: observation dict -> actions, for training rollouts, eval and the policy API.

`InferencePolicy` holds, per env, the proprio history (H1 x 45, fp32), the depth history
(H2 x H x W, fp16, the storage's dtype, so that acting and the update see identical inputs) and the
GRU state (1, N, G). Episode boundaries follow history.py: after a done, the next observation's
frames fill the whole stack and the GRU state restarts from zeros.

ONNX export (export.py) runs the same PriorActor.latent_from + MLP head on explicit inputs; a
deployment keeps the histories and h_in/h_out itself, exactly as this class does.

`SymmetricPolicy` (learner.symmetric_inference) averages the action with the mirrored robot's:
a = ½ (π(o) + M π(M o)), M the left/right mirror (mirror.py), the mirrored
stream with its own histories and GRU state. The result is exactly mirror-equivariant, so it walks
straight when commanded straight; for a policy trained with the mirror loss (nearly equivariant
already) it only removes the leftover asymmetry. Twice the inference cost; deterministic only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import nullcontext

import numpy as np
import torch
from tensordict import TensorDict

from services.learner.models.actor_critic import PriorActor
from services.learner.models.history import FrameHistory
from services.learner.models.mirror import Mirror
from services.learner.models.obs_layout import DEPTH, DEPTH_HISTORY, PHASE, PROPRIO, PROPRIO_HISTORY
from services.learner.algorithms.storage import DEPTH_STORAGE_DTYPE
from services.learner.precision import resolve_precision


def autocast_context(device: torch.device | str, precision: str):
    """torch.autocast(bfloat16) for "bf16", a no-op for "fp32"; "auto" as resolve_precision decides."""
    if precision == "auto":
        precision = resolve_precision(precision, device)
    if precision == "bf16":
        return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)
    return nullcontext()


class InferencePolicy:
    def __init__(self, actor: PriorActor, num_envs: int, device: torch.device | str = "cpu",
                 precision: str = "fp32") -> None:
        self.actor = actor
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.precision = resolve_precision(precision, self.device) if precision == "auto" else precision
        dims, estimator = actor.dims, actor.estimator
        self.proprio_history = FrameHistory(num_envs, estimator.proprio_history_length, (dims.proprio,),
                                            device=self.device)
        self.depth_history: FrameHistory | None = None
        if estimator.uses_depth:
            assert dims.depth is not None
            self.depth_history = FrameHistory(num_envs, estimator.depth_history_length, dims.depth,
                                              dtype=DEPTH_STORAGE_DTYPE, device=self.device, distinct=True)
        self.hidden = estimator.initial_hidden(num_envs, self.device)
        self.new_episode = torch.ones(num_envs, dtype=torch.bool, device=self.device)
        self.estimate: torch.Tensor | None = None  # e_t of the last act, (N, 163)
        self.last_inputs: TensorDict | None = None  # the actor input of the last act (histories, phase)

    # ---- episode bookkeeping -------------------------------------------------------------------
    def reset(self, env_ids: Sequence[int] | torch.Tensor | None = None) -> None:
        """Forget the history and GRU state of these envs (all if None); their next obs starts fresh."""
        if env_ids is None:
            env_ids = torch.arange(self.num_envs, device=self.device)
        env_ids = torch.as_tensor(env_ids, dtype=torch.long, device=self.device)
        self.new_episode[env_ids] = True
        self.hidden[:, env_ids] = 0.0

    def mark_done(self, dones: torch.Tensor) -> None:
        """After env.step: envs with done=True begin a new episode at the next observation."""
        done = torch.as_tensor(dones, device=self.device).reshape(-1).bool()
        self.new_episode |= done
        self.hidden[:, done] = 0.0

    # ---- acting --------------------------------------------------------------------------------
    def inputs(self, obs: Mapping[str, torch.Tensor | np.ndarray]) -> TensorDict:
        """Push this step's frames and return the actor's input (proprio/depth histories, phase)."""
        proprio = torch.as_tensor(obs[PROPRIO], device=self.device, dtype=torch.float32)
        stacks = {PROPRIO_HISTORY: self.proprio_history.push(proprio, self.new_episode),
                  PHASE: torch.as_tensor(obs[PHASE], device=self.device, dtype=torch.float32)}
        if self.depth_history is not None:
            depth = torch.as_tensor(obs[DEPTH], device=self.device)
            stacks[DEPTH_HISTORY] = self.depth_history.push(depth, self.new_episode).float()
        for key in self.actor.privileged_keys:  # the teacher's true base velocity and height scan
            stacks[key] = torch.as_tensor(obs[key], device=self.device, dtype=torch.float32)
        self.new_episode[:] = False
        return TensorDict(stacks, batch_size=[self.num_envs], device=self.device)

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor | np.ndarray], stochastic: bool = False) -> torch.Tensor:
        """Actions (N, 12): the Gaussian mean, or a sample when `stochastic` (PPO rollouts).
        Leaves the distribution of this step in `actor` (log-probs for PPO) and e_t in `estimate`."""
        inputs = self.last_inputs = self.inputs(obs)
        with autocast_context(self.device, self.precision):
            actions = self.actor(inputs, hidden_state=self.hidden, stochastic_output=stochastic)
        assert self.actor.hidden_out is not None and self.actor.estimate is not None
        self.hidden = self.actor.hidden_out
        self.estimate = self.actor.estimate.float()
        return actions

    def __call__(self, obs: Mapping[str, torch.Tensor | np.ndarray]) -> np.ndarray:
        """Deterministic actions as a float32 numpy array, for numpy envs and the policy API."""
        return self.act(obs).cpu().numpy().astype(np.float32)

    # ---- estimates of the last step ----------------------------------------------------------------
    def velocity_estimate(self, env_ids: Sequence[int] | torch.Tensor | None = None) -> torch.Tensor:
        """v_hat (n, 3), base frame, m/s."""
        assert self.estimate is not None, "act() first"
        v_hat, _, _ = self.actor.estimator.split(self._rows(self.estimate, env_ids))
        return v_hat

    @torch.no_grad()
    def height_scan_estimate(self, env_ids: Sequence[int] | torch.Tensor | None = None) -> torch.Tensor | None:
        """m_hat (n, 187) in the height_scan's units; None without height estimation."""
        assert self.estimate is not None, "act() first"
        return self.actor.estimator.decode_height(self._rows(self.estimate, env_ids))

    @property
    def learns_height_scan(self) -> bool:
        """m_hat is the estimator's reconstruction (PRIOR's actor with height estimation), not the true scan
        the teacher reads or nothing."""
        return getattr(self.actor.estimator, "height_decoder", None) is not None

    def _rows(self, x: torch.Tensor, env_ids: Sequence[int] | torch.Tensor | None) -> torch.Tensor:
        if env_ids is None:
            return x
        return x[torch.as_tensor(env_ids, dtype=torch.long, device=x.device)]


class SymmetricPolicy(InferencePolicy):
    """Mirror-averaged deterministic inference (module docstring). Estimates, last_inputs and the
    episode bookkeeping are the unmirrored stream's; the mirrored one follows the same resets."""

    def __init__(self, actor: PriorActor, num_envs: int, device: torch.device | str = "cpu",
                 precision: str = "fp32") -> None:
        super().__init__(actor, num_envs, device, precision)
        self.mirrored = InferencePolicy(actor, num_envs, device, precision)  # the mirrored robot's stream
        self.mirror = Mirror(self.device)

    def reset(self, env_ids: Sequence[int] | torch.Tensor | None = None) -> None:
        super().reset(env_ids)
        self.mirrored.reset(env_ids)

    def mark_done(self, dones: torch.Tensor) -> None:
        super().mark_done(dones)
        self.mirrored.mark_done(dones)

    def mirrored_observation(self, obs: Mapping[str, torch.Tensor | np.ndarray]) -> dict[str, torch.Tensor]:
        """The observation of the mirrored robot (the frames the actor reads)."""
        keys = [PROPRIO, PHASE] + ([DEPTH] if self.depth_history is not None else []) + list(self.actor.privileged_keys)
        return self.mirror.observation({key: torch.as_tensor(obs[key], device=self.device) for key in keys})

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor | np.ndarray], stochastic: bool = False) -> torch.Tensor:
        if stochastic:
            raise ValueError("SymmetricPolicy acts deterministically; PPO rollouts sample from InferencePolicy")
        actions = super().act(obs)
        mirrored = self.mirrored.act(self.mirrored_observation(obs))
        return 0.5 * (actions + self.mirror.actions(mirrored))


def make_inference_policy(actor: PriorActor, num_envs: int, device: torch.device | str = "cpu",
                          precision: str = "fp32", symmetric: bool = False) -> InferencePolicy:
    """The deterministic policy of eval, play and the policy API: mirror-averaged when `symmetric`."""
    return (SymmetricPolicy if symmetric else InferencePolicy)(actor, num_envs, device, precision)
