"""RemoteVecEnv over real sim-server subprocesses on loopback Zenoh: concurrent stepping, the
same observations as the in-process env, a server killed mid-rollout, a server that joins late."""

import signal
import time

import numpy as np
import pytest
import torch

from prior_common.config import load_preset
from prior_common.env import LocomotionEnv
from services.learner.envs.remote_env import RemoteVecEnv
from services.learner.envs.local_env import LocalVecEnv
from tests.sim_server.processes import LoopbackRouter, ServerProcess, SimClient, live_ids, wait_until

pytestmark = pytest.mark.slow  # real sim-server processes: `-m "not slow"` skips them

STEP_TIMEOUT_S = 10.0


@pytest.fixture
def loopback():
    r = LoopbackRouter()
    yield r
    r.close()


@pytest.fixture
def servers(loopback):
    started: list[ServerProcess] = []

    def start(*ids: str, seeds: dict[str, int] | None = None, extra: dict[str, tuple] | None = None
              ) -> list[ServerProcess]:
        new = []
        for sid in ids:  # one process each, all building their envs at once
            args = (("--seed", str(seeds[sid])) if seeds else ()) + ((extra or {}).get(sid, ()))
            new.append(ServerProcess(loopback.endpoint, sid, *args, wait=False))
        started.extend(new)  # before waiting: a failed start still gets every process killed
        for s in new:
            s.wait_ready()
        assert wait_until(lambda: set(ids) <= live_ids(loopback.session))
        return new

    yield start
    for s in started:
        s.kill()


def remote_env(loopback, n_servers: int) -> RemoteVecEnv:
    env = RemoteVecEnv(loopback.session, step_timeout_s=STEP_TIMEOUT_S, min_servers=n_servers, wait_for_servers_s=20)
    assert len(env.members) == n_servers
    return env


def test_two_servers_step_concurrently_with_the_local_env_observations(loopback, servers):
    servers("a", "b", seeds={"a": 1, "b": 2})
    env = remote_env(loopback, 2)
    local = LocalVecEnv(LocomotionEnv(load_preset("cpu-small"), num_envs=4, num_threads=1, seed=2))
    try:
        assert env.num_envs == 8 and env.num_actions == 12 and [m.server_id for m in env.members] == ["a", "b"]
        obs = env.reset()  # the second reset of each server (the first was at join)
        ref = local.reset()  # the second of the local env too (the first was in its constructor)
        assert obs.batch_size == torch.Size([8]) and set(obs.keys()) == set(ref.keys())
        for k in ref.keys():
            assert obs[k].dtype == torch.float32 and obs[k].shape[1:] == ref[k].shape[1:]
            tol = 0.5e-3 / 3.0 + 1e-6 if k == "depth" else 0.0  # depth travels as uint16 mm
            torch.testing.assert_close(obs[k][4:], ref[k], atol=tol, rtol=0)  # server b == in-process, seed 2

        rng = np.random.default_rng(0)
        for _ in range(5):
            actions = torch.from_numpy(rng.uniform(-1, 1, (8, 12)).astype(np.float32))
            obs, rewards, dones, extras = env.step(actions)
            ref_obs, ref_rewards, ref_dones, ref_extras = local.step(actions[4:])
            torch.testing.assert_close(rewards[4:], ref_rewards)
            torch.testing.assert_close(obs["proprio"][4:], ref_obs["proprio"])
            assert torch.equal(dones[4:], ref_dones)
        assert rewards.shape == (8,) and dones.dtype == torch.bool and extras["time_outs"].shape == (8,)
        assert "/terrain/level" in extras["log"] and set(extras["log"]) == set(ref_extras["log"])
        assert bool(env.valid_mask.all()) and env.episode_length_buf.shape == (8,)
        assert env.sync_membership() is False and env.num_envs == 8
        assert env.stats.steps == 5 and env.stats.bytes_received > 0
    finally:
        env.close()


def test_killed_server_is_dropped_mid_rollout_and_removed_at_sync(loopback, servers):
    a, b = servers("a", "b")
    env = remote_env(loopback, 2)
    try:
        env.reset()
        for _ in range(3):
            env.step(torch.zeros(8, 12))
        b.kill()
        obs, rewards, dones, _ = env.step(torch.zeros(8, 12))  # b's reply never comes: dropped
        for _ in range(2):
            obs, rewards, dones, _ = env.step(torch.zeros(8, 12))
        assert env.valid_mask.tolist() == [True] * 4 + [False] * 4
        assert env.num_envs == 8  # the layout holds until the iteration boundary
        assert float(obs["proprio"][4:].abs().sum()) == 0.0 and float(rewards[4:].abs().sum()) == 0.0
        assert not bool(dones[4:].any())
        assert float(obs["proprio"][:4].abs().sum()) > 0.0
        assert env.sync_membership() is True
        assert env.num_envs == 4 and [m.server_id for m in env.members] == ["a"] and bool(env.valid_mask.all())
        obs = env.reset()
        obs, _, _, _ = env.step(torch.zeros(4, 12))
        assert obs.batch_size == torch.Size([4])
    finally:
        env.close()


