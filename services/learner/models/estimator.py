"""PRIOR state estimator (paper §III-A, "State Estimator").

    o_t^{H1} (H1 x 45)     -> MLP -> 128 ─┐
    d_t^{H2} (H2 x 36 x 64) -> CNN -> 128 ─┴─ concat -> GRU (1 layer) -> Linear -> e_t (163)

    e_t = [v_hat (3), z (32), h (128)];   m_hat = MLP(h) (height scan, 187);   o_hat_{t+1} = MLP(e_t) (45)

    L = MSE(v_hat, v_t) + MSE(o_hat_{t+1}, o_{t+1}) + MSE(m_hat, m_t)

Targets come from the privileged observations: `base_lin_vel`, the next step's `proprio_clean`
(masked where the episode ended, since the next observation then belongs to a new episode) and
`height_scan`. Ablations: without depth the GRU sees only the proprio features; without height
estimation there is no height decoder and no MSE(m_hat) term (h_t stays, unsupervised).

How L is trained is decided in ppo.py (PriorPPO): it is a weighted extra term of the PPO loss
in the same optimiser, one backward pass.

Recurrence uses rsl-rl's RNN module (its GRU): `step` for one control step with an explicit
hidden state (rollouts, inference, ONNX), `sequence` for the update over whole rollout columns,
from the state stored at the rollout's first step and zeroed after every done, exactly as during
the rollout.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from rsl_rl.modules import CNN, MLP, RNN
from rsl_rl.utils import resolve_nn_activation
from tensordict import TensorDict

from prior_common.config.learner import LearnerConfig

from services.learner.models.obs_layout import BASE_LIN_VEL, HEIGHT_SCAN, ObsDims

VELOCITY_DIM = 3
NEXT_PROPRIO = "next_proprio_clean"  # storage key: o_{t+1} target
NEXT_VALID = "next_valid"            # storage key: 1 where o_{t+1} continues the same episode


class DepthEncoder(nn.Module):
    """rsl-rl CNN over the H2 stacked depth frames (as channels), then Linear -> feature_dim."""

    def __init__(self, depth_shape: tuple[int, int], num_frames: int, cfg: LearnerConfig) -> None:
        super().__init__()
        e = cfg.estimator
        self.cnn = CNN(depth_shape, num_frames, e.depth_channels, e.depth_kernel_sizes, e.depth_strides,
                       activation=cfg.activation, flatten=True)
        self.project = nn.Sequential(nn.Linear(self.cnn.output_dim, e.depth_feature_dim),  # type: ignore[arg-type]
                                     resolve_nn_activation(cfg.activation))

    def forward(self, depth_history: torch.Tensor) -> torch.Tensor:
        """Features (..., F) of stacks (..., H2, H, W); rollout columns (T, n, H2, H, W) are encoded once
        per distinct stack (`distinct_stacks`)."""
        if depth_history.dim() == 5 and depth_history.shape[0] > 1:
            new, source = distinct_stacks(depth_history)
            return self._encode(depth_history[new])[source]
        lead = depth_history.shape[:-3]
        return self._encode(depth_history.reshape(-1, *depth_history.shape[-3:])).reshape(*lead, -1)

    def _encode(self, stacks: torch.Tensor) -> torch.Tensor:
        """Stacks (B, H2, H, W) in any float dtype (the update's come in the storage's fp16)."""
        # channels_last: oneDNN's convolutions run ~2x faster forward and backward in that layout here
        x = stacks.to(self.project[0].weight.dtype).contiguous(memory_format=torch.channels_last)
        return self.project(self.cnn(x))


def distinct_stacks(columns: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Which stacks of rollout columns (T, n, ...) to encode, and where each step's features come from.

    A 30 Hz camera under 50 Hz control renews the frame at 3 of every 5 steps, so 2 in 5 stacks equal
    the step before's bit for bit (the storage stacks distinct frames, history.py): encoding only the
    new ones costs ~0.6 of the CNN, forward and backward, with the same features and gradients.
    Returns `new` (T, n) bool (the first step of every column counts as new) and `source` (T, n), the
    index into `columns[new]` (row-major order) of the stack each step uses.
    """
    same = (columns[1:] == columns[:-1]).flatten(2).all(dim=-1)
    new = torch.cat([torch.ones_like(same[:1]), ~same], dim=0)
    rank = torch.cumsum(new.reshape(-1), dim=0).reshape(new.shape) - 1
    # rank grows with (t, column) in row-major order, so a running max over time carries each column's
    # latest new stack forward
    source = torch.cummax(torch.where(new, rank, torch.full_like(rank, -1)), dim=0).values
    return new, source


