"""Rollout storage: stacks formed by index equal naively stacked histories (episode boundaries and
rollout-to-rollout carry included), bytes per sample, dropped columns, GAE as rsl-rl computes it."""

import torch
from rsl_rl.algorithms import PPO

from services.learner.models.obs_layout import DEPTH_HISTORY, PROPRIO_HISTORY
from tests.learner.helpers import small_runner


def naive_stack(frames: list[torch.Tensor], firsts: list[bool], t: int, length: int) -> torch.Tensor:
    """frames[t - length + 1 .. t] of one env, frames before its episode's first frame replaced by it."""
    start = max(s for s in range(t + 1) if firsts[s])
    return torch.stack([frames[max(t - lag, start)] for lag in range(length - 1, -1, -1)])


def naive_distinct_stack(frames: list[torch.Tensor], firsts: list[bool], t: int, length: int) -> torch.Tensor:
    """The last `length` distinct camera frames of one env's episode up to t (a repeated frame counts
    once), the episode's first frame repeated where it has fewer."""
    start = max(s for s in range(t + 1) if firsts[s])
    distinct = [frames[start]]
    for s in range(start + 1, t + 1):
        if not torch.equal(frames[s], distinct[-1]):
            distinct.append(frames[s])
    distinct = [distinct[0]] * length + distinct
    return torch.stack(distinct[-length:])


def test_stacks_by_index_equal_naive_stacks_across_episode_boundaries_and_rollouts():
    # T = 4 < H1 = 10: the proprio history reaches back over two earlier rollouts.
    runner = small_runner(num_envs=5, num_steps_per_env=4, proprio_history_length=10, depth_history_length=3,
                          env_kwargs={"termination_prob": 0.3, "episode_length": 6})
    alg, env, storage_steps = runner.alg, runner.env, runner.cfg.num_steps_per_env
    proprio = [[] for _ in range(5)]
    depth = [[] for _ in range(5)]
    firsts = [[True] for _ in range(5)]
    obs = runner._obs
    boundaries = 0
    for rollout in range(4):
        acted = []
        with torch.no_grad():
            for _ in range(storage_steps):
                for n in range(5):
                    proprio[n].append(obs["proprio"][n].clone())
                    depth[n].append(obs["depth"][n].half().float())
                alg.act(obs)
                acted.append(runner.policy.last_inputs)
                obs, rewards, dones, extras = env.step(alg.transition.actions)
                alg.process_env_step(obs, rewards, dones, extras)
                for n in range(5):
                    firsts[n].append(bool(dones[n]))
                boundaries += int(dones.sum())
        stacks = alg.storage.history_stacks()
        for step in range(storage_steps):
            t = rollout * storage_steps + step
            for n in range(5):
                want_p = naive_stack(proprio[n], firsts[n], t, 10)
                want_d = naive_distinct_stack(depth[n], firsts[n], t, 3)
                assert torch.equal(stacks[PROPRIO_HISTORY][step, n], want_p), (rollout, step, n)
                assert torch.equal(stacks[DEPTH_HISTORY][step, n], want_d), (rollout, step, n)
                assert torch.equal(acted[step][PROPRIO_HISTORY][n], want_p)  # what the policy saw
                assert torch.equal(acted[step][DEPTH_HISTORY][n], want_d)
        alg.storage.clear()
    assert boundaries >= 5  # the test crossed episode boundaries


def test_depth_is_stored_once_in_fp16_and_bytes_per_sample():
    runner = small_runner(num_envs=4)  # T = 8, H1 = 10, H2 = 2
    storage = runner.alg.storage
    assert storage.depth_frames.dtype == torch.float16
    assert storage.depth_frames.shape == ((2 - 1) * 3 + 8, 4, 36, 64)  # the prefix holds 3 steps per frame
    assert storage.proprio_frames.shape == (10 - 1 + 8, 4, 45)
    per_sample = storage.bytes_per_sample()
    depth_bytes = 36 * 64 * 2 * (8 + 3) / 8
    assert depth_bytes < per_sample < depth_bytes + 2500, per_sample  # no duplicated stacks
    blind = small_runner(num_envs=4, depth=False).alg.storage
    assert blind.depth_frames is None and blind.bytes_per_sample() < 2500


