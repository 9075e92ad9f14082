"""The training loop: learning on a synthetic task, checkpoints and resume, elastic membership,
callbacks, TensorBoard scalars."""

import math

import numpy as np
import pytest
import torch

from services.learner.serving.checkpoint import LATEST, find_checkpoint, load_checkpoint
from services.learner.runner import LearnerRunner
from services.learner.envs.synthetic_env import SyntheticVecEnv
from tests.learner.helpers import small_config, small_runner

LEARNING_MARGIN = 0.05  # typical rise 0.12-0.14 over 15 iterations (seeds 0-3), from about -0.61


def test_return_rises_on_the_synthetic_task():
    """Contextual bandit (reward = -mean((a - tanh(cmd))^2)): the mean per-step reward of the last
    three iterations exceeds that of the first three by LEARNING_MARGIN."""
    stats = []
    runner = small_runner(num_envs=32, seed=0, gamma=0.5, num_steps_per_env=8, init_noise_std=0.5,
                          num_learning_epochs=4, entropy_coef=0.0, desired_kl=0.02)
    runner.on_iteration = stats.append
    runner.learn(15)
    rewards = [s["mean_step_reward"] for s in stats]
    assert np.mean(rewards[-3:]) - np.mean(rewards[:3]) > LEARNING_MARGIN, rewards
    assert all(math.isfinite(s["losses"]["surrogate"]) for s in stats)


def test_checkpoint_resume_continues_the_iteration_count_with_identical_weights(tmp_path):
    runner = small_runner(num_envs=4, save_interval=2)
    runner.out_dir = tmp_path
    runner.config_json = '{"name": "test"}'
    runner.learn(2)
    latest = tmp_path / "checkpoints" / LATEST
    assert latest.exists() and (tmp_path / "checkpoints" / "model_000002.pt").exists()
    assert not list((tmp_path / "checkpoints").glob(".*tmp"))  # atomic writes leave no temp files
    assert find_checkpoint(tmp_path) == latest
    ckpt = torch.load(latest, weights_only=True)  # no arbitrary unpickling
    assert ckpt["iteration"] == 2 and ckpt["config"] == '{"name": "test"}'
    assert load_checkpoint(latest)["learner_config"] == runner.cfg.model_dump_json()

    resumed = small_runner(num_envs=4, seed=7, save_interval=2)  # other seed: other initial weights
    resumed.out_dir = tmp_path
    assert resumed.load(latest) == 2 and resumed.iteration == 2
    for a, b in ((runner.actor, resumed.actor), (runner.critic, resumed.critic)):
        for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
            assert torch.equal(x, y), name
    assert resumed.alg.learning_rate == runner.alg.learning_rate
    opt_a, opt_b = runner.alg.optimizer.state_dict(), resumed.alg.optimizer.state_dict()
    assert all(torch.equal(opt_a["state"][k]["exp_avg"], opt_b["state"][k]["exp_avg"]) for k in opt_a["state"])
    resumed.learn(1)
    assert resumed.iteration == 3 and (tmp_path / "checkpoints" / "model_000003.pt").exists()
    assert load_checkpoint(latest)["iteration"] == 3
    resumed.close()
    runner.close()


def test_a_checkpoint_without_optimiser_state_resumes_with_a_fresh_optimiser(tmp_path, capsys):
    """A run's checkpoint committed to the repository may drop Adam's moments (twice the weights' size)."""
    runner = small_runner(num_envs=4)
    runner.learn(2)
    ckpt = runner.save(tmp_path / "full.pt")
    trimmed = {k: v for k, v in torch.load(ckpt, weights_only=True).items() if k != "optimizer_state_dict"}
    torch.save(trimmed, tmp_path / "trimmed.pt")

    resumed = small_runner(num_envs=4, seed=7)
    assert resumed.load(tmp_path / "trimmed.pt") == 2
    assert "no optimiser state saved" in capsys.readouterr().out
    for (name, x), (_, y) in zip(runner.actor.state_dict().items(), resumed.actor.state_dict().items()):
        assert torch.equal(x, y), name
    assert not resumed.alg.optimizer.state_dict()["state"]  # fresh: no moments yet
    assert resumed.alg.optimizer.param_groups[0]["lr"] == pytest.approx(runner.alg.learning_rate)
    resumed.learn(1)
    assert resumed.iteration == 3
    resumed.close()
    runner.close()


