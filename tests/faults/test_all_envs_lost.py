"""A rollout that loses every env (every sim server fails in it: the router restarted, the only server was
killed or froze) has nothing to learn from; the learner must collect again once servers are back, not
update on an empty rollout. Here both sim servers go away mid-rollout and come back at once (a restart
with the same ids), and a real LearnerRunner on RemoteVecEnv must finish its iterations.

Today LearnerRunner hands the empty rollout to the update, which raises (`torch.tensor_split: number of
sections must be larger than 0`), and `prior learner` exits 1: seen with the standalone router SIGKILLed
mid-rollout (tests/faults/test_router_restart.py fails when its random kill lands in a rollout). The fix
belongs in services/learner/runner.py (a rollout with no valid column is not updated on); until it is
there this test is an expected failure (strict: it fails loudly once the fix is in, so the marker goes)."""

from __future__ import annotations

import pytest

from prior_common.config import load_preset
from services.learner.envs.remote_env import RemoteVecEnv
from services.learner.runner import LearnerRunner
from tests.faults.inproc import Served
from tests.faults.procs import TINY_PRESET
from tests.sim_server.processes import live_ids, wait_until


class RestartAllAt(RemoteVecEnv):
    """Before step `at` (counted over the whole run), every server stops and starts again (same ids)."""

    at = -1
    restart = None
    steps = 0

    def step(self, actions):
        if self.steps == self.at and self.restart is not None:
            self.restart()
        self.steps += 1
        return super().step(actions)


def test_a_rollout_that_lost_every_env_is_collected_again(loopback, tmp_path):
    servers = {sid: Served(loopback.endpoint, sid, seed=i + 1) for i, sid in enumerate(("a", "b"))}
    assert wait_until(lambda: {"a", "b"} <= live_ids(loopback.session))
    cfg = load_preset(TINY_PRESET).learner
    env = RestartAllAt(loopback.session, step_timeout_s=10, min_servers=2, wait_for_servers_s=10,
                       preset="fault-tiny")

    def restart():
        for i, sid in enumerate(("a", "b")):
            servers.pop(sid).stop()
        assert wait_until(lambda: not ({"a", "b"} & live_ids(loopback.session)))
        for i, sid in enumerate(("a", "b")):
            servers[sid] = Served(loopback.endpoint, sid, seed=10 + i)

    env.at, env.restart = cfg.num_steps_per_env + 1, restart  # in the second rollout
    stats = []
    runner = LearnerRunner(env, cfg, out_dir=tmp_path, on_iteration=stats.append, print_progress=False)
    try:
        runner.learn(3)
        assert runner.iteration == 3 and len(stats) == 3 and all(s["samples"] > 0 for s in stats)
    finally:
        runner.close()
        env.close()
        for s in servers.values():
            s.stop()
