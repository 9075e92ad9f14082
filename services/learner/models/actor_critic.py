"""Asymmetric actor-critic of PRIOR on rsl-rl's MLPModel.

Actor: [o_t (45), e_t (163), phase (1)] = 209 -> MLP [512, 256, 128] -> 12 joint-position offsets,
Gaussian with a learnable state-independent std (rsl-rl's GaussianDistribution). e_t comes from
the state estimator, which lives inside the actor, so PPO and the estimator loss train it in one pass.

Critic: [v_t (3), o_t (45), m_t (187), phase (1)] -> MLP -> V (privileged, not recurrent).

Teacher (learner.actor = "privileged", `TeacherActor`): the actor reads what the critic reads,
[o_t, v_t, m_t, phase] (236) -> MLP -> 12, or with learner.proprio_history_length H1 > 1 the last H1
proprio frames in place of o_t (oldest first); its "estimator" is the truth (`PrivilegedState`:
e_t = [v_t, m_t], no parameters), so rollouts, the update, the viewer's m̂ and the mirror loss run
through the same code as PRIOR's actor. `build_actor` picks by the config.
"""

from __future__ import annotations

from itertools import accumulate

import torch
import torch.nn as nn
from rsl_rl.models import MLPModel
from rsl_rl.modules import GaussianDistribution
from tensordict import TensorDict

from prior_common.config.learner import LearnerConfig

from services.learner.models.estimator import VELOCITY_DIM, StateEstimator
from services.learner.models.obs_layout import BASE_LIN_VEL, DEPTH_HISTORY, HEIGHT_SCAN, PHASE, PROPRIO, PROPRIO_HISTORY, ObsDims

CRITIC_KEYS = [BASE_LIN_VEL, PROPRIO, HEIGHT_SCAN, PHASE]


