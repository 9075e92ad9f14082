"""Gymnasium adapters: check_env on the single env, the vector env over the batch."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from prior_common.env import LocomotionEnv
from prior_common.env.gym import FLAT_DIM, Z1GymEnv, Z1VectorEnv
from tests.env.env_helpers import CLEAN, PLANE, make_config

# check_env's advice that this env does not follow (unbounded proprio, ±clip_actions actions, no spec)
EXPECTED_WARNINGS = ("infinity", "symmetric and normalized", "not having a spec")


def _check(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    unexpected = [str(w.message) for w in caught if not any(s in str(w.message) for s in EXPECTED_WARNINGS)]
    assert not unexpected, unexpected


def test_check_env_flat():
    env = Z1GymEnv(make_config())
    assert env.observation_space.shape == (FLAT_DIM,) == (46,)
    assert env.action_space.shape == (12,) and env.action_space.dtype == np.float32
    _check(env)


def test_check_env_dict_with_depth_and_height_scan():
    env = Z1GymEnv(make_config(), dict_obs=True)
    assert set(env.observation_space.spaces) == {"proprio", "phase", "depth", "height_scan"}
    assert env.observation_space["depth"].shape == (36, 64)
    _check(env)
    obs, _ = env.reset(seed=1)
    assert obs in env.observation_space


def test_check_env_normalised_actions():
    env = Z1GymEnv(make_config(), action_bound=1.0)
    assert np.all(env.action_space.high == 1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert not any("normalized" in str(w.message) for w in caught)


def test_dict_keys_are_validated_and_depth_off_is_dropped():
    with pytest.raises(ValueError, match="unknown observation"):
        Z1GymEnv(make_config(), dict_obs=True, dict_keys=("proprio", "nope"))
    env = Z1GymEnv(make_config({"sensors": {"depth": {"enabled": False}}}), dict_obs=True)
    assert "depth" not in env.observation_space.spaces
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space


def test_seeded_reset_equals_a_fresh_env_with_that_seed():
    cfg = make_config()
    env = Z1GymEnv(cfg, seed=0)
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    obs, _ = env.reset(seed=11)
    inner = env.env
    assert inner.rng is inner.randomizer.rng is inner.curriculum.rng
    fresh = LocomotionEnv(cfg, num_envs=1, num_threads=1, seed=11)
    ref = fresh.reset()
    assert np.array_equal(obs, np.concatenate([ref["proprio"], ref["phase"]], axis=1)[0])
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, 12).astype(np.float32)
        o, r, term, trunc, _ = env.step(a)
        ro, rr, rterm, rtrunc, _ = fresh.step(a[None])
        if term or trunc:
            break
        assert np.array_equal(o, np.concatenate([ro["proprio"], ro["phase"]], axis=1)[0])
        assert r == float(rr[0])


def test_same_seed_same_trajectory_with_noise():
    def run():
        env = Z1GymEnv(make_config())
        out = [env.reset(seed=5)[0]]
        rng = np.random.default_rng(1)
        for _ in range(20):
            o, r, term, trunc, _ = env.step(rng.uniform(-0.5, 0.5, 12).astype(np.float32))
            out.append(o)
            if term or trunc:
                out.append(env.reset()[0])
        return np.stack(out)

    a, b = run(), run()
    assert np.array_equal(a, b)


def test_episode_end_returns_the_final_obs_and_reset_the_next_episode():
    env = Z1GymEnv(make_config(), seed=0)
    env.reset(seed=2)
    inner = env.env
    inner.episode_length[0] = inner.max_episode_length - 1
    obs, r, term, trunc, info = env.step(np.zeros(12, np.float32))
    assert trunc and not term
    assert info["episode_length"] == inner.max_episode_length
    assert np.isfinite(info["episode_return"])
    assert inner.episode_length[0] == 0  # LocomotionEnv already started the next episode
    nxt, _ = env.reset()
    expected = np.concatenate([inner.get_observations()["proprio"], inner.get_observations()["phase"]], axis=1)[0]
    assert np.array_equal(nxt, expected)
    assert not np.array_equal(obs, nxt)
    assert inner.episode_length[0] == 0  # reset() did not simulate a second reset
    with pytest.raises(gym.error.ResetNeeded):
        Z1GymEnv(make_config()).step(np.zeros(12, np.float32))


# ---- vector env -----------------------------------------------------------------------------

def test_vector_env_spaces_and_steps():
    venv = Z1VectorEnv(make_config(), num_envs=4, num_threads=2, seed=0)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert venv.num_envs == 4
    assert venv.single_observation_space.shape == (46,) and venv.observation_space.shape == (4, 46)
    assert venv.single_action_space.shape == (12,) and venv.action_space.shape == (4, 12)
    obs, info = venv.reset(seed=3)
    assert obs in venv.observation_space and isinstance(info, dict)
    venv.action_space.seed(0)
    for _ in range(5):
        obs, rew, term, trunc, info = venv.step(venv.action_space.sample() * 0.05)
        assert obs in venv.observation_space and obs.dtype == np.float32
        assert rew.shape == term.shape == trunc.shape == (4,)
        assert term.dtype == bool and trunc.dtype == bool
        assert "log" in info
    venv.close()


def test_vector_env_matches_the_bare_env_through_resets():
    """Same seed, same actions: the adapter's observations are LocomotionEnv's, also after
    autoresets (the final observations use their own noise generator)."""
    cfg = make_config()
    venv = Z1VectorEnv(cfg, num_envs=3, seed=4)
    bare = LocomotionEnv(cfg, num_envs=3, num_threads=1, seed=4)
    v_obs, _ = venv.reset()
    b_obs = bare.reset()
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(40):
        a = rng.uniform(-10, 10, (3, 12)).astype(np.float32)  # flailing: episodes end
        v_obs, vr, vt, vtr, info = venv.step(a)
        b_obs, br, bt, btr, _ = bare.step(a)
        assert np.array_equal(v_obs, np.concatenate([b_obs["proprio"], b_obs["phase"]], axis=1))
        assert np.array_equal(vr, br) and np.array_equal(vt, bt) and np.array_equal(vtr, btr)
        done = vt | vtr
        if done.any():
            dones += 1
            assert np.array_equal(info["_final_obs"], done) and np.array_equal(info["_final_info"], done)
            for i in range(3):
                assert (info["final_obs"][i] is not None) == done[i]
            assert np.all(info["final_info"]["episode_length"][done] > 0)
        else:
            assert "final_obs" not in info
    assert dones > 0


def test_vector_final_obs_is_the_last_obs_of_the_episode():
    """Noise off: the final obs of an env that times out equals the obs its untouched twin sees.
    (resample_s = 7 s so that neither episode length resamples the command on this step.)"""
    cfg = make_config(CLEAN, PLANE, {"commands": {"resample_s": 7.0}})
    a = Z1VectorEnv(cfg, num_envs=3, seed=1)
    b = Z1VectorEnv(cfg, num_envs=3, seed=1)
    a.reset(), b.reset()
    zeros = np.zeros((3, 12), np.float32)
    for _ in range(3):
        a.step(zeros), b.step(zeros)
    a.env.episode_length[1] = a.env.max_episode_length - 1
    obs_a, _, term_a, trunc_a, info = a.step(zeros)
    obs_b, *_ = b.step(zeros)
    assert list(trunc_a) == [False, True, False] and not term_a.any()
    assert np.array_equal(info["final_obs"][1], obs_b[1])
    assert info["final_obs"][0] is None and info["final_obs"][2] is None
    assert info["final_info"]["episode_length"][1] == a.env.max_episode_length
    assert not np.array_equal(obs_a[1], obs_b[1])  # the returned obs is the new episode's
    assert np.array_equal(obs_a[[0, 2]], obs_b[[0, 2]])


def test_vector_dict_obs_and_reset_mask():
    venv = Z1VectorEnv(make_config(), num_envs=3, dict_obs=True, seed=0)
    obs, _ = venv.reset(seed=0)
    assert obs in venv.observation_space
    assert obs["depth"].shape == (3, 36, 64) and obs["height_scan"].shape == (3, 187)
    for _ in range(3):
        obs, *_ = venv.step(np.zeros((3, 12), np.float32))
    assert list(venv.env.episode_length) == [3, 3, 3]
    obs, _ = venv.reset(options={"reset_mask": np.array([False, True, False])})
    assert list(venv.env.episode_length) == [3, 0, 3]
    assert obs in venv.observation_space


def test_vector_seeds_list():
    venv = Z1VectorEnv(make_config(), num_envs=2)
    o1, _ = venv.reset(seed=[1, 2])
    o2, _ = venv.reset(seed=[1, 2])
    o3, _ = venv.reset(seed=[1, 3])
    assert np.array_equal(o1, o2) and not np.array_equal(o1, o3)
