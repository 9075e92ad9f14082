"""DAgger distillation (learner.algorithm = "distillation"): a student learns a frozen teacher's actions
on the states it visits itself.

Two uses here: PRIOR's perceptive policy (proprio history + depth -> GRU estimator -> MLP) distilled from
the privileged terrain teacher, which reads the true base velocity and height scan (issue: perceptive
walking on a CPU); and a privileged teacher warm-started from a walking blind policy (flat-blind), so its
PPO on the terrain curriculum starts from a gait instead of the standing-still optimum. Any actor can
teach any actor that reads the same observations.

Per iteration:
  - collection: the student acts (its mean, plus `action_noise_std`), or the teacher for the first
    `teacher_action_iterations` (DAgger's β = 1), through the same InferencePolicy, storage and runner
    as PPO, so remote sim servers and elastic membership work unchanged; the teacher's policy runs at
    every step (its own histories and GRU state; mirror-averaged if its config says so) and its
    action is stored as that state's label;
  - update: over whole rollout columns (the GRU runs over the T steps from the stored state, so the
    gradient length is the rollout length)
        loss = behaviour(student mean, teacher action) + c_est · (MSE(v̂) + MSE(ô_{t+1}) + MSE(m̂))
               + c_v · MSE(V, returns)
    The estimator terms keep e_t's meaning (none for a privileged student); the critic is fitted on
    the student's own returns so a PPO stage from this checkpoint starts with a value function.

rsl-rl's `Distillation` supplies the optimiser and loss set-up and the modes; its step-by-step
generator and stateful models are replaced by the column batches of storage.py.
"""

from __future__ import annotations

from collections import defaultdict

import torch
import torch.nn as nn
from rsl_rl.algorithms import Distillation
from tensordict import TensorDict

from prior_common.config.learner import LearnerConfig

from services.learner.models.actor_critic import PriorActor, PriorCritic
from services.learner.serving.checkpoint import actor_from_checkpoint, load_checkpoint
from services.learner.models.obs_layout import ObsDims
from services.learner.serving.policy import InferencePolicy, autocast_context, make_inference_policy
from services.learner.algorithms.storage import TEACHER_ACTIONS, PriorRolloutStorage, step_record


