"""Gymnasium adapters over LocomotionEnv, so other RL libraries can use the environment.

Z1GymEnv is one env (a LocomotionEnv with num_envs=1); Z1VectorEnv is a
`gymnasium.vector.VectorEnv` over the whole batch (no Python loop over envs).

Observations
    By default a flat ``Box(46,)`` float32: ``proprio`` (45, the order of
    observations.PROPRIO_LAYOUT: ang vel, projected gravity, command, leg q − q_default,
    leg q̇, previous action; noisy when sensors.noise is on) followed by the gait ``phase``
    (1, in [0, 1]). With ``dict_obs=True`` a ``Dict`` space over ``dict_keys`` (default
    proprio, phase, depth, height_scan; any key of LocomotionEnv.observation_spec may be
    named; depth is left out when the config switches it off). Bounds: depth [0, 1],
    height_scan [−1, 1], phase [0, 1], everything else unbounded.

Actions
    ``Box(−b, b, (12,), float32)`` with b = ``action_bound`` (default
    cfg.robot.clip_actions, the range LocomotionEnv clips to): θ_target = θ_default +
    action_scale · a on the leg joints. The env clips, it does not rescale, so a library
    that wants a normalised [−1, 1] box can pass ``action_bound=1.0`` and still reach
    ±action_scale rad.

Seeding
    ``reset(seed=s)`` makes the adapter equivalent to a freshly built
    ``LocomotionEnv(cfg, seed=s)``: one new ``np.random.Generator(s)`` replaces the one
    that the env, its DomainRandomizer and its TerrainCurriculum share, the curriculum's
    initial levels are drawn again from it (as the constructor does), and the curriculum
    update of the aborted episode is skipped. ``reset()`` without a seed continues the
    current stream (the first one uses cfg.seed, or the ``seed`` argument).

Episode ends and autoreset
    LocomotionEnv resets done envs inside ``step`` and returns the first observation of
    their new episode. Z1VectorEnv therefore uses gymnasium's *same-step* autoreset
    (``metadata["autoreset_mode"] = AutoresetMode.SAME_STEP``): the returned obs of a done
    env is already the new episode's first; its last observation is in
    ``infos["final_obs"]`` (object array, None where not done, mask ``infos["_final_obs"]``)
    and ``infos["final_info"]`` holds ``episode_return`` / ``episode_length`` of the
    episodes that ended (with ``_``-prefixed masks). The final observations are taken just
    before the reset with their own noise generator, so the main random stream (and so
    every other observation) is the one a bare LocomotionEnv with the same seed draws.
    ``final_obs=False`` skips that extra observation pass.

    Z1GymEnv returns the final observation on the step that ends an episode (as a
    gymnasium.Env must); the new episode, already started inside LocomotionEnv, is what
    the next unseeded ``reset()`` returns, without simulating a second reset.

Infos
    ``info["log"]`` is LocomotionEnv's dict of scalar floats (means over the batch: reward
    terms, terrain levels, terminations), the same object for every env of a vector step.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from prior_common.config.schema import PriorConfig
from prior_common.env.locomotion_env import LocomotionEnv
from prior_common.env.observations import PROPRIO_DIM
from prior_common.robot.constants import NUM_ACTIONS

FLAT_DIM = PROPRIO_DIM + 1  # proprio (45) + phase (1)
DEFAULT_DICT_KEYS = ("proprio", "phase", "depth", "height_scan")
_BOUNDS = {"depth": (0.0, 1.0), "height_scan": (-1.0, 1.0), "phase": (0.0, 1.0)}


class _AdapterEnv(LocomotionEnv):
    """LocomotionEnv that can be re-seeded and that keeps the last observation (and return
    and length) of the episodes that its step ends, taken just before their reset."""

    def __init__(self, *args, capture_final: bool = True, **kwargs):
        super().__init__(*args, **kwargs)
        self.capture_final = capture_final
        self._in_step = False
        self._final_rng = np.random.default_rng([self.seed, 1])
        self.final_ids = np.zeros(0, dtype=np.int64)
        self.final_obs: dict[str, np.ndarray] | None = None
        self.final_return = np.zeros(0)
        self.final_length = np.zeros(0, dtype=np.int64)

    def reseed(self, seed: int) -> None:
        """Start over as LocomotionEnv(cfg, seed=seed) would: one new shared Generator, the
        curriculum's initial levels drawn again, no curriculum update at the next reset."""
        seed = int(seed)
        rng = np.random.default_rng(seed)
        self.seed = seed
        self.rng = rng
        self.randomizer.rng = rng
        cur = self.curriculum
        cur.rng = rng
        cur.levels = rng.integers(0, min(cur.cfg.max_init_level, cur.grid.rows - 1) + 1, size=cur.num_envs)
        self._final_rng = np.random.default_rng([seed, 1])
        self._first_reset = True

    def step(self, actions):
        self.final_ids = np.zeros(0, dtype=np.int64)
        self.final_obs = None
        self._in_step = True
        try:
            return super().step(actions)
        finally:
            self._in_step = False

    def reset_ids(self, ids, judge: bool = True) -> None:
        if self._in_step:
            ids_arr = np.asarray(ids, dtype=np.int64)
            self.final_ids = ids_arr.copy()
            self.final_return = self.episode_return[ids_arr].copy()
            self.final_length = self.episode_length[ids_arr].copy()
            if self.capture_final and ids_arr.size:
                main, self.rng = self.rng, self._final_rng  # the observation noise of the final obs
                try:
                    self.final_obs = self._observe(np.zeros(0, np.int64), peek=True)  # before the reset: the step heights hold
                finally:
                    self.rng = main
        super().reset_ids(ids, judge)