class PriorActor(MLPModel):
    """The policy: state estimator + MLP head + Gaussian.

    Inputs (a TensorDict): `proprio_history` (..., H1, 45) oldest first (its last frame is o_t),
    `depth_history` (..., H2, H, W) when depth is used, `phase` (..., 1).

    Recurrent but stateless: the GRU state goes in as `hidden_state` and the new one is left in
    `hidden_out` (InferencePolicy holds it per env). Two modes, chosen by `dones`:
      - one step: batch [N], hidden_state (1, N, G) or None (zeros);
      - update: batch [T, n] of whole rollout columns, hidden_state (1, n, G) entering step 0 and
        dones (T, n): the state is zeroed after each done, as in the rollout (see storage.py).
    (`masks`, rsl-rl's padded-trajectory argument, is not used.)
    `estimate` keeps the last e_t for the estimator loss and for publishing m_hat.
    """

    is_recurrent: bool = True
    privileged_keys: tuple[str, ...] = ()  # observation keys besides proprio, phase and depth the actor reads

    def __init__(self, dims: ObsDims, cfg: LearnerConfig) -> None:
        self._estimate_dim = cfg.estimate_dim  # read by _get_latent_dim during MLPModel.__init__
        template = TensorDict({PROPRIO: torch.zeros(1, dims.proprio), PHASE: torch.zeros(1, dims.phase)},
                              batch_size=[1])
        distribution = gaussian_cfg(cfg)
        super().__init__(template, {"actor": [PROPRIO, PHASE]}, "actor", dims.num_actions, cfg.actor_hidden_dims,
                         cfg.activation, obs_normalization=False, distribution_cfg=distribution)
        self.dims = dims
        self.estimator = StateEstimator(dims, cfg)
        self.detach_estimate = not cfg.estimator.policy_gradient
        self.estimate: torch.Tensor | None = None
        self.hidden_out: torch.Tensor | None = None

    @property
    def input_dim(self) -> int:
        """209 with the paper's sizes: o_t (45) + e_t (163) + phase (1)."""
        return self._get_latent_dim()

    def _get_latent_dim(self) -> int:
        return self.obs_dim + self._estimate_dim

    def latent_from(self, proprio_history: torch.Tensor, depth_history: torch.Tensor | None, phase: torch.Tensor,
                    hidden_state: torch.Tensor | None, dones: torch.Tensor | None = None) -> torch.Tensor:
        """[o_t, e_t, phase]; also sets `estimate` and (one-step mode) `hidden_out`."""
        latent, self.estimate, self.hidden_out = self.latent_and_estimate(proprio_history, depth_history, phase,
                                                                          hidden_state, dones)
        return latent

    def latent_and_estimate(self, proprio_history: torch.Tensor, depth_history: torch.Tensor | None,
                            phase: torch.Tensor, hidden_state: torch.Tensor | None, dones: torch.Tensor | None = None
                            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Pure version (no stored state; ONNX export): (actor input, e_t, new GRU state or None)."""
        features = self.estimator.encode(proprio_history, depth_history)
        hidden_out = None
        if hidden_state is None:
            hidden_state = self.estimator.initial_hidden(features.shape[-2], features.device)
        if dones is None:
            estimate, hidden_out = self.estimator.step(features, hidden_state)
        else:
            estimate = self.estimator.sequence(features, dones, hidden_state)
        policy_estimate = estimate.detach() if self.detach_estimate else estimate
        latent = torch.cat([proprio_history[..., -1, :], policy_estimate.to(phase.dtype), phase], dim=-1)
        return latent, estimate, hidden_out

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: torch.Tensor | None = None,
                   dones: torch.Tensor | None = None) -> torch.Tensor:
        depth = obs.get(DEPTH_HISTORY) if self.estimator.uses_depth else None
        return self.latent_from(obs[PROPRIO_HISTORY], depth, obs[PHASE], hidden_state, dones)

    def forward(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: torch.Tensor | None = None,
                stochastic_output: bool = False, dones: torch.Tensor | None = None) -> torch.Tensor:
        # As MLPModel.forward, with the action mean cast to fp32 so that log-probs and ratios are
        # computed in full precision under bf16 autocast.
        mean = self.mlp(self.get_latent(obs, masks, hidden_state, dones)).float()
        assert self.distribution is not None
        if stochastic_output:
            self.distribution.update(mean)
            return self.distribution.sample()
        return self.distribution.deterministic_output(mean)


class PriorCritic(MLPModel):
    """Privileged value function on [base_lin_vel, proprio, height_scan, phase]; fp32 output."""

    def __init__(self, dims: ObsDims, cfg: LearnerConfig) -> None:
        sizes = {BASE_LIN_VEL: dims.base_lin_vel, PROPRIO: dims.proprio, HEIGHT_SCAN: dims.height_scan,
                 PHASE: dims.phase}
        template = TensorDict({k: torch.zeros(1, d) for k, d in sizes.items()}, batch_size=[1])
        super().__init__(template, {"critic": CRITIC_KEYS}, "critic", 1, cfg.critic_hidden_dims, cfg.activation)
        self.height_scan_scale = cfg.height_scan_scale
        self.input_groups = input_groups(sizes, CRITIC_KEYS)
        self.height_scan_columns = self.input_groups[HEIGHT_SCAN]

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None,
                   hidden_state: torch.Tensor | None = None) -> torch.Tensor:
        return torch.cat([obs[k] * self.height_scan_scale if k == HEIGHT_SCAN else obs[k] for k in CRITIC_KEYS], dim=-1)

    def forward(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: torch.Tensor | None = None,
                stochastic_output: bool = False) -> torch.Tensor:
        return super().forward(obs, masks, hidden_state, stochastic_output).float()


class PrivilegedState(nn.Module):
    """The teacher's stand-in for the state estimator: e_t = [v_t, m_t], the true base velocity and
    height scan. No parameters, no memory (a one-wide hidden state keeps the recurrent bookkeeping
    of rollouts and storage unchanged), no loss."""

    uses_depth = False
    height_decoder = None
    depth_history_length = 1

    def __init__(self, dims: ObsDims, proprio_history_length: int = 1) -> None:
        super().__init__()
        self.proprio_history_length = proprio_history_length
        self.height_scan_dim = dims.height_scan
        self.gru_dim = 1

    def initial_hidden(self, num_envs: int, device: torch.device | str = "cpu") -> torch.Tensor:
        return torch.zeros(1, num_envs, 1, device=device)

    def split(self, estimate: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """e_t -> (v_t, an empty latent, m_t)."""
        v, m = torch.split(estimate, [VELOCITY_DIM, self.height_scan_dim], dim=-1)
        return v, v[..., :0], m

    def decode_height(self, estimate: torch.Tensor) -> torch.Tensor:
        return self.split(estimate)[2]

    def losses(self, estimate: torch.Tensor, targets: TensorDict) -> dict[str, torch.Tensor]:
        return {"total": torch.zeros((), device=estimate.device)}


class TeacherActor(PriorActor):
    """The privileged terrain teacher (module docstring): MLP on [o_{t-H1+1..t}, v_t, m_t, phase]."""

    is_recurrent = False
    privileged_keys = (BASE_LIN_VEL, HEIGHT_SCAN)

    def __init__(self, dims: ObsDims, cfg: LearnerConfig) -> None:
        if cfg.use_depth:
            raise ValueError("learner.actor 'privileged' (the teacher) reads no depth: set learner.use_depth false")
        history = cfg.proprio_history_length
        self._extra_dim = (history - 1) * dims.proprio + dims.base_lin_vel + dims.height_scan
        MLPModel.__init__(self, TensorDict({PROPRIO: torch.zeros(1, dims.proprio), PHASE: torch.zeros(1, dims.phase)},
                                           batch_size=[1]),
                          {"actor": [PROPRIO, PHASE]}, "actor", dims.num_actions, cfg.actor_hidden_dims,
                          cfg.activation, obs_normalization=False,
                          distribution_cfg=gaussian_cfg(cfg))
        self.dims = dims
        self.height_scan_scale = cfg.height_scan_scale
        self.input_groups = input_groups(  # the latent is [o_{t-H1+1..t}, v_t, m_t, phase]
            {PROPRIO: history * dims.proprio, BASE_LIN_VEL: dims.base_lin_vel, HEIGHT_SCAN: dims.height_scan,
             PHASE: dims.phase},
            [PROPRIO, BASE_LIN_VEL, HEIGHT_SCAN, PHASE])
        self.height_scan_columns = self.input_groups[HEIGHT_SCAN]
        self.estimator = PrivilegedState(dims, history)
        self.detach_estimate = False
        self.estimate = None
        self.hidden_out = None

    def _get_latent_dim(self) -> int:
        return self.obs_dim + self._extra_dim  # obs_dim: [o_t, phase]

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: torch.Tensor | None = None,
                   dones: torch.Tensor | None = None) -> torch.Tensor:
        proprio = obs[PROPRIO_HISTORY].flatten(-2)  # (..., H1, 45) -> (..., H1 * 45), oldest frame first
        self.estimate = torch.cat([obs[BASE_LIN_VEL], obs[HEIGHT_SCAN]], dim=-1)
        self.hidden_out = None if dones is not None else torch.zeros(1, proprio.shape[0], 1, device=proprio.device)
        dtype = obs[PHASE].dtype
        return torch.cat([proprio, obs[BASE_LIN_VEL].to(dtype), (obs[HEIGHT_SCAN] * self.height_scan_scale).to(dtype),
                          obs[PHASE]], dim=-1)


def gaussian_cfg(cfg: LearnerConfig) -> dict:
    """rsl-rl's Gaussian head with a learned per-action std, bounded above by learner.max_action_std."""
    upper = cfg.max_action_std if cfg.max_action_std is not None else 1e6
    return {"class_name": GaussianDistribution, "init_std": cfg.init_noise_std, "std_type": "scalar",
            "std_range": (1e-6, upper)}


def input_groups(sizes: dict[str, int], order: list[str]) -> dict[str, slice]:
    """Where each key sits in the concatenation of `order` (sizes per key)."""
    starts = list(accumulate((sizes[k] for k in order), initial=0))
    return {k: slice(starts[i], starts[i + 1]) for i, k in enumerate(order)}


def first_layer_input_norms(model: nn.Module) -> dict[str, float]:
    """Mean L2 norm of the first layer's weight columns per input group (a model's `input_groups`), e.g.
    {"height_scan": 0.61, ...}: whether training moved the weights on an input at all (stage B3's scan
    columns sat at their initial norm for 880 iterations). Empty for models without input_groups."""
    groups = getattr(model, "input_groups", None)
    if not groups:
        return {}
    weight = model.mlp[0].weight.detach()
    return {name: float(weight[:, cols].norm(dim=0).mean()) for name, cols in groups.items()}


def rescale_height_scan_inputs(model: nn.Module, state_dict: dict[str, torch.Tensor], trained_scale: float,
                               ) -> dict[str, torch.Tensor]:
    """`state_dict` of `model`'s kind, trained with the height scan scaled by `trained_scale`, for `model`'s own
    scale: its first layer's scan columns times trained / own, the same function of the observations.
    Models that do not read the scan (PRIOR's actor) come back unchanged."""
    columns = getattr(model, "height_scan_columns", None)
    scale = getattr(model, "height_scan_scale", 1.0)
    if columns is None or scale == trained_scale:
        return state_dict
    first = "mlp.0.weight"
    weight = state_dict[first].clone()
    weight[:, columns] *= trained_scale / scale
    return {**state_dict, first: weight}


def build_actor(dims: ObsDims, cfg: LearnerConfig) -> PriorActor:
    """PRIOR's actor (estimator) or the privileged teacher, as learner.actor says."""
    return (TeacherActor if cfg.actor == "privileged" else PriorActor)(dims, cfg)
