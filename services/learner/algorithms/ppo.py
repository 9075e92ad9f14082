"""PPO of rsl-rl with PRIOR's state-estimator loss in the same single-stage update.

How the estimator is trained: **a weighted extra term in PPO's own optimiser**,

    loss = surrogate + c_v * value - c_e * entropy + c_est * (MSE(v) + MSE(o_{t+1}) + MSE(m)),

one backward pass, one Adam over actor (estimator included) and critic. Why:
- the paper trains single-stage and end to end ("perception and control co-evolve"): PPO's
  gradient reaches the encoders and GRU through e_t, so the estimator's parameters get both
  gradients anyway; one optimiser keeps their Adam statistics in one place;
- e_t drives the action distribution, so the KL-adaptive step size must govern the estimator too;
  a separate optimiser at a fixed rate could move the policy past the KL target unseen;
- the estimator's gradient norm is clipped on its own (estimator.max_grad_norm), so the supervised
  loss's scale cannot use up the actor's clip budget (actor head and critic are clipped as in rsl-rl).
`estimator.policy_gradient = False` detaches e_t at the actor input (then only L trains it).

Reused from rsl-rl unchanged: __init__ (optimiser, hyper-parameters), the timeout bootstrap of
process_env_step, save/load, train/eval mode, the surrogate/value/entropy formulas and the
adaptive schedule (restated in update, which rsl-rl offers no hook into).
"""

from __future__ import annotations

from collections import defaultdict

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO
from tensordict import TensorDict

from prior_common.config.learner import LearnerConfig

from services.learner.models.actor_critic import PriorActor, PriorCritic
from services.learner.models.mirror import Mirror
from services.learner.models.obs_layout import DEPTH_HISTORY, PHASE, PROPRIO_HISTORY
from services.learner.serving.policy import InferencePolicy, autocast_context
from services.learner.algorithms.storage import PriorRolloutStorage, step_record