def _make_env(cfg: PriorConfig | None, num_envs: int, num_threads: int | None, seed: int | None,
              capture_final: bool) -> _AdapterEnv:
    cfg = cfg if cfg is not None else PriorConfig()
    return _AdapterEnv(cfg, num_envs=num_envs, num_threads=num_threads, seed=seed, capture_final=capture_final)


def _single_space(env: LocomotionEnv, dict_obs: bool, dict_keys: Sequence[str]) -> spaces.Space:
    if not dict_obs:
        low = np.full(FLAT_DIM, -np.inf, dtype=np.float32)
        high = np.full(FLAT_DIM, np.inf, dtype=np.float32)
        low[-1], high[-1] = 0.0, 1.0
        return spaces.Box(low, high, dtype=np.float32)
    spec = env.observation_spec
    unknown = [k for k in dict_keys if k not in spec and k != "depth"]
    if unknown:
        raise ValueError(f"dict_keys: unknown observation(s) {unknown}; known: {sorted(spec)}")
    out = {}
    for key in dict_keys:
        if key not in spec:  # depth switched off in the config
            continue
        shape, dtype = spec[key]
        lo, hi = _BOUNDS.get(key, (-np.inf, np.inf))
        out[key] = spaces.Box(lo, hi, shape=tuple(shape), dtype=np.dtype(dtype))
    return spaces.Dict(out)


def _convert(obs: dict[str, np.ndarray], dict_obs: bool, keys: Sequence[str]):
    """Batched (N, …) gym observations (new arrays) from a LocomotionEnv obs dict."""
    if not dict_obs:
        return np.concatenate([obs["proprio"], obs["phase"]], axis=1).astype(np.float32)
    return {k: np.array(obs[k], dtype=np.float32) for k in keys}


def _action_space(cfg: PriorConfig, bound: float | None) -> spaces.Box:
    b = float(cfg.robot.clip_actions if bound is None else bound)
    return spaces.Box(-b, b, shape=(NUM_ACTIONS,), dtype=np.float32)


def _vector_seed(seed) -> int | None:
    if seed is None or isinstance(seed, (int, np.integer)):
        return None if seed is None else int(seed)
    seeds = [int(s) for s in seed if s is not None]  # a list of per-env seeds: one batch seed from all
    return int(np.random.SeedSequence(seeds).generate_state(1)[0]) if seeds else None