def test_keep_columns_leaves_out_invalid_envs():
    runner = small_runner(num_envs=6)
    from tests.learner.helpers import collect

    collect(runner)
    storage = runner.alg.storage
    keep = torch.tensor([0, 2, 5])
    expected = storage.history_stacks(keep)
    actions = storage.actions[:, keep].clone()
    storage.keep_columns(keep)
    assert storage.num_envs == 3 and torch.equal(storage.actions, actions)
    got = storage.history_stacks()
    assert all(torch.equal(got[k], expected[k]) for k in expected)
    runner.alg.compute_returns(runner._obs[keep])
    batches = list(storage.recurrent_mini_batch_generator(2, 1))
    assert sum(b.actions.shape[1] for b in batches) == 3


def test_compute_returns_matches_rsl_rl():
    runner = small_runner(num_envs=4, env_kwargs={"termination_prob": 0.2})
    from tests.learner.helpers import collect

    collect(runner)
    storage = runner.alg.storage
    runner.alg.compute_returns(runner._obs)
    ours = storage.returns.clone(), storage.advantages.clone()
    PPO.compute_returns(runner.alg, runner._obs)  # rsl-rl's own GAE on the same storage
    torch.testing.assert_close(ours[0], storage.returns)
    torch.testing.assert_close(ours[1], storage.advantages)


def test_depth_stacks_hold_two_distinct_camera_frames_except_after_a_reset():
    """The camera refreshes at 30 Hz under 50 Hz control: over 60 control steps every 2-frame stack
    (acting and update alike) holds two different frames, except in an episode's first two steps
    (its first camera frame lasts up to two control steps)."""
    runner = small_runner(num_envs=6, num_steps_per_env=30, depth_history_length=2,
                          env_kwargs={"termination_prob": 0.02, "episode_length": 1000})
    alg, env = runner.alg, runner.env
    obs, checked, repeats_in_env = runner._obs, 0, 0
    age = torch.zeros(6, dtype=torch.long)  # control steps since the episode's first observation
    for _ in range(2):
        acted, fresh = [], []
        with torch.no_grad():
            for _ in range(30):
                previous = obs["depth"].clone()
                alg.act(obs)
                acted.append(runner.policy.last_inputs[DEPTH_HISTORY].clone())
                fresh.append(age < 2)
                obs, rewards, dones, extras = env.step(alg.transition.actions)
                repeats_in_env += int((obs["depth"] == previous).flatten(1).all(1)[~dones].sum())
                alg.process_env_step(obs, rewards, dones, extras)
                age = torch.where(dones.bool(), torch.zeros_like(age), age + 1)
        stored = alg.storage.history_stacks()[DEPTH_HISTORY]
        for step in range(30):
            torch.testing.assert_close(stored[step], acted[step], rtol=0, atol=0)
            differ = (acted[step][:, 0] != acted[step][:, 1]).flatten(1).any(1)
            settled = ~fresh[step]
            checked += int(settled.sum())
            assert bool(differ[settled].all()), step
        alg.storage.clear()
    assert repeats_in_env > 60 and checked > 300  # the env did repeat frames; nearly every stack was checked


def test_the_real_env_camera_fills_stacks_with_distinct_frames():
    """LocomotionEnv's 30 Hz camera under 50 Hz control, through InferencePolicy: over 60 control
    steps every d^{H2} stack holds two different frames, except in an episode's first two steps;
    the env itself repeats frames (so a stack of every step's frame would not)."""
    from prior_common.config import load_preset
    from prior_common.env import LocomotionEnv
    from services.learner.serving.policy import InferencePolicy

    env = LocomotionEnv(load_preset("cpu-small"), num_envs=4, num_threads=1, seed=0)
    obs = env.reset()
    policy = InferencePolicy(small_runner(num_envs=4, depth=True).actor, 4)
    age = torch.zeros(4, dtype=torch.long)
    repeats = 0
    for _ in range(60):
        stack = policy.inputs(obs)[DEPTH_HISTORY]
        settled = age >= 2
        assert bool((stack[:, 0] != stack[:, 1]).flatten(1).any(1)[settled].all())
        previous = obs["depth"].copy()
        obs, _, terminated, truncated, _ = env.step(torch.zeros(4, 12).numpy())
        done = torch.as_tensor(terminated | truncated)
        repeats += int(((obs["depth"] == previous).reshape(4, -1).all(1) & ~done.numpy()).sum())
        policy.mark_done(done)
        age = torch.where(done, torch.zeros_like(age), age + 1)
    assert repeats >= 60  # about 40 % of 240 steps repeat the frame before