class PriorPPO(PPO):
    actor: PriorActor  # type: ignore[assignment]
    critic: PriorCritic  # type: ignore[assignment]
    storage: PriorRolloutStorage

    def __init__(self, actor: PriorActor, critic: PriorCritic, storage: PriorRolloutStorage, policy: InferencePolicy,
                 cfg: LearnerConfig, device: str | torch.device = "cpu") -> None:
        super().__init__(
            actor, critic, storage,  # type: ignore[arg-type]
            num_learning_epochs=cfg.num_learning_epochs, num_mini_batches=cfg.num_mini_batches,
            clip_param=cfg.clip_param, gamma=cfg.gamma, lam=cfg.lam, value_loss_coef=cfg.value_loss_coef,
            entropy_coef=cfg.entropy_coef, learning_rate=cfg.learning_rate, max_grad_norm=cfg.max_grad_norm,
            use_clipped_value_loss=cfg.use_clipped_value_loss, schedule=cfg.schedule, desired_kl=cfg.desired_kl,
            use_mixed_precision=cfg.precision == "bf16", device=str(device),
        )
        self.policy = policy
        self.precision = cfg.precision
        self.estimator_loss_coef = cfg.estimator.loss_coef
        self.symmetry_coef, self.symmetry_columns = cfg.symmetry_coef, cfg.symmetry_columns
        self.mirror = Mirror(device)
        self.estimator_max_grad_norm = cfg.estimator.max_grad_norm
        estimator_ids = {id(p) for p in actor.estimator.parameters()}
        self._estimator_params = list(actor.estimator.parameters())
        self._actor_head_params = [p for p in actor.parameters() if id(p) not in estimator_ids]

    # ---- rollout ---------------------------------------------------------------------------------
    def act(self, obs: TensorDict) -> torch.Tensor:
        """Sample actions through the InferencePolicy and record the transition."""
        hidden_in = self.policy.hidden
        actions = self.policy.act(obs, stochastic=True)
        with torch.no_grad(), autocast_context(self.device, self.precision):
            values = self.critic(obs.to(self.device))
        self.transition.hidden_states = (hidden_in, None)
        self.transition.actions = actions
        self.transition.values = values
        self.transition.actions_log_prob = self.actor.get_output_log_prob(actions).detach()
        self.transition.distribution_params = tuple(p.detach() for p in self.actor.output_distribution_params)
        self.transition.observations = obs
        return actions

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        """Record the step with the estimator's next-step target, then restart histories of done envs."""
        assert self.transition.observations is not None
        done = dones.to(self.device).reshape(-1).bool()
        self.transition.observations = step_record(self.transition.observations, obs, done,
                                                   self.policy.depth_history is not None)
        super().process_env_step(obs, rewards.to(self.device), done, extras)
        self.policy.mark_done(done)

    def compute_returns(self, obs: TensorDict) -> None:
        """rsl-rl's GAE, with the critic on the model device and the storage on the host."""
        st = self.storage
        with torch.no_grad(), autocast_context(self.device, self.precision):
            last_values = self.critic(obs.to(self.device)).to(st.device)
        st.compute_gae(last_values, self.gamma, self.lam)
        if not self.normalize_advantage_per_mini_batch:
            st.advantages = (st.advantages - st.advantages.mean()) / (st.advantages.std() + 1e-8)

    # ---- update ----------------------------------------------------------------------------------
    def update(self) -> dict[str, float]:
        """PPO epochs over recurrent column mini-batches with the estimator loss added.
        Returns means over mini-batches: surrogate, value, entropy, kl, estimator/<term>, and the
        final learning_rate and mean action_std."""
        sums: dict[str, float] = defaultdict(float)
        num_updates = 0
        for batch in self.storage.recurrent_mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            obs = batch.observations.to(self.device)  # type: ignore[union-attr]
            actions, advantages = batch.actions.to(self.device), batch.advantages.to(self.device).squeeze(-1)
            old_values, returns = batch.values.to(self.device), batch.returns.to(self.device)
            old_log_prob = batch.old_actions_log_prob.to(self.device).squeeze(-1)
            old_params = tuple(p.to(self.device) for p in batch.old_distribution_params)
            hidden = batch.hidden_states[0].to(self.device)  # type: ignore[union-attr]
            dones = batch.dones.to(self.device)  # type: ignore[union-attr]
            if self.normalize_advantage_per_mini_batch:
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

            with autocast_context(self.device, self.precision):
                mirrored_means = self._actor_pass(obs, hidden, dones)
                values = self.critic(obs)
                assert self.actor.estimate is not None
                estimator_terms = self.actor.estimator.losses(self.actor.estimate, obs)
            log_prob = self.actor.get_output_log_prob(actions)
            entropy = self.actor.output_entropy.mean()
            kl = self._adapt_learning_rate(old_params, self.actor.output_distribution_params)

            ratio = torch.exp(log_prob - old_log_prob)
            surrogate = torch.max(-advantages * ratio,
                                  -advantages * ratio.clamp(1.0 - self.clip_param, 1.0 + self.clip_param)).mean()
            if self.use_clipped_value_loss:
                clipped = old_values + (values - old_values).clamp(-self.clip_param, self.clip_param)
                value_loss = torch.max((values - returns).pow(2), (clipped - returns).pow(2)).mean()
            else:
                value_loss = (returns - values).pow(2).mean()
            loss = (surrogate + self.value_loss_coef * value_loss - self.entropy_coef * entropy
                    + self.estimator_loss_coef * estimator_terms["total"])
            if mirrored_means is not None:
                with autocast_context(self.device, self.precision):
                    mirror_loss = self._symmetry_loss(obs, dones, mirrored_means)
                loss = loss + self.symmetry_coef * mirror_loss
                sums["symmetry"] += mirror_loss.item()

            self.optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self._estimator_params, self.estimator_max_grad_norm)
            nn.utils.clip_grad_norm_(self._actor_head_params, self.max_grad_norm)
            nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.optimizer.step()

            num_updates += 1
            sums["surrogate"] += surrogate.item()
            sums["value"] += value_loss.item()
            sums["entropy"] += entropy.item()
            sums["kl"] += kl
            for name, term in estimator_terms.items():
                sums[f"estimator/{name}"] += term.item()
        self.storage.clear()
        stats = {name: total / max(num_updates, 1) for name, total in sums.items()}
        stats["learning_rate"] = self.learning_rate
        stats["action_std"] = self.actor.output_std.mean().item()
        return stats

    def _actor_keys(self) -> list[str]:
        return ([PROPRIO_HISTORY, PHASE] + ([DEPTH_HISTORY] if self.actor.estimator.uses_depth else [])
                + list(self.actor.privileged_keys))

    def mirror_observations(self, obs: TensorDict) -> TensorDict:
        """The actor inputs of the mirrored robot: proprio history through the mirror map, phase half a
        cycle on, depth flipped left-right (the camera sits on the sagittal plane)."""
        mirrored = self.mirror.observation({key: obs[key] for key in self._actor_keys()})
        return TensorDict(mirrored, batch_size=obs.batch_size, device=obs.device)

    def _mirror_columns(self, obs: TensorDict) -> int:
        """How many of the mini-batch's rollout columns the mirror loss runs on (learner.symmetry_columns,
        for the update time; the columns are shuffled, so the first ones are a random share)."""
        return max(1, round(obs.batch_size[1] * self.symmetry_columns))

    def _actor_pass(self, obs: TensorDict, hidden: torch.Tensor, dones: torch.Tensor) -> torch.Tensor | None:
        """The actor over the mini-batch's columns from their stored GRU states (sets the action
        distribution and the estimate of those) and, with the mirror loss on, in the same call the
        mirrored robot's first `_mirror_columns` columns from a zero state; returns their action means
        (None with the mirror loss off). One pass over n + c columns instead of a second over c: the
        same values from one wider call instead of two (a quarter of 96 columns is a narrow matrix)."""
        if self.symmetry_coef <= 0:
            self.actor(obs, hidden_state=hidden, stochastic_output=True, dones=dones)
            return None
        n, columns = obs.batch_size[1], self._mirror_columns(obs)
        with torch.autocast(torch.device(self.device).type, enabled=False):  # a plain concatenation of the stored
            inputs = torch.cat([obs.select(*self._actor_keys()),  # dtypes (bf16 autocast refuses the fp16 depth)
                                self.mirror_observations(obs[:, :columns])], dim=1)
        zero = self.actor.estimator.initial_hidden(columns, self.device).to(hidden.dtype)
        means = self.actor.mlp(self.actor.get_latent(inputs, hidden_state=torch.cat([hidden, zero], dim=1),
                                                     dones=torch.cat([dones, dones[:, :columns]], dim=1))).float()
        assert self.actor.estimate is not None and self.actor.distribution is not None
        self.actor.estimate = self.actor.estimate[:, :n]
        self.actor.distribution.update(means[:, :n])
        return means[:, n:]

    def _symmetry_loss(self, obs: TensorDict, dones: torch.Tensor,
                       mirrored_means: torch.Tensor | None = None) -> torch.Tensor:
        """MSE between M(π_mean(M o)) and π_mean(o) over the first `_mirror_columns` of the mini-batch's
        rollout columns (M: mirror). Both passes start their GRU from zero: the stored state belongs to
        the unmirrored stream, and a target from it would pay the mirrored pass for ignoring what the
        GRU remembers. `mirrored_means`: π_mean(M o) from `_actor_pass`; None runs that pass here. Call
        after the estimator loss: these passes overwrite the actor's stored estimate."""
        columns = mirrored_means.shape[1] if mirrored_means is not None else self._mirror_columns(obs)
        obs, dones = obs[:, :columns], dones[:, :columns]
        hidden = self.actor.estimator.initial_hidden(columns, self.device)
        with torch.no_grad():
            target = self.actor.mlp(self.actor.get_latent(obs, hidden_state=hidden, dones=dones)).float()
        if mirrored_means is None:
            mirrored_means = self.actor.mlp(self.actor.get_latent(self.mirror_observations(obs), hidden_state=hidden,
                                                                  dones=dones)).float()
        return (self.mirror.actions(mirrored_means) - target).pow(2).mean()

    def _adapt_learning_rate(self, old_params: tuple[torch.Tensor, ...], new_params: tuple[torch.Tensor, ...]) -> float:
        """rsl-rl's KL-adaptive schedule (single process); returns the mean KL of the mini-batch."""
        with torch.inference_mode():
            kl_mean = self.actor.get_kl_divergence(old_params, new_params).mean().item()
        if self.desired_kl is not None and self.schedule == "adaptive":
            if kl_mean > self.desired_kl * 2.0:
                self.learning_rate = max(1e-5, self.learning_rate / 1.5)
            elif 0.0 < kl_mean < self.desired_kl / 2.0:
                self.learning_rate = min(1e-2, self.learning_rate * 1.5)
            for group in self.optimizer.param_groups:
                group["lr"] = self.learning_rate
        return kl_mean
