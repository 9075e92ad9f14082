"""The mirror loss: M(π(M o)) against π(o) on rollout columns; it trains and shows in the update stats."""

import torch

from .helpers import collect, small_runner


def _batch(runner):
    collect(runner)
    runner.alg.compute_returns(runner._obs)
    return next(runner.alg.storage.recurrent_mini_batch_generator(1, 1))


def _mean(runner, batch):
    runner.actor(batch.observations, hidden_state=batch.hidden_states[0], dones=batch.dones, stochastic_output=True)
    return runner.actor.output_distribution_params[0]


def test_mirror_loss_falls_when_minimised_on_a_fixed_batch():
    torch.manual_seed(0)
    runner = small_runner(num_envs=6, depth=True, symmetry_coef=1.0, symmetry_warmup_steps=2)
    batch = _batch(runner)
    alg = runner.alg
    optimiser = torch.optim.Adam(runner.actor.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        mean = _mean(runner, batch).detach()
        loss = alg._symmetry_loss(batch.observations, mean, batch.dones)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[0] > 0 and losses[-1] < 0.3 * losses[0]


def test_update_reports_the_mirror_loss_only_when_on():
    for coef, expected in ((0.5, True), (0.0, False)):
        runner = small_runner(num_envs=4, depth=False, symmetry_coef=coef)
        collect(runner)
        runner.alg.compute_returns(runner._obs)
        stats = runner.alg.update()
        assert ("symmetry" in stats) is expected
        if expected:
            assert stats["symmetry"] > 0
