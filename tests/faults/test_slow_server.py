"""A sim server that answers too slowly is timed out, left out of that rollout, and joins again once it
answers: real sim-server processes, one of them frozen with SIGSTOP for longer than the learner's step
timeout (RemoteVecEnv `step_timeout_s`; `prior learner` uses the default, 10 s) and thawed with SIGCONT.

While it was frozen its queued step request waited; thawed, it runs that stale step and replies into the
void (the query timed out), then answers the learner's info and reset at the next sync like a new member."""

from __future__ import annotations

import logging
import signal
import time

import torch

from services.learner.envs.remote_env import RemoteVecEnv
from tests.faults.procs import TINY
from tests.sim_server.processes import live_ids, wait_until

STEP_TIMEOUT_S = 1.5


def test_a_frozen_server_is_timed_out_left_out_and_rejoins(launcher, loopback, tmp_path, caplog):
    servers = {sid: launcher.start(["sim-server", "--connect", loopback.endpoint, "--id", sid, *TINY],
                                   tmp_path / f"{sid}.log") for sid in ("a", "b")}
    env = None
    try:
        for s in servers.values():
            s.wait_for("READY", 120)
        assert wait_until(lambda: {"a", "b"} <= live_ids(loopback.session), timeout_s=20)
        env = RemoteVecEnv(loopback.session, step_timeout_s=STEP_TIMEOUT_S, min_servers=2, wait_for_servers_s=20,
                           preset="fault-tiny")
        env.reset()
        actions = torch.zeros(env.num_envs, 12)
        env.step(actions)
        b = next(m for m in env.members if m.server_id == "b").columns

        servers["b"].signal(signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            with caplog.at_level(logging.WARNING, logger="prior.learner.remote_env"):
                obs, reward, _, _ = env.step(actions)
            waited = time.monotonic() - t0
            assert STEP_TIMEOUT_S - 0.2 < waited < STEP_TIMEOUT_S + 3.0  # the timeout, not the freeze
            assert not env.valid_mask[b].any() and env.valid_mask[:b.start].all()
            assert (obs["proprio"][b] == 0).all() and torch.isfinite(obs["proprio"]).all()
            assert any("dropping sim server b" in r.message and "timed out" in r.message for r in caplog.records)
            t1 = time.monotonic()
            env.step(actions)  # the rest of the rollout goes on at full speed without b
            assert time.monotonic() - t1 < STEP_TIMEOUT_S
            time.sleep(max(0.0, 2 * STEP_TIMEOUT_S - (time.monotonic() - t0)))  # frozen past two timeouts
        finally:
            servers["b"].signal(signal.SIGCONT)

        assert env.sync_membership() is True  # b answers again: joined again, reset
        assert [m.server_id for m in env.members] == ["a", "b"] and all(m.alive for m in env.members)
        env.reset()
        for _ in range(3):
            obs, _, _, _ = env.step(actions)
        assert env.valid_mask.all() and (obs["proprio"][b] != 0).any()
    finally:
        if env is not None:
            env.close()
        for s in servers.values():
            s.signal(signal.SIGCONT)
            s.kill()
