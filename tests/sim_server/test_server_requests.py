"""A real sim server subprocess on loopback Zenoh: every bad request gets an error reply that
says what is wrong, and the same server then answers a valid step correctly."""

import time

import msgpack
import numpy as np
import pytest

from prior_common.protocol import EpisodeFrame, ErrorReply, encode_array, pack, unpack
from prior_common.protocol import keys
from tests.sim_server.processes import SimClient, serving, wait_until

SERVER_ID = "req-test"
MAX_REQUEST = 64 * 1024


@pytest.fixture(scope="module")
def router(loopback):
    return loopback.session


@pytest.fixture(scope="module")
def server(loopback):
    yield from serving(loopback, SERVER_ID, "--max-request-bytes", str(MAX_REQUEST))


@pytest.fixture(scope="module")
def client(router, server):
    c = SimClient(router, SERVER_ID)
    c.info()
    return c


def refused(client, kind, payload) -> ErrorReply:
    status, m = client.raw(kind, payload)
    assert status == "err", m
    return ErrorReply.from_wire(m)


def test_info_describes_the_server(client):
    info = client.info()
    assert info.server_id == SERVER_ID and info.num_envs == 4 and info.num_actions == 12
    assert info.observation_spec["depth"].wire_dtype == "uint16"
    assert info.observation_spec["proprio"].shape == (45,)
    assert info.depth.near_m < info.depth.far_m
    assert info.terrain["tiles"] and {"box_pos", "box_size", "kind", "level", "origin"} <= set(info.terrain["tiles"][0])
    assert info.max_request_bytes == MAX_REQUEST and info.preset == "cpu-small"
    assert info.config["env"]["decimation"] >= 1


def test_step_before_reset_is_refused_then_reset_gives_normalised_obs(client):
    if client.was_reset:
        pytest.skip("the module's server was already reset (test run out of order)")
    e = refused(client, "step", pack({"type": "step", "step": 0,
                                      "actions": encode_array(np.zeros((4, 12), np.float32))}))
    assert e.code == "not_reset"
    reset = client.reset()
    assert reset.next_step == 0
    assert set(reset.obs) == set(client.info_reply.observation_spec)
    depth = reset.obs["depth"]
    assert depth.dtype == np.float32 and depth.shape == (4, 36, 64) and 0.0 <= depth.min() and depth.max() <= 1.0
    client.step()


BAD_ACTIONS = {
    "wrong dtype": (encode_array(np.zeros((4, 12), np.float64)), "dtype", "actions.dtype"),
    "wrong shape": (encode_array(np.zeros((4, 11), np.float32)), "shape", "actions.shape"),
    "wrong env count": (encode_array(np.zeros((5, 12), np.float32)), "shape", "actions.shape"),
    "bytes short": ({"dtype": "float32", "shape": [4, 12], "data": bytes(100)}, "shape", "actions.data"),
    "bad dtype name": ({"dtype": "object", "shape": [4, 12], "data": bytes(192)}, "dtype", "actions.dtype"),
    "not an array": ([0.0] * 48, "type", "actions"),
}


@pytest.mark.parametrize("name", sorted(BAD_ACTIONS))
def test_bad_actions_are_refused_and_the_server_goes_on(client, name):
    actions, code, field = BAD_ACTIONS[name]
    e = refused(client, "step", pack({"type": "step", "step": client.counter, "actions": actions}))
    assert (e.code, e.field) == (code, field), e
    client.step()


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_are_refused(client, value):
    a = np.zeros((4, 12), np.float32)
    a[1, 3] = value
    e = refused(client, "step", pack({"type": "step", "step": client.counter, "actions": encode_array(a)}))
    assert (e.code, e.field) == ("non_finite", "actions") and "NaN or Inf" in e.message
    client.step()


@pytest.mark.parametrize("payload, code", [
    (b"garbage bytes \x00\xff", "decode"),
    (b"", "decode"),
    (msgpack.packb([1, 2, 3]), "decode"),
    (msgpack.packb({"v": 99, "type": "step", "step": 0}), "version"),
    (msgpack.packb({"type": "step", "step": 0}), "version"),
    (pack({"type": "reset"}), "type"),
    (pack({"type": "step", "step": "one"}), "type"),
])
def test_garbage_and_wrong_messages_are_refused(client, payload, code):
    e = refused(client, "step", payload)
    assert e.code == code, e
    client.step()


def test_oversized_payload_is_refused(client):
    payload = pack({"type": "step", "step": client.counter, "pad": b"x" * (2 * MAX_REQUEST)})
    e = refused(client, "step", payload)
    assert e.code == "size" and str(MAX_REQUEST) in e.message
    client.step()


def test_replayed_and_future_step_counters_are_refused(client):
    reply = client.step()
    replay = pack({"type": "step", "step": reply.step, "actions": encode_array(np.zeros((4, 12), np.float32))})
    e = refused(client, "step", replay)
    assert (e.code, e.field, e.expected_step) == ("step_counter", "step", client.counter)
    assert "duplicated or late" in e.message
    ahead = pack({"type": "step", "step": client.counter + 5, "actions": encode_array(np.zeros((4, 12), np.float32))})
    assert refused(client, "step", ahead).expected_step == client.counter
    client.step()


def test_bad_reset_and_info_requests_are_refused(client):
    assert refused(client, "reset", b"\x00").code == "decode"
    assert refused(client, "reset", pack({"type": "step"})).code == "type"
    assert refused(client, "info", msgpack.packb({"v": 0})).code == "version"
    client.step()


def test_step_replies_carry_rewards_dones_and_logs(client):
    rng = np.random.default_rng(0)
    reply = client.step(rng.uniform(-1, 1, (4, 12)).astype(np.float32))
    assert reply.reward.shape == (4,) and reply.reward.dtype == np.float32 and np.isfinite(reply.reward).all()
    assert reply.terminated.dtype == bool and reply.truncated.shape == (4,)
    assert "terrain/level" in reply.log and any(k.startswith("reward/") for k in reply.log)
    assert reply.sim_s > 0


def test_episode_stream_is_rate_limited_and_decodes(router, client):
    frames = []
    sub = router.declare_subscriber(keys.episodes(SERVER_ID), lambda s: frames.append(s.payload.to_bytes()))
    try:
        assert wait_until(lambda: (client.step(), len(frames) > 0)[1], timeout_s=10)
        start, count0 = time.monotonic(), len(frames)
        for _ in range(40):
            client.step()
        elapsed = time.monotonic() - start
        assert len(frames) - count0 <= elapsed * 30 + 2
    finally:
        sub.undeclare()
    frame = EpisodeFrame.from_wire(unpack(frames[-1]))
    assert frame.server_id == SERVER_ID and frame.step > 0 and frame.qpos.shape[0] == frame.env_ids.shape[0] == 4
    assert frame.depth.dtype == np.uint16 and frame.depth.shape == (36, 64)
    assert frame.height_scan.shape == (17, 11) and frame.tile.shape == (4, 2)
    assert frame.reward_terms and frame.sim_time > 0
