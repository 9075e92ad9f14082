"""The learner (LearnerRunner) trains over RemoteVecEnv on real sim-server subprocesses:
two servers run PPO iterations; a late server joins at an iteration boundary; a server killed
during a rollout leaves the learner finishing its iterations with the others."""

import pytest
import torch

from prior_common.config import load_preset
from services.learner.envs.remote_env import RemoteVecEnv
from services.learner.runner import LearnerRunner
from tests.sim_server.processes import LoopbackRouter, ServerProcess, live_ids, start_servers, wait_until

pytestmark = pytest.mark.slow  # real processes or a learning curve: `-m "not slow"` skips them

SERVER_EXTRA = ("--set", "sensors.depth.enabled=false")  # depth is not the point here


def learner_config():
    cfg = load_preset("cpu-small", {"sensors": {"depth": {"enabled": False}}, "learner": {
        "num_steps_per_env": 6, "num_learning_epochs": 1, "num_mini_batches": 2, "device": "cpu",
        "use_depth": False, "num_threads": 1}})
    return cfg.learner


@pytest.fixture
def loopback():
    r = LoopbackRouter()
    yield r
    r.close()


class KillOnStep(RemoteVecEnv):
    """RemoteVecEnv that SIGKILLs a server process at a chosen step (a crash mid-rollout)."""

    kill_at: int = -1
    victim: ServerProcess | None = None
    steps: int = 0

    def step(self, actions):
        if self.steps == self.kill_at and self.victim is not None:
            self.victim.kill()
        self.steps += 1
        return super().step(actions)


def test_two_servers_train_two_ppo_iterations(loopback, tmp_path):
    servers = start_servers(loopback.endpoint, ["a", "b"], *SERVER_EXTRA)
    try:
        assert wait_until(lambda: {"a", "b"} <= live_ids(loopback.session))
        env = RemoteVecEnv(loopback.session, min_servers=2, wait_for_servers_s=20)
        stats = []
        runner = LearnerRunner(env, learner_config(), out_dir=tmp_path, on_iteration=stats.append,
                               print_progress=False)
        runner.learn(2)
        assert runner.iteration == 2 and [s["num_envs"] for s in stats] == [8, 8]
        assert all(torch.isfinite(torch.tensor(s["losses"]["surrogate"])) for s in stats)
        assert (tmp_path / "checkpoints").exists()
        runner.close()
        env.close()
    finally:
        for s in servers:
            s.kill()


def test_late_join_and_crash_mid_rollout_during_training(loopback, tmp_path):
    servers = start_servers(loopback.endpoint, ["a", "b"], *SERVER_EXTRA)
    late: list[ServerProcess] = []
    try:
        assert wait_until(lambda: {"a", "b"} <= live_ids(loopback.session))
        env = KillOnStep(loopback.session, min_servers=2, wait_for_servers_s=20)
        cfg = learner_config()
        env.victim, env.kill_at = servers[1], cfg.num_steps_per_env + 3  # in iteration 2's rollout
        stats = []

        def on_iteration(s):
            stats.append(s)
            if s["iteration"] == 1:  # a server appears between iterations 1 and 2
                late.append(ServerProcess(loopback.endpoint, "late", *SERVER_EXTRA))
                assert wait_until(lambda: "late" in live_ids(loopback.session))

        runner = LearnerRunner(env, cfg, out_dir=tmp_path, on_iteration=on_iteration, print_progress=False)
        runner.learn(3)
        assert runner.iteration == 3
        # it 1: a + b; it 2: late joined, b died mid-rollout (its columns left out); it 3: a + late
        assert [s["num_envs"] for s in stats] == [8, 12, 8]
        assert stats[1]["samples"] == 8 * cfg.num_steps_per_env  # only a's and late's columns were trained on
        assert [m.server_id for m in env.members] == ["a", "late"]
        runner.close()
        env.close()
    finally:
        for s in servers + late:
            s.kill()
