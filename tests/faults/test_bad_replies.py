"""Data faults at the learner's entry (RemoteVecEnv), with real LocomotionEnv batches served by SimServer
over real Zenoh (loopback): a reply with NaN/Inf or a blown-up value is left out (its server's columns
invalid for the rollout, zeros handed on, counted per server), a server that keeps sending them is dropped
and refused until it restarts; a reply of the wrong shape drops its server with a message naming the
server and the key; NaN actions are refused before they are sent; a server restarted with the same id is a
new server (its instance id), joined again at the next sync."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch

from services.learner.envs.remote_env import NonFiniteActions, RemoteVecEnv
from tests.faults.inproc import N, Served
from tests.sim_server.processes import live_ids, wait_until


@pytest.fixture
def system(loopback):
    servers: dict[str, Served] = {}
    envs: list[RemoteVecEnv] = []

    def start(*ids: str) -> RemoteVecEnv:
        for i, sid in enumerate(ids):
            servers[sid] = Served(loopback.endpoint, sid, seed=i + 1)
        assert wait_until(lambda: set(ids) <= live_ids(loopback.session))
        env = RemoteVecEnv(loopback.session, step_timeout_s=10, min_servers=len(ids), wait_for_servers_s=10,
                           preset="fault-tiny")
        envs.append(env)
        assert [m.server_id for m in env.members] == sorted(ids)
        return env

    yield start, servers
    for env in envs:
        env.close()
    for s in servers.values():
        s.stop()


def zero_actions(env: RemoteVecEnv) -> torch.Tensor:
    return torch.zeros(env.num_envs, 12)


def columns(env: RemoteVecEnv, server_id: str) -> slice:
    return next(m.columns for m in env.members if m.server_id == server_id)


@pytest.mark.parametrize("key, value", [("proprio", float("nan")), ("height_scan", float("inf")),
                                        ("privileged", 1e9), ("reward", float("-inf"))])
def test_a_bad_reply_is_left_out_counted_and_never_reaches_the_learner(system, key, value, caplog):
    start, servers = system
    env = start("a", "b")
    env.reset()
    b = columns(env, "b")
    servers["b"].env.key, servers["b"].env.value, servers["b"].env.bad = key, value, 1
    with caplog.at_level(logging.WARNING, logger="prior.learner.remote_env"):
        obs, reward, dones, _ = env.step(zero_actions(env))
    assert env.valid_mask[columns(env, "a")].all() and not env.valid_mask[b].any()
    assert all(torch.isfinite(v).all() for v in obs.values()) and torch.isfinite(reward).all()
    assert (obs["proprio"][b] == 0).all() and (reward[b] == 0).all()
    assert env.bad_replies == {"b": 1} and env.stats.bad_replies == 1
    what = "reward" if key == "reward" else f"obs.{key}"
    assert any("sim server b" in r.message and f"{what}[1" in r.message for r in caplog.records), caplog.text

    obs, reward, _, _ = env.step(zero_actions(env))  # a good reply: b goes on, out of this rollout only
    assert [m.server_id for m in env.members if m.alive] == ["a", "b"] and not env.valid_mask[b].any()
    assert (obs["proprio"][b] != 0).any() and env.bad_replies == {"b": 1}
    assert env.sync_membership() is False and env.valid_mask.all()  # the next rollout has b again


def test_a_server_that_keeps_sending_bad_values_is_dropped_and_refused_until_it_restarts(system, loopback, caplog):
    start, servers = system
    env = start("a", "b")
    env.reset()
    servers["b"].env.bad = 100
    with caplog.at_level(logging.WARNING, logger="prior.learner.remote_env"):
        for _ in range(env.max_bad_replies):
            obs, _, _, _ = env.step(zero_actions(env))
    assert env.bad_replies == {"b": env.max_bad_replies}
    assert [m.server_id for m in env.members if m.alive] == ["a"]
    drop = [r.message for r in caplog.records if "dropping sim server b" in r.message]
    assert drop and "3 step replies in a row with bad values" in drop[0] and "obs.proprio[1, 3] = nan" in drop[0]
    assert "refused until it restarts" in drop[0]
    assert env.sync_membership() is True and [m.server_id for m in env.members] == ["a"]  # refused
    assert env.sync_membership() is False and env.num_envs == N
    env.reset()
    env.step(zero_actions(env))  # a trains on alone

    servers.pop("b").stop()  # b restarts (its token goes), healthy
    assert wait_until(lambda: "b" not in live_ids(loopback.session))
    servers["b"] = Served(loopback.endpoint, "b", seed=5)
    assert wait_until(lambda: "b" in live_ids(loopback.session))
    assert env.sync_membership() is True and [m.server_id for m in env.members] == ["a", "b"]
    env.reset()
    obs, _, _, _ = env.step(zero_actions(env))
    assert env.valid_mask.all() and all(torch.isfinite(v).all() for v in obs.values())


def test_a_reply_of_the_wrong_shape_drops_its_server_naming_it_and_the_key(system, caplog):
    start, servers = system
    env = start("a", "b")
    env.reset()
    servers["b"].env.narrow, servers["b"].env.bad = True, 1
    with caplog.at_level(logging.WARNING, logger="prior.learner.remote_env"):
        env.step(zero_actions(env))
    assert not env.valid_mask[columns(env, "b")].any() and env.valid_mask[columns(env, "a")].all()
    drop = [r.message for r in caplog.records if "dropping sim server b" in r.message]
    assert drop and "obs.proprio" in drop[0] and "shape" in drop[0], caplog.text


def test_bad_first_observations_keep_a_server_out(system, loopback, caplog):
    start, servers = system
    env = start("a")
    servers["c"] = Served(loopback.endpoint, "c", seed=9)
    servers["c"].env.reset_bad = True
    assert wait_until(lambda: "c" in live_ids(loopback.session))
    with caplog.at_level(logging.WARNING, logger="prior.learner.remote_env"):
        env.sync_membership()
    assert [m.server_id for m in env.members] == ["a"]
    assert any("server c not joined" in r.message and "obs.proprio[1, 3] = nan" in r.message
               for r in caplog.records), caplog.text


def test_non_finite_actions_are_refused_before_they_are_sent(system):
    start, servers = system
    env = start("a", "b")
    env.reset()
    actions = zero_actions(env)
    actions[columns(env, "b").start + 2, 7] = float("nan")
    requests = servers["b"].server.requests
    with pytest.raises(NonFiniteActions, match=r"actions\[6, 7\] = nan \(sim server b, its env 2\)"):
        env.step(actions)
    assert servers["b"].server.requests == requests and servers["a"].server.requests == requests


def test_a_server_restarted_with_the_same_id_is_a_new_server(system, loopback, caplog):
    start, servers = system
    env = start("a", "b")
    env.reset()
    env.step(zero_actions(env))
    old = next(m for m in env.members if m.server_id == "b").instance
    servers.pop("b").stop()
    servers["b"] = Served(loopback.endpoint, "b", seed=7)  # the same id, a new process: fresh envs, no counter
    assert servers["b"].server.instance != old
    assert wait_until(lambda: env._live.departures("b") >= 1 and "b" in env._live.ids())
    with caplog.at_level(logging.WARNING, logger="prior.learner.remote_env"):
        env.step(zero_actions(env))  # the restart is noticed before the step is sent
    assert not env.valid_mask[columns(env, "b")].any()
    assert any("dropping sim server b" in r.message and "came back" in r.message for r in caplog.records)
    assert servers["b"].server.requests == 0  # nothing was sent to the new process
    assert env.sync_membership() is True
    member = next(m for m in env.members if m.server_id == "b")
    assert member.alive and member.instance == servers["b"].server.instance
    env.reset()
    env.step(zero_actions(env))
    assert env.valid_mask.all()


def test_a_restart_between_syncs_is_joined_again_at_the_sync(system, loopback):
    start, servers = system
    env = start("a", "b")
    env.reset()
    env.step(zero_actions(env))
    servers.pop("b").stop()
    servers["b"] = Served(loopback.endpoint, "b", seed=7)
    assert wait_until(lambda: env._live.departures("b") >= 1 and "b" in env._live.ids())
    assert env.sync_membership() is True  # dropped and joined again in the same sync, reset
    member = next(m for m in env.members if m.server_id == "b")
    assert member.instance == servers["b"].server.instance and servers["b"].server.next_step == 0
    env.reset()
    _, _, _, _ = env.step(zero_actions(env))
    assert env.valid_mask.all() and np.all([m.alive for m in env.members])


def test_an_empty_liveliness_answer_does_not_drop_live_servers(system, monkeypatch):
    """Through a router in another process a liveliness get now and then answers nothing at all while every
    token is alive: the subscriber's view keeps the members."""
    start, servers = system
    env = start("a", "b")
    monkeypatch.setattr(env._live, "query", lambda timeout_s=2.0: set())
    assert env.sync_membership() is False and [m.server_id for m in env.members] == ["a", "b"]
