"""State estimator and actor-critic: shapes, the estimator loss, GRU resets, bf16 vs fp32."""

import pytest
import torch
from tensordict import TensorDict

from prior_common.config.learner import LearnerConfig
from services.learner.models.actor_critic import PriorActor, PriorCritic
from services.learner.models.estimator import NEXT_PROPRIO, NEXT_VALID, DepthEncoder, distinct_stacks
from services.learner.models.obs_layout import ObsDims
from services.learner.serving.policy import InferencePolicy, autocast_context
from tests.learner.helpers import collect, small_config, small_runner

DIMS = ObsDims()  # proprio 45, phase 1, height scan 187, base_lin_vel 3, depth 36 x 64, 12 actions


def actor_inputs(n: int, cfg: LearnerConfig, dims: ObsDims = DIMS, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    inputs = {"proprio_history": torch.randn(n, cfg.proprio_history_length, dims.proprio, generator=g),
              "phase": torch.rand(n, 1, generator=g)}
    if cfg.use_depth:
        inputs["depth_history"] = torch.rand(n, cfg.depth_history_length, *dims.depth, generator=g)
    return TensorDict(inputs, batch_size=[n])


def obs_dict(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"proprio": torch.randn(n, 45, generator=g), "phase": torch.rand(n, 1, generator=g),
            "depth": torch.rand(n, 36, 64, generator=g)}


@pytest.mark.parametrize("variant", [{}, {"use_depth": False}, {"use_height_estimation": False},
                                     {"proprio_history_length": 6}])
def test_shapes_e_t_163_actor_input_209_actions_12(variant):
    cfg = small_config(**variant)
    dims = DIMS if cfg.use_depth else ObsDims(depth=None)
    actor, critic = PriorActor(dims, cfg), PriorCritic(dims, cfg)
    inputs = actor_inputs(5, cfg, dims)
    actions = actor(inputs, stochastic_output=True)
    assert actor.estimate.shape == (5, 163) and cfg.estimate_dim == 163
    assert actor.input_dim == 209 and actor.mlp[0].in_features == 209
    assert actions.shape == (5, 12) and actor.hidden_out.shape == (1, 5, cfg.estimator.gru_dim)
    assert actor.estimator.proprio_encoder[0].in_features == cfg.proprio_history_length * 45
    v_hat, z, h = actor.estimator.split(actor.estimate)
    assert (v_hat.shape[-1], z.shape[-1], h.shape[-1]) == (3, 32, 128)
    m_hat = actor.estimator.decode_height(actor.estimate)
    assert (m_hat is None) == (not cfg.use_height_estimation)
    if m_hat is not None:
        assert m_hat.shape == (5, 187)
    assert (actor.estimator.depth_encoder is None) == (not cfg.use_depth)
    assert critic.obs_dim == 3 + 45 + 187 + 1
    critic_obs = TensorDict({"base_lin_vel": torch.zeros(5, 3), "proprio": torch.zeros(5, 45),
                             "height_scan": torch.zeros(5, 187), "phase": torch.zeros(5, 1)}, batch_size=[5])
    assert critic(critic_obs).shape == (5, 1)
    assert actor.distribution.std_param.requires_grad  # learnable std


def test_estimator_loss_falls_on_a_fixed_batch():
    torch.manual_seed(0)
    cfg = small_config()
    actor = PriorActor(DIMS, cfg)
    steps, n = 6, 16
    inputs = actor_inputs(steps * n, cfg).reshape(steps, n)
    # Learnable targets: functions of the inputs.
    newest = inputs["proprio_history"][..., -1, :]
    targets = TensorDict({
        "base_lin_vel": torch.tanh(newest[..., :3]),
        NEXT_PROPRIO: 0.5 * newest,
        NEXT_VALID: torch.ones(steps, n, 1),
        "height_scan": inputs["depth_history"][..., -1, ::2, ::4].reshape(steps, n, -1)[..., :187] - 0.5,
    }, batch_size=[steps, n])
    dones = torch.zeros(steps, n, dtype=torch.bool)
    dones[2, ::3] = True
    hidden = torch.zeros(1, n, cfg.estimator.gru_dim)
    optimiser = torch.optim.Adam(actor.estimator.parameters(), lr=3e-3)
    history = []
    for _ in range(150):
        actor(inputs, hidden_state=hidden, dones=dones)
        terms = actor.estimator.losses(actor.estimate, targets)
        optimiser.zero_grad()
        terms["total"].backward()
        optimiser.step()
        history.append({k: v.item() for k, v in terms.items()})
    first, last = history[0], history[-1]
    assert set(first) == {"velocity", "next_proprio", "height_scan", "total"}
    assert last["total"] < 0.3 * first["total"], (first, last)
    for term in ("velocity", "next_proprio", "height_scan"):
        assert last[term] < 0.5 * first[term], (term, first, last)


def test_no_height_estimation_drops_the_term_and_masked_next_proprio():
    cfg = small_config(use_height_estimation=False)
    actor = PriorActor(DIMS, cfg)
    actor(actor_inputs(4, cfg))
    targets = TensorDict({"base_lin_vel": torch.zeros(4, 3), NEXT_PROPRIO: torch.zeros(4, 45),
                          NEXT_VALID: torch.zeros(4, 1), "height_scan": torch.zeros(4, 187)}, batch_size=[4])
    terms = actor.estimator.losses(actor.estimate, targets)
    assert set(terms) == {"velocity", "next_proprio", "total"}
    assert terms["next_proprio"].item() == 0.0  # every o_{t+1} belongs to a new episode: no target


def test_hidden_state_and_history_reset_on_done():
    torch.manual_seed(0)
    cfg = small_config()
    actor = PriorActor(DIMS, cfg)
    policy = InferencePolicy(actor, 3)
    for step in range(4):
        policy.act(obs_dict(3, seed=step))
    assert policy.hidden.abs().sum(-1).min() > 0
    policy.mark_done(torch.tensor([True, False, False]))
    assert torch.all(policy.hidden[:, 0] == 0) and torch.all(policy.hidden[:, 1:] != 0)
    new_obs = obs_dict(3, seed=99)
    actions = policy.act(new_obs)
    stack = policy.last_inputs["proprio_history"][0]
    assert torch.equal(stack, new_obs["proprio"][0].expand_as(stack))  # the stack restarted from the new frame
    assert not torch.equal(policy.last_inputs["proprio_history"][1, 0], new_obs["proprio"][1])
    fresh = InferencePolicy(actor, 3)
    fresh_actions = fresh.act(new_obs)
    torch.testing.assert_close(actions[0], fresh_actions[0])  # env 0 is a new episode: no memory of the old
    assert not torch.allclose(actions[1], fresh_actions[1])
    policy.reset([2])
    assert torch.all(policy.hidden[:, 2] == 0) and bool(policy.new_episode[2])


def test_update_replays_the_rollout_exactly():
    """Stored GRU state + resets after done + stacks by index reproduce every rollout distribution."""
    runner = small_runner(num_envs=6, env_kwargs={"termination_prob": 0.25, "episode_length": 5})
    for _ in range(2):  # the second rollout starts from a carried GRU state and frame prefix
        collect(runner)
        storage = runner.alg.storage
        assert storage.dones.sum() > 3
        runner.alg.compute_returns(runner._obs)
        for batch in storage.recurrent_mini_batch_generator(2, 1):
            with torch.no_grad():
                runner.actor(batch.observations, hidden_state=batch.hidden_states[0], dones=batch.dones,
                             stochastic_output=True)
            torch.testing.assert_close(runner.actor.output_distribution_params[0], batch.old_distribution_params[0],
                                       atol=1e-5, rtol=0)
            torch.testing.assert_close(runner.actor.get_output_log_prob(batch.actions),
                                       batch.old_actions_log_prob.squeeze(-1), atol=1e-4, rtol=0)
        storage.clear()


BF16_ACTION_ATOL = 0.02   # action mean (before the env's 0.25 action scale): < 5 mrad of joint target
BF16_ESTIMATE_ATOL = 0.05  # e_t after a 24-step recurrence
BF16_LOSS_RTOL = 0.01     # estimator loss terms and value


def test_bf16_matches_fp32_within_tolerance():
    torch.manual_seed(0)
    cfg = LearnerConfig(device="cpu")  # the paper's network sizes
    actor = PriorActor(DIMS, cfg)
    policies = {p: InferencePolicy(actor, 16, precision=p) for p in ("fp32", "bf16")}
    for step in range(24):
        obs = obs_dict(16, seed=step)
        actions = {p: policy.act(obs) for p, policy in policies.items()}
        assert (actions["fp32"] - actions["bf16"]).abs().max() < BF16_ACTION_ATOL
    estimates = {p: policy.estimate for p, policy in policies.items()}
    assert (estimates["fp32"] - estimates["bf16"]).abs().max() < BF16_ESTIMATE_ATOL

    runner = small_runner(num_envs=8)
    collect(runner)
    runner.alg.compute_returns(runner._obs)
    batch = next(runner.alg.storage.recurrent_mini_batch_generator(1, 1))
    results = {}
    for precision in ("fp32", "bf16"):
        with torch.no_grad(), autocast_context("cpu", precision):
            runner.actor(batch.observations, hidden_state=batch.hidden_states[0], dones=batch.dones,
                         stochastic_output=True)
            terms = runner.actor.estimator.losses(runner.actor.estimate, batch.observations)
            value = runner.critic(batch.observations)
        results[precision] = (terms, value, runner.actor.get_output_log_prob(batch.actions))
    (t32, v32, lp32), (t16, v16, lp16) = results["fp32"], results["bf16"]
    for name in t32:
        assert abs(t16[name].item() - t32[name].item()) <= BF16_LOSS_RTOL * abs(t32[name].item()), name
    assert (v16 - v32).abs().max() < 0.05 and (lp16 - lp32).abs().max() < 0.05


def _repeating_columns(steps: int, columns: int, seed: int = 0) -> torch.Tensor:
    """Depth stacks (T, n, 2, 36, 64) of a 30 Hz camera under 50 Hz control: a stack repeats the step
    before's at 2 of every 5 steps (phase shifted per column)."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(steps, columns, 2, 36, 64, generator=g)
    for c in range(columns):
        for t in range(1, steps):
            if (t + c) % 5 in (1, 3):
                x[t, c] = x[t - 1, c]
    return x


def test_distinct_stacks_point_every_step_at_its_stack():
    x = _repeating_columns(10, 3)
    new, source = distinct_stacks(x)
    assert new[0].all() and 0.5 < new.float().mean() < 0.75
    assert torch.equal(x[new][source], x)


def test_depth_encoder_encodes_each_distinct_stack_once_with_the_same_features_and_gradients():
    encoder = DepthEncoder((36, 64), 2, small_config())
    x = _repeating_columns(24, 8)
    seen: list[int] = []
    handle = encoder.cnn.register_forward_hook(lambda module, args, out: seen.append(args[0].shape[0]))
    deduplicated = encoder(x)
    handle.remove()
    assert seen == [int(distinct_stacks(x)[0].sum())] and seen[0] < 0.7 * 24 * 8
    reference = encoder._encode(x.reshape(-1, 2, 36, 64)).reshape(24, 8, -1)  # every stack encoded
    assert torch.allclose(deduplicated, reference, atol=1e-5)
    weights = torch.randn_like(reference)
    grads = []
    for features in (deduplicated, reference):
        encoder.zero_grad()
        (features * weights).sum().backward(retain_graph=True)
        grads.append([p.grad.clone() for p in encoder.parameters()])
    for fast, slow in zip(*grads):  # equal up to fp32 summation order
        assert (fast - slow).norm() <= 1e-4 * slow.norm()


def test_max_action_std_bounds_the_sampled_noise_and_the_scored_log_prob():
    cfg = small_config(use_depth=False, max_action_std=0.25)
    actor = PriorActor(ObsDims(depth=None), cfg)
    with torch.no_grad():
        actor.distribution.std_param.copy_(torch.linspace(0.1, 0.7, 12))  # as a trained teacher's: ankle rolls 0.66
    inputs = actor_inputs(4000, cfg, ObsDims(depth=None))
    actions = actor(inputs, stochastic_output=True)
    noise_std = (actions - actor(inputs, stochastic_output=False)).std(dim=0)
    assert float(noise_std.max()) < 0.27 and float(noise_std.min()) > 0.08
    assert torch.allclose(actor.output_std[0], torch.linspace(0.1, 0.7, 12).clamp(max=0.25))
    unbounded = PriorActor(ObsDims(depth=None), small_config(use_depth=False))
    unbounded.load_state_dict(actor.state_dict())
    unbounded(inputs, stochastic_output=True)
    assert float(unbounded.output_std.max()) == pytest.approx(0.7)
