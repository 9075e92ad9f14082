"""Sim servers inside the test process (a SimServer on its own Zenoh client session, serving on a thread) over
a real LocomotionEnv that can be told to misbehave: for tests that need to reach into a server."""

from __future__ import annotations

import threading

from prior_common.config import load_preset
from prior_common.env import LocomotionEnv
from prior_common.protocol.session import open_session
from services.sim_server.server import SimServer
from tests.faults.procs import TINY_PRESET

N = 4  # envs per server


class Faulty:
    """A LocomotionEnv whose next `bad` step replies carry `value` at obs[key][env, 3] (or the reward), or
    whose observations lose a column (`narrow`)."""

    def __init__(self, env: LocomotionEnv):
        self.env = env
        self.bad = 0
        self.key = "proprio"
        self.value = float("nan")
        self.env_index = 1
        self.narrow = False
        self.reset_bad = False

    def __getattr__(self, name):
        return getattr(self.env, name)

    def _spoil(self, obs):
        obs = {k: v.copy() for k, v in obs.items()}
        if self.narrow:
            obs[self.key] = obs[self.key][:, :-1]
        elif self.key != "reward":
            obs[self.key][self.env_index, 3] = self.value
        return obs

    def reset(self, stagger=False):
        obs = self.env.reset(stagger)
        return self._spoil(obs) if self.reset_bad else obs

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if self.bad > 0:
            self.bad -= 1
            obs = self._spoil(obs)
            if self.key == "reward":
                reward = reward.copy()
                reward[self.env_index] = self.value
        return obs, reward, terminated, truncated, info


class Served:
    """A SimServer on its own client session, serving on a thread."""

    def __init__(self, endpoint: str, server_id: str, seed: int):
        cfg = load_preset(TINY_PRESET)
        self.env = Faulty(LocomotionEnv(cfg, num_envs=N, num_threads=1, seed=seed))
        self.session = open_session("client", connect=endpoint)
        self.server = SimServer(self.env, self.session, server_id, preset=cfg.name, episode_rate_hz=0)
        self.stop_event = threading.Event()
        self.server.declare()
        self.thread = threading.Thread(target=self.server.serve, args=(self.stop_event,), daemon=True)
        self.thread.start()

    def stop(self) -> None:
        self.stop_event.set()
        self.thread.join(10)
        self.server.undeclare()
        self.session.close()
