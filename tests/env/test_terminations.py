"""Every termination term on small hand-made states (one that trips it, one that does not), their
combination, and the env's use of them against the expressions they replaced."""

import numpy as np
import pytest

from prior_common.config.schema import TerminationConfig
from prior_common.env import LocomotionEnv
from prior_common.env import locomotion_env
from prior_common.env.terminations import (
    TERMINATION_FUNCTIONS,
    TERMINATION_REASONS,
    TerminationState,
    compute_terminations,
)
from tests.env.env_helpers import make_config

T = TerminationConfig()  # tilt 1 rad, base 0.30 m, base contact on, |qvel| 1e3


def state(n=2, **kw) -> TerminationState:
    """n upright, standing, finite envs with `kw` replacing fields."""
    base = dict(projected_gravity=np.tile([0.0, 0.0, -1.0], (n, 1)), base_height=np.full(n, 0.64),
                base_contact=np.zeros((n, 2)), qpos=np.zeros((n, 30)), qvel=np.zeros((n, 29)),
                sim_error=np.zeros(n, bool))
    base.update(kw)
    return TerminationState(**base)


def term(name, s, cfg=T):
    out = TERMINATION_FUNCTIONS[name](s, cfg)
    assert out.dtype == bool and out.shape == (s.base_height.shape[0],)
    return list(out)


def test_base_contact():
    s = state(base_contact=np.array([[0.0, 0.0], [0.0, 1.0]]))
    assert term("base_contact", s) == [False, True]
    assert term("base_contact", s, TerminationConfig(base_contact=False)) == [False, False]


def test_tilt():
    tilted = lambda a: [0.0, np.sin(a), -np.cos(a)]  # noqa: E731  gravity in a base rolled by a
    s = state(projected_gravity=np.array([tilted(0.9), tilted(1.1)]))
    assert term("tilt", s) == [False, True]
    assert term("tilt", s, TerminationConfig(max_tilt_rad=1.2)) == [False, False]


def test_low_base():
    s = state(base_height=np.array([0.35, 0.25]))
    assert term("low_base", s) == [False, True]
    assert term("low_base", s, TerminationConfig(min_base_height=0.2)) == [False, False]
    assert term("low_base", state(n=1, base_height=np.array([np.nan]))) == [False]  # diverged's to catch


@pytest.mark.parametrize("field, index, value", [
    ("qvel", (1, 8), 1.5e3), ("qvel", (1, 3), -np.inf), ("qpos", (1, 2), np.nan), ("sim_error", 1, True)])
def test_diverged(field, index, value):
    s = state(qvel=np.full((2, 29), -999.0))  # fast, but within max_qvel
    assert term("diverged", s) == [False, False]
    getattr(s, field)[index] = value
    assert term("diverged", s) == [False, True]


def test_every_registered_term_is_tested_and_logged_by_name():
    assert TERMINATION_REASONS == ("base_contact", "tilt", "low_base", "diverged") == tuple(TERMINATION_FUNCTIONS)


def test_failed_is_any_term():
    s = state(n=4, base_contact=np.array([[0, 0], [1, 0], [0, 0], [1, 0]]),
              base_height=np.array([0.64, 0.64, 0.2, 0.2]))
    failed, reasons = compute_terminations(s, T)
    assert list(reasons) == list(TERMINATION_REASONS)
    assert failed.dtype == bool and list(failed) == [False, True, True, True]
    assert list(reasons["base_contact"]) == [False, True, False, True] and not reasons["tilt"].any()


def legacy(s: TerminationState, t: TerminationConfig):
    """The expressions LocomotionEnv._evaluate computed before the terms (issue 17)."""
    base_contact = np.zeros(s.base_height.shape[0], dtype=bool)
    if t.base_contact:
        base_contact = np.any(s.base_contact > 0, axis=1)
    tilt = s.projected_gravity[:, 2] > -np.cos(t.max_tilt_rad)
    low = s.base_height < t.min_base_height
    finite = np.all(np.isfinite(s.qpos), axis=1) & np.all(np.isfinite(s.qvel), axis=1)
    diverged = s.sim_error | ~finite | np.any(np.abs(s.qvel) > 1e3, axis=1)
    return base_contact | tilt | low | diverged, {"base_contact": base_contact, "tilt": tilt, "low_base": low,
                                                  "diverged": diverged}


@pytest.mark.parametrize("termination", [{}, {"max_tilt_rad": 0.4, "min_base_height": 0.5, "base_contact": False}])
def test_env_terms_equal_the_expressions_they_replaced(termination, tmp_path, monkeypatch):
    """A rollout with falls, resets and an injected divergence: every step's terms as the old inline code,
    and the env's termination/<reason> log from them."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT in the cwd
    seen = []

    def spy(s, t):
        out = compute_terminations(s, t)
        seen.append((out, legacy(s, t)))
        return out

    monkeypatch.setattr(locomotion_env, "compute_terminations", spy)
    env = LocomotionEnv(make_config({"env": {"termination": termination}}), num_envs=6, num_threads=1, seed=2)
    env.reset()
    rng = np.random.default_rng(0)
    ended = dict.fromkeys(TERMINATION_REASONS, 0.0)
    for step in range(60):
        if step == 10:
            env.qvel[3, 8] = np.nan
        _, _, terminated, truncated, info = env.step((rng.standard_normal((6, 12)) * 3.0).astype(np.float32))
        (failed, reasons), (old_failed, old_reasons) = seen[-1]
        assert np.array_equal(failed, old_failed) and np.array_equal(terminated, failed)
        done = terminated | truncated
        for name in TERMINATION_REASONS:
            assert np.array_equal(reasons[name], old_reasons[name]), name
            if done.any():
                assert info["log"][f"termination/{name}"] == reasons[name][done].mean()
                ended[name] += reasons[name][done].sum()
    assert ended["tilt"] > 0 and ended["diverged"] >= 1  # the rollout did fall, and did diverge
