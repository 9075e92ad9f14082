"""learner.overlap (services/learner/overlap.py): the next rollout is collected on a background thread
with the weights from before the update that runs beside it. What it stores is the behaviour
policy's (replayed here from saved weights, histories and GRU state carried across rollouts); it
learns and checkpoints the updated weights; membership changes drain and continue; errors on either
side surface and nothing hangs; distillation works; and (slow) over real sim-server processes."""

import math
import threading
import time

import numpy as np
import pytest
import torch

from services.learner.algorithms.storage import TEACHER_ACTIONS
from services.learner.envs.synthetic_env import SyntheticVecEnv
from services.learner.models.actor_critic import PriorCritic, build_actor
from services.learner.runner import LearnerRunner
from services.learner.serving.checkpoint import LATEST, load_checkpoint
from services.learner.serving.policy import InferencePolicy
from tests.learner.helpers import small_config, small_runner
from tests.learner.test_runner import LEARNING_MARGIN


class RecordingEnv(SyntheticVecEnv):
    """Keeps every step's actions and what came back (the replay's input)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.steps: list[tuple[torch.Tensor, object, torch.Tensor]] = []

    def step(self, actions):
        obs, rewards, dones, extras = super().step(actions)
        self.steps.append((actions.clone(), obs.clone(), dones.clone()))
        return obs, rewards, dones, extras


def capture_updates(runner: LearnerRunner) -> list[dict]:
    """Before every update: the live weights (= what the rollout collected beside it acts with) and
    what the storage to be updated on holds."""
    captured: list[dict] = []
    update = runner.alg.update

    def recording_update():
        st = runner.alg.storage
        captured.append({
            "actor": {k: v.clone() for k, v in runner.actor.state_dict().items()},
            "critic": {k: v.clone() for k, v in runner.critic.state_dict().items()},
            "storage": id(st), "collector_storage": id(runner.acting.storage),
            "actions": st.actions.clone(), "log_prob": st.actions_log_prob.clone(), "values": st.values.clone(),
            "mean": st.distribution_params[0].clone(), "std": st.distribution_params[1].clone(),
        })
        return update()

    runner.alg.update = recording_update
    return captured


def test_stored_log_probs_are_the_lagged_behaviour_policys():
    num_envs, iterations = 6, 4
    # the replay starts from the observations the runner was built with: no staggered reset before the first rollout
    cfg = small_config(use_depth=True, overlap=True, stagger_episodes=False)
    env = RecordingEnv(num_envs, depth_shape=(36, 64), seed=3, termination_prob=0.05, episode_length=12)
    runner = LearnerRunner(env, cfg, print_progress=False)
    first_obs = runner._obs.clone()
    captured = capture_updates(runner)
    stats = []
    runner.on_iteration = stats.append
    runner.learn(iterations)
    assert runner.iteration == iterations and [s["lagged"] for s in stats] == [False] + [True] * (iterations - 1)
    # two storages in turn; the update never reads the one the collector writes beside it
    assert len({c["storage"] for c in captured}) == 2
    assert all(c["storage"] != c["collector_storage"] for c in captured[:-1])

    # Replay every rollout from the recorded observations with fresh models: rollout j acted with the
    # weights from before update j - 1 (rollout 0: the initial ones), its histories and GRU state
    # carried on from rollout j - 1. A second stream replays it with the weights update j starts from.
    steps = cfg.num_steps_per_env
    streams = {}
    for name in ("behaviour", "updated"):
        actor, critic = build_actor(runner.dims, cfg), PriorCritic(runner.dims, cfg)
        streams[name] = (actor, critic, InferencePolicy(actor, num_envs, precision=runner.cfg.precision))
    obs = first_obs
    differences = []
    for j in range(iterations):
        weights = {"behaviour": captured[max(j - 1, 0)], "updated": captured[j]}
        for name, (actor, critic, _) in streams.items():
            actor.load_state_dict(weights[name]["actor"])
            critic.load_state_dict(weights[name]["critic"])
        stored = captured[j]
        for t in range(steps):
            actions, next_obs, dones = env.steps[j * steps + t]
            assert torch.equal(stored["actions"][t], actions)
            log_probs = {}
            for name, (actor, critic, policy) in streams.items():
                with torch.no_grad():
                    policy.act(obs, stochastic=True)
                    log_probs[name] = actor.get_output_log_prob(actions)
                    mean, std = actor.output_distribution_params
                    values = critic(obs)
                policy.mark_done(dones)
                if name == "behaviour":
                    torch.testing.assert_close(stored["log_prob"][t].reshape(-1), log_probs[name].reshape(-1))
                    torch.testing.assert_close(stored["mean"][t], mean)
                    torch.testing.assert_close(stored["std"][t], std.expand_as(stored["std"][t]))
                    torch.testing.assert_close(stored["values"][t], values)
            if j > 0:
                differences.append((log_probs["updated"] - log_probs["behaviour"]).abs().mean().item())
            obs = next_obs
    assert min(differences) > 1e-4, differences  # the updated policy's log-probs are not what was stored
    runner.close()


def test_overlap_learns_and_checkpoints_the_updated_weights(tmp_path):
    """The learning test of test_runner.py with overlap on; status and estimates callbacks; checkpoints
    hold the updated (not the acting, lagged) weights; resume continues the count."""
    stats, estimates = [], []
    runner = small_runner(num_envs=32, seed=0, gamma=0.5, num_steps_per_env=8, init_noise_std=0.5,
                          num_learning_epochs=4, entropy_coef=0.0, desired_kl=0.02, overlap=True, save_interval=5)
    runner.out_dir = tmp_path
    runner.on_iteration = stats.append
    runner.on_estimates = lambda ids, m_hat: estimates.append((threading.current_thread().name, ids, m_hat))
    runner.estimates_interval_s = 0.0
    runner.learn(15)
    rewards = [s["mean_step_reward"] for s in stats]
    assert np.mean(rewards[-3:]) - np.mean(rewards[:3]) > LEARNING_MARGIN, rewards
    assert [s["iteration"] for s in stats] == list(range(1, 16))
    assert [s["lagged"] for s in stats] == [False] + [True] * 14
    assert all(math.isfinite(s["losses"]["surrogate"]) and s["iteration_s"] > 0 for s in stats)
    assert len(estimates) == 15 * 8 and estimates[-1][1].tolist() == [0] and estimates[-1][2].shape == (1, 187)
    assert any(name.startswith("prior-collector") for name, _, _ in estimates)  # published from the collector

    folder = tmp_path / "checkpoints"
    assert all((folder / f"model_{i:06d}.pt").exists() for i in (5, 10, 15))
    ckpt = load_checkpoint(folder / LATEST)
    assert ckpt["iteration"] == 15
    for name, value in runner.actor.state_dict().items():
        assert torch.equal(ckpt["actor_state_dict"][name], value), name
    lagged = runner.acting.actor.state_dict()  # the copy the last rollout acted with: one update behind
    assert any(not torch.equal(lagged[k], v) for k, v in runner.actor.state_dict().items())
    runner.close()

    resumed = small_runner(num_envs=32, seed=5, overlap=True, save_interval=5)
    resumed.out_dir = tmp_path
    assert resumed.load(folder / LATEST) == 15
    resumed.learn(2)
    assert resumed.iteration == 17 and load_checkpoint(folder / LATEST)["iteration"] == 17
    resumed.close()


def _elastic_run(overlap: bool):
    # sync 3: 4 -> 6 envs; sync 5: columns 1 and 4 die during rollout 5
    env = SyntheticVecEnv(4, depth_shape=None, schedule={3: 6}, kills={5: [1, 4]})
    stats = []
    runner = LearnerRunner(env, small_config(use_depth=False, overlap=overlap), on_iteration=stats.append,
                           print_progress=False)
    runner.learn(7)
    runner.close()
    return env, runner, stats


def test_membership_changes_drain_and_continue():
    env, runner, stats = _elastic_run(overlap=True)
    steps = runner.cfg.num_steps_per_env
    assert runner.iteration == 7 and env.syncs == 7  # one membership sync per rollout, as without overlap
    assert [s["num_envs"] for s in stats] == [4, 4, 6, 6, 6, 6, 6]
    assert [s["samples"] for s in stats] == [4 * steps, 4 * steps, 6 * steps, 6 * steps, 4 * steps, 6 * steps,
                                             6 * steps]
    # rollout 3 (new size) and rollout 6 (after lost columns) follow a drain: collected in the foreground
    assert [s["lagged"] for s in stats] == [False, True, False, True, True, False, True]
    assert runner.policy.num_envs == 6 and runner.acting.storage.num_envs == 6
    _, _, in_turn = _elastic_run(overlap=False)
    assert [s["samples"] for s in in_turn] == [s["samples"] for s in stats]


class FailingEnv(SyntheticVecEnv):
    """Raises at step `fail_at` (1-based; -1: never); `delay_s` per step makes rollouts slow."""

    fail_at = -1
    delay_s = 0.0

    def step(self, actions):
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls == self.fail_at:
            raise RuntimeError("sim server exploded")
        time.sleep(self.delay_s)
        return super().step(actions)


def test_a_collector_error_surfaces_and_the_runner_recovers():
    cfg = small_config(use_depth=False, overlap=True)
    env = FailingEnv(4, depth_shape=None)
    env.fail_at = cfg.num_steps_per_env + 3  # in rollout 2, collected beside update 1
    runner = LearnerRunner(env, cfg, print_progress=False)
    with pytest.raises(RuntimeError, match="exploded"):
        runner.learn(4)
    assert runner.iteration == 1
    runner.learn(2)  # rebuilt and reset: goes on
    assert runner.iteration == 3
    start = time.perf_counter()
    runner.close()
    assert time.perf_counter() - start < 5


def test_an_update_error_stops_the_collector_and_close_does_not_hang():
    cfg = small_config(use_depth=False, overlap=True, num_steps_per_env=50)
    env = FailingEnv(4, depth_shape=None)
    runner = LearnerRunner(env, cfg, print_progress=False)
    update = runner.alg.update
    calls = []

    def failing_update():
        calls.append(1)
        if len(calls) == 2:
            env.delay_s = 0.05  # the collector is inside a 50-step rollout of ≥ 2.5 s now
            time.sleep(0.2)
            raise ValueError("update failed")
        return update()

    runner.alg.update = failing_update
    start = time.perf_counter()
    with pytest.raises(ValueError, match="update failed"):
        runner.learn(5)
    assert time.perf_counter() - start < 20
    stopped_at = env.calls
    time.sleep(0.3)
    assert env.calls == stopped_at  # the rollout beside the failed update was cancelled
    assert stopped_at < 3 * cfg.num_steps_per_env
    start = time.perf_counter()
    runner.close()
    assert time.perf_counter() - start < 5


def test_distillation_with_overlap(tmp_path):
    teacher = small_runner(num_envs=6, depth=False, actor="privileged", proprio_history_length=1)
    teacher.learn(1)
    path = teacher.save(tmp_path / "teacher.pt")
    runner = small_runner(num_envs=6, depth=True, algorithm="distillation", overlap=True,
                          distillation={"teacher": str(path), "teacher_action_iterations": 1})
    labels_acted = []
    update = runner.alg.update

    def recording_update():
        st = runner.alg.storage
        labels_acted.append(torch.equal(st.actions, st.observations[TEACHER_ACTIONS]))
        return update()

    runner.alg.update = recording_update
    stats = []
    runner.on_iteration = stats.append
    runner.learn(3)
    assert runner.iteration == 3 and [s["lagged"] for s in stats] == [False, True, True]
    assert labels_acted == [True, False, False]  # the teacher drove rollout 0 only, though collected ahead
    assert [s["losses"]["teacher_acts"] for s in stats] == [1.0, 0.0, 0.0]
    assert all(math.isfinite(s["losses"]["behavior"]) for s in stats)
    runner.close()


@pytest.mark.slow  # real sim-server processes
def test_overlap_over_real_sim_servers_with_a_crash_in_a_background_rollout(tmp_path):
    from prior_common.config import load_preset
    from tests.integration.test_service_training import SERVER_EXTRA, KillOnStep
    from tests.sim_server.processes import LoopbackRouter, live_ids, start_servers, wait_until

    router = LoopbackRouter()
    servers = start_servers(router.endpoint, ["a", "b"], *SERVER_EXTRA)
    try:
        assert wait_until(lambda: {"a", "b"} <= live_ids(router.session))
        env = KillOnStep(router.session, min_servers=2, wait_for_servers_s=20)
        cfg = load_preset("cpu-small", {"sensors": {"depth": {"enabled": False}}, "learner": {
            "num_steps_per_env": 6, "num_learning_epochs": 1, "num_mini_batches": 2, "device": "cpu",
            "use_depth": False, "num_threads": 1, "overlap": True}}).learner
        env.victim, env.kill_at = servers[1], cfg.num_steps_per_env + 3  # in rollout 2, beside update 1
        stats = []
        runner = LearnerRunner(env, cfg, out_dir=tmp_path, on_iteration=stats.append, print_progress=False)
        runner.learn(4)
        n = cfg.num_steps_per_env
        assert runner.iteration == 4
        assert [s["num_envs"] for s in stats] == [8, 8, 4, 4]
        assert [s["samples"] for s in stats] == [8 * n, 4 * n, 4 * n, 4 * n]  # b's columns left out of rollout 2
        assert [s["lagged"] for s in stats] == [False, True, False, True]
        assert load_checkpoint(tmp_path / "checkpoints" / LATEST)["iteration"] == 4
        runner.close()
        env.close()
    finally:
        for s in servers:
            s.kill()
        router.close()


def test_bench_overlap_command_prints_both_arms_and_the_model(capsys):
    import argparse
    import json

    from services.learner.overlap_bench import register_bench

    parser = argparse.ArgumentParser()
    register_bench(parser.add_subparsers(dest="bench_command"))
    args = parser.parse_args(["overlap", "--skip-local", "--workers", "1", "--envs", "4", "--iterations", "3",
                              "--remote-step-ms", "1", "--json", "--set", "learner.num_learning_epochs=1",
                              "--set", "learner.num_steps_per_env=4", "--set", "learner.num_threads=1"])
    assert args.func(args) == 0
    result = json.loads(capsys.readouterr().out)
    remote = result["remote"]
    for arm in ("in_turn", "overlap"):
        assert remote[arm]["iteration_s"] > 0 and remote[arm]["steady_iterations"] >= 1
    assert remote["model"]["speedup_bound"] >= 1 and "local" not in result
    assert result["memory"]["bytes_per_sample_depth_36x64"] > result["memory"]["bytes_per_sample_no_depth"] > 0
