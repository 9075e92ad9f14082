"""The remote policy API on real Zenoh (loopback), with the shipped flat-blind policy (mirror-averaged)
and a small real depth checkpoint: actions over a recorded sequence equal the in-process policy's for
1 and for 8 concurrent clients (sharing forward passes); sessions are isolated; the idle TTL, the
explicit release, eviction from the bounded table and a server restart are reported to the client
(`state_expired`), never silent; every bad input gets an error while concurrent good clients keep
their replies."""

from __future__ import annotations

import threading
import time

import msgpack
import numpy as np
import pytest

from prior_common.client import (
    ACT_TYPE, ActReply, ActRequest, PolicyClient, PolicyError, PolicyInfo, StateExpired)
from prior_common.protocol.codec import pack, unpack
from services.learner.serving.policy_server import PolicyService
from services.learner.serving.shipped import load_policy
from tests.learner.helpers import small_runner
from tests.serving.helpers import record_sequence, rows, serving
from tests.sim_server.processes import free_endpoint

ATOL = 1e-5


@pytest.fixture(scope="module")
def flat_blind():
    return load_policy("flat-blind")


@pytest.fixture(scope="module")
def recorded(flat_blind):
    """8 robots walking 30 steps with the in-process policy; robot 0 restarts at step 15."""
    return record_sequence(flat_blind, robots=8, steps=30, reset_at=15)


@pytest.fixture(scope="module")
def server():
    service = PolicyService("flat-blind", window_ms=5.0)
    with serving(service) as endpoint:
        yield service, endpoint


def replay(client: PolicyClient, recorded, lo: int, hi: int, steps: int | None = None, barrier=None):
    frames, resets, actions = recorded
    out = []
    for t in range(steps or len(frames)):
        if barrier is not None:
            barrier.wait()
        reply = client.act_reply(rows(frames[t], lo, hi), reset=resets[t][lo:hi])
        np.testing.assert_allclose(reply.actions, actions[t][lo:hi], atol=ATOL, rtol=0)
        out.append(reply)
    return out


def test_one_client_equals_the_in_process_policy_and_info_is_typed(server, recorded):
    service, endpoint = server
    client = PolicyClient(connect=endpoint)
    try:
        info = client.info_typed()
        assert isinstance(info, PolicyInfo) and info.backend == "torch" and info.symmetric_inference
        assert info.observations == {"proprio": [45], "phase": [1]} and info.control_dt == pytest.approx(0.02)
        assert info.config["name"] == "flat-blind" and info.batching["window_ms"] == 5.0
        assert info.joint_names[0] == "left_hip_pitch" and len(info.default_joint_pos) == 12
        replies = replay(client, recorded, 0, 2)  # two robots, robot 0 restarting half-way
        assert {r.iteration for r in replies} == {service.loaded.iteration}
        assert all(r.server == info.server for r in replies) and [r.seq for r in replies] == list(range(30))
    finally:
        client.close()


def test_eight_concurrent_clients_share_forward_passes_and_each_gets_its_own_actions(server, recorded):
    service, endpoint = server
    clients = [PolicyClient(connect=endpoint) for _ in range(8)]
    barrier = threading.Barrier(8, timeout=30)
    results, errors = [None] * 8, []

    def run(k):
        try:
            results[k] = replay(clients[k], recorded, k, k + 1, barrier=barrier)
        except Exception as err:  # noqa: BLE001
            errors.append(err)
            barrier.abort()

    threads = [threading.Thread(target=run, args=(k,)) for k in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60)
    for c in clients:
        c.close()
    assert not errors, errors
    assert max(r.batch for rs in results for r in rs) >= 2  # calls of several clients shared a forward pass


