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


def test_training_logs_the_mirror_loss(tmp_path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runner = small_runner(num_envs=4, depth=False, symmetry_coef=0.5, save_interval=100)
    runner.out_dir, runner.print_progress = tmp_path, True
    runner.learn(2)
    runner.close()
    assert " sym " in capsys.readouterr().out
    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    assert len(events.Scalars("loss/symmetry")) == 2