class PriorDistillation(Distillation):
    student: PriorActor  # type: ignore[assignment]
    teacher: PriorActor  # type: ignore[assignment]
    storage: PriorRolloutStorage

    def __init__(self, actor: PriorActor, critic: PriorCritic, teacher: PriorActor, storage: PriorRolloutStorage,
                 policy: InferencePolicy, cfg: LearnerConfig, device: str | torch.device = "cpu",
                 symmetric_teacher: bool = False) -> None:
        """symmetric_teacher: label with the teacher's mirror-averaged action (its own config's
        symmetric_inference: the policy its evaluation measured). The storage keeps TEACHER_ACTIONS."""
        d = cfg.distillation
        super().__init__(actor, teacher, storage, num_learning_epochs=d.num_learning_epochs,  # type: ignore[arg-type]
                         gradient_length=storage.num_transitions_per_env, learning_rate=d.learning_rate,
                         max_grad_norm=d.max_grad_norm, loss_type=d.loss_type,
                         use_mixed_precision=cfg.precision == "bf16", device=str(device))
        self.actor, self.critic = actor, critic.to(self.device)
        for p in teacher.parameters():
            p.requires_grad_(False)
        # one Adam over the student and the critic (rsl-rl's was over the student only)
        self.optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=d.learning_rate)
        self.symmetric_teacher = symmetric_teacher
        self.precision = cfg.precision
        self.policy = policy  # also builds the teacher's policy for as many envs
        self.num_mini_batches = d.num_mini_batches
        self.teacher_action_iterations = d.teacher_action_iterations
        self.action_noise_std = d.action_noise_std
        self.estimator_loss_coef = cfg.estimator.loss_coef
        self.value_loss_coef = cfg.value_loss_coef
        self.gamma, self.lam = cfg.gamma, cfg.lam
        self.iteration = 0  # set by the runner: which actor drives the env
        with torch.no_grad():  # act with the teacher's exploration noise once fine-tuned with PPO, not the init std
            actor.distribution.std_param.copy_(teacher.distribution.std_param)  # type: ignore[union-attr]

    @property
    def policy(self) -> InferencePolicy:
        return self._policy

    @policy.setter
    def policy(self, policy: InferencePolicy) -> None:  # the runner rebuilds it when membership changes
        self._policy = policy
        self.teacher_policy = make_inference_policy(self.teacher, policy.num_envs, self.device, self.precision,
                                                    symmetric=self.symmetric_teacher)

    @property
    def teacher_acts(self) -> bool:
        return self.iteration < self.teacher_action_iterations

    # ---- rollout (the runner's interface, as PriorPPO's) -------------------------------------------
    def act(self, obs: TensorDict) -> torch.Tensor:
        hidden_in = self.policy.hidden
        student = self.policy.act(obs)  # the student's mean; its histories and GRU state move on
        self._label = self.teacher_policy.act(obs)  # the teacher's, every step (a recurrent teacher keeps its state)
        actions = self._label if self.teacher_acts else student
        if self.action_noise_std > 0:
            actions = actions + self.action_noise_std * torch.randn_like(actions)
        with torch.no_grad(), autocast_context(self.device, self.precision):
            values = self.critic(obs.to(self.device))
        t = self.transition
        t.hidden_states, t.actions, t.values, t.observations = (hidden_in, None), actions, values, obs
        t.actions_log_prob = torch.zeros(actions.shape[0], device=actions.device)
        t.distribution_params = (student, torch.zeros_like(student))
        return actions

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        assert self.transition.observations is not None
        done = dones.to(self.device).reshape(-1).bool()
        self.transition.observations = step_record(self.transition.observations, obs, done,
                                                   self.policy.depth_history is not None)
        self.transition.observations[TEACHER_ACTIONS] = self._label
        rewards = rewards.to(self.device).float()
        time_outs = extras.get("time_outs")
        if time_outs is not None:  # bootstrap time-outs, as rsl-rl's PPO does
            rewards = rewards + self.gamma * (self.transition.values.squeeze(-1)  # type: ignore[union-attr]
                                              * time_outs.to(self.device).float())
        self.transition.rewards, self.transition.dones = rewards, done
        self.storage.add_transition(self.transition)
        self.transition.clear()
        self.policy.mark_done(done)
        self.teacher_policy.mark_done(done)

    def compute_returns(self, obs: TensorDict) -> None:
        with torch.no_grad(), autocast_context(self.device, self.precision):
            last_values = self.critic(obs.to(self.device)).to(self.storage.device)
        self.storage.compute_gae(last_values, self.gamma, self.lam)

    # ---- update ------------------------------------------------------------------------------------
    def update(self) -> dict[str, float]:
        """Epochs over column mini-batches; returns means of behaviour, value and estimator/<term>,
        the action error to the teacher (RMS, rad of action units), learning_rate and action_std."""
        sums: dict[str, float] = defaultdict(float)
        count = 0
        for batch in self.storage.recurrent_mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            obs = batch.observations.to(self.device)  # type: ignore[union-attr]
            hidden = batch.hidden_states[0].to(self.device)  # type: ignore[union-attr]
            dones = batch.dones.to(self.device)  # type: ignore[union-attr]
            returns = batch.returns.to(self.device)
            target = obs[TEACHER_ACTIONS]
            with autocast_context(self.device, self.precision):
                mean = self.actor(obs, hidden_state=hidden, dones=dones).float()
                values = self.critic(obs)
                assert self.actor.estimate is not None
                estimator_terms = self.actor.estimator.losses(self.actor.estimate, obs)
            behaviour = self.loss_fn(mean, target)
            value_loss = (values.float() - returns).pow(2).mean()
            loss = behaviour + self.estimator_loss_coef * estimator_terms["total"] + self.value_loss_coef * value_loss
            self.optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.optimizer.step()
            count += 1
            sums["behavior"] += behaviour.item()
            sums["action_error"] += (mean - target).pow(2).mean().sqrt().item()
            sums["value"] += value_loss.item()
            for name, term in estimator_terms.items():
                sums[f"estimator/{name}"] += term.item()
        self.storage.clear()
        stats = {name: total / max(count, 1) for name, total in sums.items()}
        stats["learning_rate"] = self.learning_rate
        stats["action_std"] = self.actor.distribution.std_param.mean().item()  # type: ignore[union-attr]
        stats["teacher_acts"] = float(self.teacher_acts)
        return stats

    # ---- checkpoints (PPO's layout: the student is the checkpoint's actor) -----------------------------
    def save(self) -> dict:
        return {"actor_state_dict": self.actor.state_dict(), "critic_state_dict": self.critic.state_dict(),
                "optimizer_state_dict": self.optimizer.state_dict(), "teacher_state_dict": self.teacher.state_dict()}

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        load_cfg = load_cfg or {"actor": True, "critic": True, "optimizer": True, "iteration": True}
        if load_cfg.get("actor"):
            self.actor.load_state_dict(loaded_dict["actor_state_dict"], strict=strict)
        if load_cfg.get("critic"):
            self.critic.load_state_dict(loaded_dict["critic_state_dict"], strict=strict)
        if load_cfg.get("optimizer") and "teacher_state_dict" in loaded_dict:  # a distillation checkpoint
            self.optimizer.load_state_dict(loaded_dict["optimizer_state_dict"])
        return bool(load_cfg.get("iteration", False))

    def train_mode(self) -> None:
        self.actor.train()
        self.critic.train()
        self.teacher.eval()


def load_teacher(name_or_path: str | None, student_dims: ObsDims,
                 device: torch.device | str = "cpu") -> tuple[PriorActor, LearnerConfig]:
    """The frozen teacher of learner.distillation.teacher, checked against the student's observations."""
    from services.learner.serving.shipped import resolve_checkpoint

    if not name_or_path:
        raise ValueError("learner.algorithm 'distillation' needs learner.distillation.teacher (a checkpoint, run "
                         "folder or shipped policy)")
    path = resolve_checkpoint(name_or_path)
    teacher, cfg, dims = actor_from_checkpoint(load_checkpoint(path, map_location="cpu"))
    fields = ["proprio", "phase", "num_actions"] + (["height_scan", "base_lin_vel"] if teacher.privileged_keys else [])
    if teacher.estimator.uses_depth:
        fields.append("depth")
    for field in fields:
        if getattr(dims, field) != getattr(student_dims, field):
            raise ValueError(f"teacher {name_or_path!r} was trained on {field} {getattr(dims, field)}, the student's "
                             f"env gives {getattr(student_dims, field)}")
    return teacher.to(device).eval(), cfg