def test_bad_inputs_get_errors_while_concurrent_good_clients_keep_their_replies(server, recorded):
    service, endpoint = server
    good = [PolicyClient(connect=endpoint) for _ in range(3)]
    errors = []

    def run(k):
        try:
            replay(good[k], recorded, k, k + 1)
        except Exception as err:  # noqa: BLE001
            errors.append(err)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(3)]
    for th in threads:
        th.start()
    bad = PolicyClient(connect=endpoint, client_id="bad")
    ok = {"proprio": np.zeros((2, 45), np.float32), "phase": np.zeros((2, 1), np.float32)}

    def request(**change):
        msg = ActRequest("bad", dict(ok)).to_wire()
        msg.update(change)
        return msg

    def obs(**arrays):
        return {k: np.ascontiguousarray(v) for k, v in {**ok, **arrays}.items()}

    nan, inf = ok["proprio"].copy(), ok["phase"].copy()
    nan[1, 3], inf[0, 0] = np.nan, np.inf
    bad_bool = ActRequest("bad", ok, np.ones(2, bool)).to_wire()
    bad_bool["reset"]["data"] = b"\x02\x01"
    cases = {  # payload -> the error code it must get
        "shape": pack(request(obs=ActRequest("bad", obs(proprio=np.zeros((2, 40), np.float32))).to_wire()["obs"])),
        "non_finite": pack(request(obs=ActRequest("bad", obs(proprio=nan)).to_wire()["obs"])),
        "dtype": pack(request(obs=ActRequest("bad", obs(proprio=np.zeros((2, 45)))).to_wire()["obs"])),
        "size": b"\x00" * (service.max_request_bytes + 1),
        "decode": b"\xc1 not msgpack",
        "version": msgpack.packb({"v": 7, "type": ACT_TYPE}),
        "missing": pack({"type": ACT_TYPE, "client_id": "bad"}),
        "invalid": pack(request(client_id="x" * 65)),
        "type": pack(request(type="step")),
    }
    more = {  # (payload, code): the same codes from other fields
        "phase rows": (pack(request(obs=ActRequest("bad", obs(phase=np.zeros((3, 1), np.float32))).to_wire()["obs"])),
                       "shape"),
        "inf phase": (pack(request(obs=ActRequest("bad", obs(phase=inf)).to_wire()["obs"])), "non_finite"),
        "empty": (b"", "decode"),
        "not a map": (msgpack.packb([1, 2, 3]), "decode"),
        "ext type": (msgpack.packb({"v": 1, "x": msgpack.ExtType(5, b"1")}), "decode"),
        "unknown obs": (pack(request(obs=ActRequest("bad", obs(depth=np.zeros((2, 36, 64), np.float32))).to_wire()
                                     ["obs"])), "invalid"),
        "reset length": (pack(ActRequest("bad", ok, np.ones(3, bool)).to_wire()), "shape"),
        "reset bytes": (pack(bad_bool), "invalid"),
        "too many robots": (pack(ActRequest("bad", {"proprio": np.zeros((1025, 45), np.float32),
                                                    "phase": np.zeros((1025, 1), np.float32)}).to_wire()), "size"),
    }
    try:
        for _ in range(3):  # while the good clients walk
            for code, payload in [*cases.items(), *[(c, p) for p, c in more.values()]]:
                got = unpack(next(iter(bad.session.get("prior/policy/act", payload=payload, timeout=5))).ok
                             .payload.to_bytes())
                assert got["type"] == "error" and got["error"]["code"] == code, (code, got)
        with pytest.raises(PolicyError, match="NaN"):
            bad.act(obs(proprio=nan))
    finally:
        for th in threads:
            th.join(60)
        for c in [*good, bad]:
            c.close()
    assert not errors, errors


def test_a_call_out_of_order_is_refused_and_changes_nothing(server, recorded):
    _, endpoint = server
    client = PolicyClient(connect=endpoint)
    frames, resets, actions = recorded
    try:
        replay(client, recorded, 3, 4, steps=3)
        stale = ActRequest(client.client_id, rows(frames[3], 3, 4), None, seq=1)  # a duplicate of an earlier call
        reply = unpack(next(iter(client.session.get("prior/policy/act", payload=pack(stale.to_wire())))).ok
                       .payload.to_bytes())
        assert reply["error"]["code"] == "seq" and reply["error"]["expected_seq"] == 3
        for t in range(3, 6):  # the state did not move
            np.testing.assert_allclose(client.act(rows(frames[t], 3, 4), resets[t][3:4]), actions[t][3:4], atol=ATOL)
    finally:
        client.close()


