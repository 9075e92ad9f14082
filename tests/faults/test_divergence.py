"""Physics faults in a real LocomotionEnv batch: one env driven to divergence (a huge qvel, or a NaN in its
qpos) is terminated (reason `diverged`, only the termination penalty as reward) and reset in the same
step, and its neighbours never notice: their physics state, rewards, terminations and noise-free
observations are bit-identical to a run without the corruption, and no observation the env returns is
ever non-finite.

One thing does move: the env draws all randomness from one generator (`env.rng`), so the victim's reset
draws shift the stream and the neighbours' *observation noise* (`proprio` minus `proprio_clean`) is a
different draw from the same distribution afterwards. That is checked too (bounded by the noise scale)."""

from __future__ import annotations

import numpy as np
import pytest

from prior_common.config import load_preset
from prior_common.env import LocomotionEnv
from tests.faults.procs import TINY_PRESET

N, STEPS, AT, VICTIM = 4, 30, 5, 1
NEIGHBOURS = [i for i in range(N) if i != VICTIM]
NOISE_FREE = ("proprio_clean", "phase", "height_scan", "base_lin_vel", "privileged")


def corrupt_qvel(env: LocomotionEnv) -> None:
    env.qvel[VICTIM] = np.full(env.model.nv, 1e9)


def corrupt_qpos(env: LocomotionEnv) -> None:
    qpos = env.qpos[VICTIM].copy()
    qpos[2] = np.nan
    env.qpos[VICTIM] = qpos


def corrupt_some_qvel(env: LocomotionEnv) -> None:  # fast, not infinite: past max_qvel
    qvel = env.qvel[VICTIM].copy()
    qvel[8] = 5 * env.cfg.env.termination.max_qvel
    env.qvel[VICTIM] = qvel


def run(corrupt=None) -> list[dict]:
    cfg = load_preset(TINY_PRESET)
    env = LocomotionEnv(cfg, num_envs=N, num_threads=1, seed=3)
    env.reset()
    rng = np.random.default_rng(0)  # the same actions in both runs
    record = []
    for t in range(STEPS):
        if corrupt is not None and t == AT:
            corrupt(env)
        actions = (0.3 * rng.standard_normal((N, 12))).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(actions)
        record.append({"qpos": env.qpos.copy(), "qvel": env.qvel.copy(), "ctrl": env.ctrl.copy(),
                       "obs": {k: v.copy() for k, v in obs.items()}, "reward": reward.copy(),
                       "terminated": terminated.copy(), "truncated": truncated.copy(),
                       "length": env.episode_length.copy(), "commands": env.commands.copy(), "log": info["log"],
                       "noise_scale": env.noise_scale})
    return record


@pytest.fixture(scope="module")
def clean():
    return run()


@pytest.mark.parametrize("corrupt", [corrupt_qvel, corrupt_qpos, corrupt_some_qvel], ids=["qvel-1e9", "qpos-nan",
                                                                                         "qvel-past-max"])
def test_a_diverged_env_is_reset_alone_and_its_neighbours_are_untouched(clean, corrupt):
    hit = run(corrupt)
    step = hit[AT]
    assert step["terminated"][VICTIM] and not step["terminated"][NEIGHBOURS].any()
    assert step["log"]["termination/diverged"] == 1.0  # over the episodes that ended this step: the victim's
    assert step["length"][VICTIM] == 0 and (step["length"][NEIGHBOURS] == AT + 1).all()  # reset in that step
    assert step["reward"][VICTIM] <= 0 and np.isfinite(step["reward"]).all()
    for t, (a, b) in enumerate(zip(clean, hit)):
        assert all(np.isfinite(v).all() for v in b["obs"].values()), f"non-finite observation at step {t}"
        assert np.isfinite(b["qpos"]).all() and np.isfinite(b["qvel"]).all()
        for name in ("qpos", "qvel", "ctrl", "reward", "terminated", "truncated", "length", "commands"):
            assert np.array_equal(a[name][NEIGHBOURS], b[name][NEIGHBOURS]), f"{name} of a neighbour at step {t}"
        for key in NOISE_FREE:
            assert np.array_equal(a["obs"][key][NEIGHBOURS], b["obs"][key][NEIGHBOURS]), f"obs {key} at step {t}"
        noise = b["obs"]["proprio"][NEIGHBOURS] - b["obs"]["proprio_clean"][NEIGHBOURS]
        assert (np.abs(noise) <= b["noise_scale"] + 1e-5).all()  # another draw of the same noise
        if t < AT:  # before the victim's reset draws, even the noise is the same
            assert np.array_equal(a["obs"]["proprio"], b["obs"]["proprio"])
    # the victim starts over from a normal initial state and walks on like any env
    assert np.abs(hit[-1]["qvel"][VICTIM]).max() < 100