class StateEstimator(nn.Module):
    def __init__(self, dims: ObsDims, cfg: LearnerConfig) -> None:
        super().__init__()
        e = cfg.estimator
        self.proprio_history_length = cfg.proprio_history_length
        self.depth_history_length = cfg.depth_history_length
        self.velocity_dim = VELOCITY_DIM
        self.latent_dim = e.latent_dim
        self.height_latent_dim = e.height_latent_dim
        self.estimate_dim = cfg.estimate_dim
        self.gru_dim = e.gru_dim

        self.proprio_encoder = MLP(cfg.proprio_history_length * dims.proprio, e.proprio_feature_dim,
                                   e.proprio_encoder_hidden_dims, cfg.activation, last_activation=cfg.activation)
        feature_dim = e.proprio_feature_dim
        self.depth_encoder: DepthEncoder | None = None
        if cfg.use_depth:
            if dims.depth is None:
                raise ValueError("use_depth is set but the observation layout has no depth")
            self.depth_encoder = DepthEncoder(dims.depth, cfg.depth_history_length, cfg)
            feature_dim += e.depth_feature_dim
        self.memory = RNN(feature_dim, e.gru_dim, num_layers=1, type="gru")
        self.estimate_head = nn.Linear(e.gru_dim, self.estimate_dim)
        self.height_decoder: MLP | None = None
        if cfg.use_height_estimation:
            self.height_decoder = MLP(e.height_latent_dim, dims.height_scan, e.height_decoder_hidden_dims,
                                      cfg.activation)
        self.next_proprio_decoder = MLP(self.estimate_dim, dims.proprio, e.next_proprio_decoder_hidden_dims,
                                        cfg.activation)

    @property
    def uses_depth(self) -> bool:
        return self.depth_encoder is not None

    def initial_hidden(self, num_envs: int, device: torch.device | str = "cpu") -> torch.Tensor:
        return torch.zeros(1, num_envs, self.gru_dim, device=device)

    def encode(self, proprio_history: torch.Tensor, depth_history: torch.Tensor | None) -> torch.Tensor:
        """Features (..., F) from histories with any leading batch dims: (..., H1, 45), (..., H2, H, W)."""
        feats = self.proprio_encoder(proprio_history.flatten(-2))
        if self.depth_encoder is not None:
            assert depth_history is not None, "depth history missing"
            feats = torch.cat([feats, self.depth_encoder(depth_history)], dim=-1)
        return feats

    def step(self, features: torch.Tensor, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One control step: features (N, F), hidden (1, N, G) -> e_t (N, E), new hidden (1, N, G)."""
        out, hidden_out = self.memory.rnn(features.unsqueeze(0), hidden.to(features.dtype))
        return self.estimate_head(out.squeeze(0)), hidden_out.float()  # the carried state stays fp32

    def sequence(self, features: torch.Tensor, dones: torch.Tensor, hidden: torch.Tensor) -> torch.Tensor:
        """Whole rollout columns: features (T, n, F), dones (T, n) (done after step t, so the state is
        zeroed before step t + 1, as in the rollout), hidden (1, n, G) entering step 0 -> e (T, n, E).

        Stepped with constant shapes (1, n, F) rather than rsl-rl's padded trajectories: the number
        of trajectories changes every mini-batch, and each new GRU shape costs oneDNN a new
        primitive (measured ~0.25 s per shape on this CPU); the result is the same."""
        keep = (~dones.bool()).to(features.dtype).unsqueeze(-1)
        state = hidden.to(features.dtype)
        outputs = []
        for t in range(features.shape[0]):
            if t > 0:
                state = state * keep[t - 1].unsqueeze(0)
            out, state = self.memory.rnn(features[t : t + 1], state)
            outputs.append(out)
        return self.estimate_head(torch.cat(outputs, dim=0))

    def split(self, estimate: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """e_t -> (v_hat, z, h)."""
        return torch.split(estimate, [self.velocity_dim, self.latent_dim, self.height_latent_dim], dim=-1)

    def decode_height(self, estimate: torch.Tensor) -> torch.Tensor | None:
        """m_hat = MLP(h_t); None when height estimation is off."""
        if self.height_decoder is None:
            return None
        return self.height_decoder(self.split(estimate)[2])

    def losses(self, estimate: torch.Tensor, targets: TensorDict) -> dict[str, torch.Tensor]:
        """The estimator's MSE terms and their sum ("total"); computed in fp32."""
        v_hat, _, _ = self.split(estimate)
        terms = {"velocity": (v_hat.float() - targets[BASE_LIN_VEL]).pow(2).mean()}
        o_hat = self.next_proprio_decoder(estimate).float()
        valid = targets[NEXT_VALID]
        squared = (o_hat - targets[NEXT_PROPRIO]).pow(2) * valid
        terms["next_proprio"] = squared.sum() / (valid.sum() * o_hat.shape[-1]).clamp_min(1.0)
        m_hat = self.decode_height(estimate)
        if m_hat is not None:
            terms["height_scan"] = (m_hat.float() - targets[HEIGHT_SCAN]).pow(2).mean()
        terms["total"] = sum(terms.values())  # type: ignore[assignment]
        return terms