def test_ttl_eviction_and_release_are_reported_never_silent(recorded):
    frames, resets, actions = recorded
    service = PolicyService("flat-blind", ttl_s=1.5, max_clients=2, evict_idle_s=0.3)
    with serving(service) as endpoint:
        a, b, c = (PolicyClient(connect=endpoint, client_id=name) for name in "abc")
        try:
            for k, client in enumerate((a, b)):
                client.act(rows(frames[0], k, k + 1), resets[0][k:k + 1])
            with pytest.raises(PolicyError) as full:  # two active clients: the newcomer waits, nobody is evicted
                c.act(rows(frames[0], 2, 3), resets[0][2:3])
            assert full.value.code == "busy"
            time.sleep(0.4)
            b.act(rows(frames[1], 1, 2), resets[1][1:2])  # b active again; a idle for 0.4 s > 0.3 s
            c.act(rows(frames[0], 2, 3), resets[0][2:3])  # evicts a, the least recently used
            with pytest.raises(StateExpired, match="evicted") as evicted:
                a.act(rows(frames[1], 0, 1))
            assert evicted.value.code == "state_expired" and "least recently used" in evicted.value.details["reason"]
            # it starts over: a fresh state acts as the in-process policy from its first step
            assert b.release() and service.info().clients["count"] == 1
            for t in range(3):
                np.testing.assert_allclose(a.act(rows(frames[t], 0, 1), np.array([True]) if t == 0 else resets[t][:1]),
                                           actions[t][:1], atol=ATOL)
            time.sleep(1.7)  # past the TTL
            with pytest.raises(StateExpired, match="idle for"):
                a.act(rows(frames[3], 0, 1))
            assert service.info().clients["expired"] >= 1
        finally:
            for client in (a, b, c):
                client.close()


def test_client_reconnects_after_a_server_restart_and_is_told_its_state_is_gone(recorded):
    frames, resets, actions = recorded
    endpoint = free_endpoint()
    with serving(PolicyService("flat-blind"), endpoint):
        client = PolicyClient(connect=endpoint, reconnect_s=20)
        first = client.act_reply(rows(frames[0], 0, 1), resets[0][:1])
        client.act(rows(frames[1], 0, 1), resets[1][:1])
    restarted, up, done = PolicyService("flat-blind"), threading.Event(), threading.Event()

    def restart():  # the server (here the router too) comes back 1 s later, while the client's call waits
        time.sleep(1.0)
        with serving(restarted, endpoint):
            up.set()
            done.wait(30)

    thread = threading.Thread(target=restart, daemon=True)
    thread.start()
    try:
        with pytest.raises(StateExpired, match="restarted"):
            client.act(rows(frames[2], 0, 1))
        assert up.is_set() and client.reconnects >= 1
        reply = client.act_reply(rows(frames[0], 0, 1), np.array([True]))  # a new episode
        np.testing.assert_allclose(reply.actions, actions[0][:1], atol=ATOL)
        assert reply.server != first.server
    finally:
        done.set()
        thread.join(10)
        client.close()


def test_depth_policy_with_uint16_depth_and_concurrent_clients(tmp_path):
    runner = small_runner(num_envs=2, depth=True)
    path = runner.save(tmp_path / "depth.pt")
    loaded = load_policy(str(path))
    frames, resets, actions = record_sequence(loaded, robots=2, steps=12, reset_at=6)
    service = PolicyService(str(path), window_ms=5.0)
    near, far = loaded.depth_range
    with serving(service) as endpoint:
        clients = [PolicyClient(connect=endpoint) for _ in range(2)]
        errors = []

        def run(k):
            try:
                for t in range(len(frames)):
                    obs = rows(frames[t], k, k + 1)
                    if k == 1:  # the wire's uint16 mm: as close as the mm quantisation allows
                        obs["depth"] = np.rint((near + obs["depth"] * (far - near)) * 1000).astype(np.uint16)
                    got = clients[k].act(obs, resets[t][k:k + 1])
                    np.testing.assert_allclose(got, actions[t][k:k + 1], atol=ATOL if k == 0 else 5e-3)
            except Exception as err:  # noqa: BLE001
                errors.append(err)

        threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(60)
        for c in clients:
            c.close()
    assert not errors, errors
    assert service.info().observations["depth"] == [36, 64]


def test_in_process_handle_act_and_typed_messages_round_trip(flat_blind):
    service = PolicyService("flat-blind")
    obs = {"proprio": np.zeros((3, 45), np.float32), "phase": np.zeros((3, 1), np.float32)}
    reply = ActReply.from_wire(unpack(service.handle_act(pack(ActRequest("x", obs, np.ones(3, bool), 0).to_wire()))))
    assert reply.actions.shape == (3, 12) and reply.iteration == flat_blind.iteration and reply.batch == 1
    reference = flat_blind.inference_policy(3)
    np.testing.assert_allclose(reply.actions, reference(obs), atol=ATOL)
    assert PolicyInfo.from_wire(unpack(service.handle_info())).to_wire()["type"] == "policy_info"
