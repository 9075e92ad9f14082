"""Learner configuration: PPO, the state estimator, the actor-critic, precision and checkpoints.

Defaults are the paper's setting (PRIOR §III-A, "Training Details") with Isaac Lab's humanoid
rough-terrain PPO settings. The integrator composes `LearnerConfig` into the root config as
`learner:`; presets override fields by name (see the field docs).

No torch here: prior_common is shared with processes that never import torch.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Size = Annotated[int, Field(gt=0)]  # a layer width, a channel count, a kernel or a stride


class EstimatorConfig(BaseModel):
    """Sizes and loss weighting of the state estimator (o^{H1}, d^{H2} -> GRU -> e_t)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    proprio_encoder_hidden_dims: list[Size] = Field(
        default=[256], description="hidden layers of the MLP that encodes the flattened H1 x 45 proprio history")
    proprio_feature_dim: int = Field(default=128, gt=0, description="output size of the proprio MLP encoder")
    depth_channels: list[Size] = Field(default=[16, 32, 32], min_length=1, description="CNN channels per conv layer")
    depth_kernel_sizes: list[Size] = Field(default=[5, 3, 3], min_length=1, description="CNN kernel size per layer")
    depth_strides: list[Size] = Field(default=[2, 2, 2], min_length=1, description="CNN stride per conv layer")
    depth_feature_dim: int = Field(default=128, gt=0, description="output size of the depth CNN encoder")
    gru_dim: int = Field(default=256, gt=0, description="hidden size of the single GRU layer (ONNX h_in / h_out)")
    latent_dim: int = Field(default=32, gt=0, description="size of z_t in e_t = [v_hat (3), z, h]")
    height_latent_dim: int = Field(default=128, gt=0, description="size of h_t, the height-map latent (decoded: m_hat)")
    height_decoder_hidden_dims: list[Size] = Field(default=[256, 256], description="MLP(h_t) -> m_hat hidden layers")
    next_proprio_decoder_hidden_dims: list[Size] = Field(
        default=[256, 128], description="MLP(e_t) -> o_hat_{t+1} hidden layers")
    loss_coef: float = Field(
        default=1.0, ge=0,
        description="weight of L = MSE(v) + MSE(o_{t+1}) + MSE(m) added to the PPO loss (one optimiser)")
    policy_gradient: bool = Field(
        default=True, description="let PPO gradients flow through e_t into the estimator (single-stage, end to end); "
        "False detaches e_t at the actor input so only L trains the estimator")
    max_grad_norm: float = Field(default=1.0, gt=0,
                                 description="gradient-norm clip applied to the estimator's parameters")

    @model_validator(mode="after")
    def _one_entry_per_conv_layer(self):
        lengths = {len(self.depth_channels), len(self.depth_kernel_sizes), len(self.depth_strides)}
        if len(lengths) > 1:
            raise ValueError(f"learner.estimator: depth_channels {self.depth_channels}, depth_kernel_sizes "
                             f"{self.depth_kernel_sizes} and depth_strides {self.depth_strides} need one entry per "
                             "conv layer each")
        return self