def test_elastic_membership_rebuilds_and_drops_dead_columns():
    # sync 2 (iteration 2): 4 -> 6 envs; sync 3: columns 1 and 4 die during the rollout.
    env = SyntheticVecEnv(4, schedule={2: 6}, kills={3: [1, 4]})
    cfg = small_config()
    stats = []
    runner = LearnerRunner(env, cfg, on_iteration=stats.append, print_progress=False)
    runner.learn(4)
    steps = cfg.num_steps_per_env
    assert [s["num_envs"] for s in stats] == [4, 6, 6, 6]
    assert [s["samples"] for s in stats] == [4 * steps, 6 * steps, 4 * steps, 6 * steps]
    assert runner.alg.storage.num_envs == 6 and runner.policy.num_envs == 6


def test_callbacks_and_tensorboard_scalars(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    estimates = []
    runner = small_runner(num_envs=4, save_interval=100)
    runner.out_dir = tmp_path
    runner.on_estimates = lambda ids, m_hat: estimates.append((ids, m_hat))
    runner.estimate_env_ids = [0, 3, 9]  # 9 does not exist: skipped
    runner.estimates_interval_s = 0.0
    stats = []
    runner.on_iteration = stats.append
    runner.learn(2)
    runner.close()
    assert len(estimates) == 2 * runner.cfg.num_steps_per_env
    ids, m_hat = estimates[-1]
    assert ids.tolist() == [0, 3] and m_hat.shape == (2, 187) and m_hat.dtype == np.float32
    s = stats[-1]
    for key in ("iteration", "steps_per_s", "mean_reward", "mean_episode_length", "terrain_level", "terrain_levels",
                "collection_s", "update_s", "losses", "env_log"):
        assert key in s, key
    assert s["terrain_levels"] == {"plane": 0.0}
    for key in ("surrogate", "value", "entropy", "kl", "learning_rate", "action_std", "estimator/velocity",
                "estimator/next_proprio", "estimator/height_scan", "estimator/total"):
        assert math.isfinite(s["losses"][key]), key
    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for tag in ("reward/track", "terrain/level", "terrain/level/plane", "estimator/velocity", "estimator/next_proprio",
                "estimator/height_scan", "policy/kl", "policy/learning_rate", "policy/action_std", "loss/surrogate",
                "train/mean_step_reward", "perf/steps_per_s"):
        assert tag in tags, (tag, sorted(tags))


@pytest.mark.parametrize("variant", [{"precision": "bf16"}, {"use_depth": False, "use_height_estimation": False,
                                                             "proprio_history_length": 6}])
def test_variants_train(variant):
    runner = small_runner(num_envs=4, depth=variant.pop("use_depth", True), **variant)
    stats = []
    runner.on_iteration = stats.append
    runner.learn(2)
    assert runner.iteration == 2 and all(math.isfinite(v) for v in stats[-1]["losses"].values())
    if not runner.cfg.use_height_estimation:
        assert "estimator/height_scan" not in stats[-1]["losses"]


@pytest.mark.parametrize("stagger", [True, False])
def test_the_first_rollout_starts_with_the_episode_clocks_spread_unless_off(stagger):
    runner = small_runner(num_envs=32, stagger_episodes=stagger, env_kwargs={"episode_length": 50})
    assert bool((runner.env.episode_length_buf == 0).all())  # as the env was built: every episode at step 0
    runner.learn(1)
    clocks = runner.env.episode_length_buf  # after one rollout of 8 steps
    if stagger:  # started anywhere in [0, 50): most are past 8, and they differ
        assert int(clocks.max()) > runner.cfg.num_steps_per_env and len(set(clocks.tolist())) > 10
    else:  # started at 0 (an env that ended within the rollout started again)
        assert int(clocks.max()) <= runner.cfg.num_steps_per_env