class Z1GymEnv(gym.Env):
    """One Z1 env on its own terrain tile (LocomotionEnv with num_envs=1). See the module doc."""

    metadata = {"render_modes": []}

    def __init__(self, cfg: PriorConfig | None = None, *, dict_obs: bool = False,
                 dict_keys: Sequence[str] = DEFAULT_DICT_KEYS, action_bound: float | None = None,
                 num_threads: int = 1, seed: int | None = None):
        self.env = _make_env(cfg, 1, num_threads, seed, capture_final=True)
        self.cfg = self.env.cfg
        self.dict_obs = dict_obs
        self.observation_space = _single_space(self.env, dict_obs, dict_keys)
        self._keys = tuple(self.observation_space.spaces) if dict_obs else ()
        self.action_space = _action_space(self.cfg, action_bound)
        self._pending: dict[str, np.ndarray] | None = None  # new episode started inside step
        self._started = False

    def _one(self, obs: dict[str, np.ndarray]):
        batched = _convert(obs, self.dict_obs, self._keys)
        return batched[0].copy() if not self.dict_obs else {k: v[0].copy() for k, v in batched.items()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.reseed(seed)
            obs = self.env.reset()
        elif self._pending is not None:
            obs = self._pending
        else:
            obs = self.env.reset()
        self._pending = None
        self._started = True
        return self._one(obs), {}

    def step(self, action):
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = np.asarray(action, dtype=np.float32).reshape(1, NUM_ACTIONS)
        obs, reward, terminated, truncated, info = self.env.step(a)
        term, trunc = bool(terminated[0]), bool(truncated[0])
        out_info: dict[str, Any] = {"log": dict(info["log"])}
        if term or trunc:
            e = self.env
            self._pending = obs
            obs = e.final_obs
            out_info["episode_return"] = float(e.final_return[0])
            out_info["episode_length"] = int(e.final_length[0])
        return self._one(obs), float(reward[0]), term, trunc, out_info

    def close(self):
        self._pending = None
        super().close()


class Z1VectorEnv(VectorEnv):
    """N Z1 envs on one mujoco.batch.Batch, same-step autoreset. See the module doc."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, cfg: PriorConfig | None = None, num_envs: int | None = None, *, dict_obs: bool = False,
                 dict_keys: Sequence[str] = DEFAULT_DICT_KEYS, action_bound: float | None = None,
                 num_threads: int | None = None, seed: int | None = None, final_obs: bool = True):
        cfg = cfg if cfg is not None else PriorConfig()
        self.env = _make_env(cfg, int(num_envs or cfg.env.num_envs), num_threads, seed, capture_final=final_obs)
        self.cfg = cfg
        self.num_envs = self.env.num_envs
        self.dict_obs = dict_obs
        self.single_observation_space = _single_space(self.env, dict_obs, dict_keys)
        self._keys = tuple(self.single_observation_space.spaces) if dict_obs else ()
        self.single_action_space = _action_space(cfg, action_bound)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._final_obs = final_obs

    def reset(self, *, seed=None, options: dict[str, Any] | None = None):
        """Reset every env; with options={"reset_mask": (N,) bool} only those (the others keep
        their episodes and their current observation)."""
        seed = _vector_seed(seed)
        super().reset(seed=seed)
        mask = None if options is None else options.get("reset_mask")
        if seed is not None:
            self.env.reseed(seed)
            mask = None
        if mask is None:
            obs = self.env.reset()
        else:
            mask = np.asarray(mask, dtype=bool).reshape(self.num_envs)
            self.env.reset_ids(np.flatnonzero(mask))
            obs = self.env._observe()
            self.env._obs = obs
        return _convert(obs, self.dict_obs, self._keys), {}

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, NUM_ACTIONS)
        obs, reward, terminated, truncated, info = self.env.step(a)
        infos: dict[str, Any] = {"log": dict(info["log"])}
        e = self.env
        ids = e.final_ids
        if ids.size:
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[ids] = True
            ret = np.zeros(self.num_envs)
            ret[ids] = e.final_return
            length = np.zeros(self.num_envs, dtype=np.int64)
            length[ids] = e.final_length
            infos["final_info"] = {"episode_return": ret, "_episode_return": mask.copy(),
                                   "episode_length": length, "_episode_length": mask.copy()}
            infos["_final_info"] = mask.copy()
            if self._final_obs and e.final_obs is not None:
                final = _convert(e.final_obs, self.dict_obs, self._keys)
                arr = np.full(self.num_envs, None, dtype=object)
                for i in ids:
                    arr[i] = final[i].copy() if not self.dict_obs else {k: v[i].copy() for k, v in final.items()}
                infos["final_obs"] = arr
                infos["_final_obs"] = mask.copy()
        return (_convert(obs, self.dict_obs, self._keys), np.asarray(reward, dtype=np.float32).copy(),
                np.asarray(terminated, dtype=bool).copy(), np.asarray(truncated, dtype=bool).copy(), infos)

    def close_extras(self, **kwargs):
        pass