class DistillationConfig(BaseModel):
    """DAgger from a privileged teacher (learner.algorithm = "distillation"): the student acts, the teacher
    labels the states it visits with its mean action, loss = MSE(student mean, teacher mean) + the
    estimator's terms (so e_t keeps its meaning: v̂, m̂, ô_{t+1})."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    teacher: str | None = Field(
        default=None, description="the teacher: a checkpoint file, run folder or shipped policy name of a "
        "learner.actor = privileged policy (e.g. terrain-teacher)")
    learning_rate: float = Field(default=5e-4, gt=0, description="Adam learning rate of the student")
    num_learning_epochs: int = Field(default=2, ge=1, description="epochs over each rollout")
    num_mini_batches: int = Field(default=4, ge=1, description="mini-batches of env columns per epoch")
    max_grad_norm: float = Field(default=1.0, gt=0, description="gradient-norm clip of the student")
    loss_type: Literal["mse", "huber"] = Field(default="mse", description="behaviour loss to the teacher's mean")
    teacher_action_iterations: int = Field(
        default=0, ge=0, description="the first this many iterations the teacher's actions drive the env (DAgger "
        "β = 1: the states a good walker visits), then the student's")
    action_noise_std: float = Field(
        default=0.0, ge=0, description="Gaussian noise added to the acting actions during collection (wider state "
        "coverage); the loss always uses the noise-free means")


class LearnerConfig(BaseModel):
    """PPO on rsl-rl with the PRIOR state estimator and an asymmetric actor-critic."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    algorithm: Literal["ppo", "distillation"] = Field(
        default="ppo", description="ppo: PRIOR's single-stage PPO + estimator; distillation: DAgger of this actor from "
        "a privileged teacher (learner.distillation)")
    distillation: DistillationConfig = Field(default_factory=DistillationConfig)

    # Rollout and PPO (Isaac Lab humanoid rough-terrain settings)
    num_steps_per_env: int = Field(default=24, ge=1, description="rollout length per env per iteration")
    num_learning_epochs: int = Field(default=5, ge=1, description="PPO epochs per iteration")
    num_mini_batches: int = Field(default=4, ge=1, description="mini-batches per epoch (env columns are split)")
    learning_rate: float = Field(default=1e-3, gt=0, description="initial Adam learning rate")
    schedule: Literal["adaptive", "fixed"] = Field(default="adaptive", description="KL-adaptive or fixed learning rate")
    desired_kl: float = Field(default=0.01, gt=0, description="target KL of the adaptive schedule")
    clip_param: float = Field(default=0.2, gt=0, description="PPO ratio clip (also the value clip)")
    entropy_coef: float = Field(default=0.008, ge=0, description="entropy bonus weight")
    gamma: float = Field(default=0.99, gt=0, le=1, description="discount")
    lam: float = Field(default=0.95, ge=0, le=1, description="GAE lambda")
    max_grad_norm: float = Field(default=1.0, gt=0, description="gradient-norm clip for actor and critic")
    value_loss_coef: float = Field(default=1.0, ge=0, description="value loss weight")
    use_clipped_value_loss: bool = Field(default=True, description="PPO2-style clipped value loss")
    symmetry_coef: float = Field(
        default=0.0, ge=0, description="weight of the mirror loss: MSE between the action mean of the mirrored "
        "observation history, mirrored back, and the action mean, both from a zero GRU state "
        "(prior_common/robot/symmetry.py); 0 = off")
    stagger_episodes: bool = Field(
        default=False, description="at the start of a run (and a resume, and sim servers joining) each env's "
        "episode clock starts at a random point of an episode (legged_gym's init_at_random_ep_len): otherwise the "
        "envs' episodes, most of which time out, end together and each rollout holds one slice of episode time. "
        "Off by default because every policy shipped before it was trained so; the paper preset turns it on")
    symmetric_inference: bool = Field(
        default=False, description="eval, play and the policy API act with ½ (π(o) + M π(M o)), the action averaged "
        "with the mirrored robot's (services/learner/serving/policy.py SymmetricPolicy): exactly mirror-equivariant, twice "
        "the inference cost; training rollouts are unaffected")
    symmetry_columns: float = Field(
        default=0.25, gt=0, le=1, description="share of each mini-batch's env columns the mirror loss runs on: two "
        "more passes over them (one without gradient), ≈ +75 % update time at 1.0 and ≈ +33 % at 0.25 (flat-blind, 384 envs)")

    # Networks
    actor: Literal["estimator", "privileged"] = Field(
        default="estimator", description="estimator: PRIOR's policy, the actor on [o_t, e_t, phase] with the GRU "
        "state estimator on the H1/H2 histories; privileged: the terrain teacher, an MLP on [o_t, v_t, m_t, phase] "
        "(true base velocity and height scan; no estimator, no depth), the policy the student is distilled from")
    actor_hidden_dims: list[Size] = Field(default=[512, 256, 128], min_length=1,
                                          description="actor MLP on [o_t, e_t, phase] (209-D)")
    critic_hidden_dims: list[Size] = Field(default=[512, 256, 128], min_length=1,
                                           description="critic MLP on [v_t, o_t, m_t, phase]")
    activation: str = Field(default="elu", description="activation of all MLPs and the CNN")
    init_noise_std: float = Field(default=1.0, gt=0, description="initial std of the Gaussian policy (learnable)")
    max_action_std: float | None = Field(
        default=None, gt=0, description="upper bound on each action's std where the policy samples and PPO scores "
        "it (rsl-rl's std_range; the parameter may sit above it, its gradient is then zero). None: unbounded. "
        "The terrain teacher's entropy bonus grew its ankle-roll std to 0.67 rad, and acting with that noise "
        "it fell on 10 of 20 level-4 pyramids against 1 of 20 on its mean: the curriculum judged the noise")
    height_scan_scale: float = Field(
        default=1.0, gt=0, description="factor on the height scan (m, ~0.1 on flat ground) where the teacher actor "
        "and the critic read it (legged_gym's 5). With Adam a weight moves by about the learning rate per step "
        "whatever its input's size, so an input 10x smaller than the rest is learned about 10x slower: the teacher "
        "trained at 1 left its scan weights at their initial values. A checkpoint of another scale is loaded with "
        "its first layers' scan columns rescaled, the same function (services/learner/models/actor_critic.py)")

    # State estimator and the paper's ablation switches
    proprio_history_length: int = Field(default=10, ge=1, description="H1: proprio frames stacked for the estimator")
    depth_history_length: int = Field(default=2, ge=1, description="H2: depth frames stacked for the estimator")
    use_depth: bool = Field(default=True, description="False = ablation 'w/o d^{H2}': no depth input to the estimator. "
                            "In a PriorConfig it is sensors.depth.enabled unless set, and may not disagree with it")
    use_height_estimation: bool = Field(
        default=True, description="False = ablation 'w/o m_hat': no height decoder and no height-scan loss term")
    estimator: EstimatorConfig = Field(default_factory=EstimatorConfig)

    # Execution
    precision: Literal["auto", "fp32", "bf16"] = Field(
        default="auto", description="bf16 runs forward/backward under torch.autocast(bfloat16), weights stay fp32; "
        "auto = bf16 on a CUDA GPU with native bf16 or a CPU with AMX / AVX512-BF16, fp32 elsewhere (emulated bf16 "
        "is several times slower: services/learner/precision.py)")
    device: Literal["auto", "cpu", "cuda"] = Field(default="auto", description="auto = cuda when available")
    num_threads: int | None = Field(default=None, description="torch intra-op threads (None = torch default)")
    update_threads: int | None = Field(
        default=None, ge=1, description="torch intra-op threads during an in-turn update (None = num_threads): an "
        "in-process sim's pool and the sim servers idle while the learner updates, so on a machine with cores to "
        "spare the update may take more than collection, whose inference shares the cores with the sim. With "
        "learner.overlap the update runs beside collection and keeps num_threads")
    overlap: bool = Field(
        default=False, description="collect the next rollout (a background thread, a copy of the weights from "
        "before the update) while PPO updates on the last one: one iteration of policy lag, the ratio is "
        "new / behaviour policy; pays when the sim servers step on other cores or machines. Two rollout storages "
        "(services/learner/overlap.py); a membership change drains (that iteration runs in turn)")
    seed: int | None = Field(default=None, description="torch seed for weights and action sampling (None: the "
                             "config's seed + 1)")

    # Run length and checkpoints
    max_iterations: int = Field(default=12000, ge=1, description="total PPO iterations of a run (resume included)")
    save_interval: int = Field(default=50, ge=1, description="write a checkpoint every this many iterations")

    @property
    def estimate_dim(self) -> int:
        """Size of e_t = [v_hat (3), z, h]; 163 with the paper's sizes."""
        return 3 + self.estimator.latent_dim + self.estimator.height_latent_dim