def test_cleanly_stopped_server_leaves_by_liveliness(loopback, servers):
    a, b = servers("a", "b")
    env = remote_env(loopback, 2)
    try:
        env.reset()
        assert b.stop() == 0  # SIGTERM: the server withdraws its token and exits 0
        assert wait_until(lambda: "b" not in live_ids(loopback.session))
        env.step(torch.zeros(8, 12))
        assert env.valid_mask.tolist() == [True] * 4 + [False] * 4
        assert env.sync_membership() is True and env.num_envs == 4
    finally:
        env.close()


def test_late_server_joins_at_the_next_sync_only_and_an_incompatible_one_never(loopback, servers):
    servers("a")
    env = remote_env(loopback, 1)
    try:
        env.reset()
        env.step(torch.zeros(4, 12))
        servers("late", "odd", extra={"odd": ("--set", "sensors.depth.enabled=false")})  # odd: no depth obs
        env.step(torch.zeros(4, 12))  # mid-rollout: membership is unchanged
        assert env.num_envs == 4
        assert env.sync_membership() is True
        assert env.num_envs == 8 and [m.server_id for m in env.members] == ["a", "late"]
        assert env.sync_membership() is False  # odd stays refused (until it leaves)
        obs = env.reset()
        obs, rewards, _, _ = env.step(torch.zeros(8, 12))
        assert obs.batch_size == torch.Size([8]) and bool(env.valid_mask.all())
        assert float(obs["proprio"][4:].abs().sum()) > 0.0
    finally:
        env.close()


def test_hung_server_times_out_is_dropped_and_rejoins_when_it_recovers(loopback, servers):
    a, b = servers("a", "b")
    env = RemoteVecEnv(loopback.session, step_timeout_s=1.0, min_servers=2, wait_for_servers_s=20)
    try:
        env.reset()
        env.step(torch.zeros(8, 12))
        b.proc.send_signal(signal.SIGSTOP)  # hung, but its link and token stay up
        try:
            start = time.monotonic()
            env.step(torch.zeros(8, 12))
            assert time.monotonic() - start < 5.0
            assert env.valid_mask.tolist() == [True] * 4 + [False] * 4
            env.step(torch.zeros(8, 12))  # the rollout goes on without it, no waiting
        finally:
            b.proc.send_signal(signal.SIGCONT)
        assert env.sync_membership() is True  # it answers again: re-joined with a reset
        assert env.num_envs == 8 and bool(env.valid_mask.all())
        env.step(torch.zeros(8, 12))
        assert bool(env.valid_mask.all())
    finally:
        env.close()


def test_server_reset_by_someone_else_is_dropped_then_rejoins(loopback, servers):
    servers("a")
    env = remote_env(loopback, 1)
    try:
        env.reset()
        env.step(torch.zeros(4, 12))
        SimClient(loopback.session, "a").reset()  # its counter goes back to 0: our next step is refused
        env.step(torch.zeros(4, 12))
        assert not bool(env.valid_mask.any())
        assert env.sync_membership() is True  # still alive: it rejoins, reset
        assert env.num_envs == 4 and bool(env.valid_mask.all())
        env.step(torch.zeros(4, 12))
        assert bool(env.valid_mask.all())
    finally:
        env.close()


def test_a_server_of_another_preset_is_refused_by_name(loopback, servers, caplog):
    """A learner started by hand with one preset and a sim server with another: the server is not
    joined, and the message names both presets; a learner of the server's preset joins it."""
    import logging

    servers("a")  # cpu-small (tests/sim_server/processes.py)
    with caplog.at_level(logging.WARNING, logger="prior.learner.remote_env"):
        env = RemoteVecEnv(loopback.session, min_servers=1, wait_for_servers_s=5, preset="flat-blind")
    try:
        assert env.members == [] and env.num_envs == 0
        refusal = [r.getMessage() for r in caplog.records if "not joined" in r.getMessage()]
        assert refusal and "'cpu-small'" in refusal[0] and "'flat-blind'" in refusal[0], refusal
    finally:
        env.close()
    env = RemoteVecEnv(loopback.session, min_servers=1, wait_for_servers_s=20, preset="cpu-small")
    try:
        assert [m.server_id for m in env.members] == ["a"]
    finally:
        env.close()


def test_a_staggered_reset_reaches_the_servers_and_spreads_their_episode_ends(loopback, servers):
    """The learner's reset(stagger=True) travels in the reset request: a server's envs time out at the steps
    the in-process env of the same seed and config times them out, not all at once."""
    servers("a", seeds={"a": 2}, extra={"a": ("--set", "env.episode_s=0.2")})  # 10 control steps
    env = remote_env(loopback, 1)
    local = LocalVecEnv(LocomotionEnv(load_preset("cpu-small", {"env": {"episode_s": 0.2}}), num_envs=4,
                                      num_threads=1, seed=2))
    try:
        env.reset(stagger=True)
        local.reset(stagger=True)
        first_end = np.full(4, -1)
        for t in range(10):
            _, _, dones, extras = env.step(torch.zeros(4, 12))
            _, _, ref_dones, ref_extras = local.step(torch.zeros(4, 12))
            assert torch.equal(dones, ref_dones) and torch.equal(extras["time_outs"], ref_extras["time_outs"])
            first_end[(first_end < 0) & dones.numpy()] = t
        assert np.all(first_end >= 0) and len(set(first_end.tolist())) > 1
    finally:
        env.close()
