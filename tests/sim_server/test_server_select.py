"""A viewer's select (`prior/sim/<id>/select`) changes which env the episode stream carries, on a real
sim server subprocess over loopback Zenoh; bad selects are logged and ignored, the stream goes on."""

import pickle
import threading

import msgpack
import numpy as np
import pytest

from prior_common.protocol import EpisodeFrame, SelectRequest, mm_to_normalized_depth, pack, unpack
from prior_common.protocol import keys
from tests.sim_server.processes import SimClient, serving, wait_until

pytestmark = pytest.mark.timeout(120)

SERVER_ID = "select-test"
WATCH = 2  # the server watches envs 0 and 1 of its 4; a selected env beyond them joins the frame


@pytest.fixture(scope="module")
def server(loopback):
    yield from serving(loopback, SERVER_ID, "--watch", str(WATCH))


class Frames:
    """Episode frames of the server by step counter, decoded in the test thread."""

    def __init__(self, session):
        self._lock = threading.Lock()
        self._raw: list[bytes] = []
        self.sub = session.declare_subscriber(keys.episodes(SERVER_ID), self._on)

    def _on(self, sample) -> None:
        with self._lock:
            self._raw.append(sample.payload.to_bytes())

    def take(self) -> list[EpisodeFrame]:
        with self._lock:
            raw, self._raw = self._raw, []
        return [EpisodeFrame.from_wire(unpack(r)) for r in raw]


@pytest.fixture(scope="module")
def stream(loopback, server):
    frames = Frames(loopback.session)
    client = SimClient(loopback.session, SERVER_ID)
    client.reset()
    yield client, frames
    frames.sub.undeclare()


def step_until(client: SimClient, frames: Frames, predicate, timeout_s: float = 20.0):
    """Step the server until a streamed frame satisfies `predicate`; returns (that frame, the step
    reply whose observations it shows)."""
    replies = {}
    found = []

    def poll() -> bool:
        reply = client.step()
        replies[reply.step + 1] = reply  # a frame's `step` is the counter after the step it shows
        found.extend(f for f in frames.take() if predicate(f))
        return bool(found)

    assert wait_until(poll, timeout_s=timeout_s, poll_s=0.0), "no such frame streamed"
    frame = found[-1]
    return frame, replies.get(frame.step)


def select(session, payload: bytes) -> None:
    session.put(keys.sim_select(SERVER_ID), payload)


def assert_streams_env(client: SimClient, frame: EpisodeFrame, reply, env: int, env_ids: list[int]) -> None:
    assert frame.selected == env and frame.env_ids.tolist() == env_ids
    assert frame.qpos.shape[0] == len(env_ids)
    if reply is not None:  # the images are that env's observations of the same step
        np.testing.assert_array_equal(frame.height_scan, reply.obs["height_scan"][env].reshape(17, 11))
        np.testing.assert_array_equal(frame.base_lin_vel[env_ids.index(env)], reply.obs["base_lin_vel"][env])
        depth = client.info_reply.depth  # both carry the same uint16 mm image
        np.testing.assert_array_equal(mm_to_normalized_depth(frame.depth, depth.near_m, depth.far_m),
                                      reply.obs["depth"][env])


def test_select_changes_the_streamed_env(loopback, stream):
    client, frames = stream
    frame, _ = step_until(client, frames, lambda f: True)
    assert frame.selected == 0 and frame.env_ids.tolist() == [0, 1]

    select(loopback.session, pack(SelectRequest(1).to_wire()))
    frame, reply = step_until(client, frames, lambda f: f.selected == 1)
    assert_streams_env(client, frame, reply, 1, [0, 1])

    # an env beyond the watched ones: it joins the frame after them
    select(loopback.session, pack(SelectRequest(3).to_wire()))
    frame, reply = step_until(client, frames, lambda f: f.selected == 3)
    assert_streams_env(client, frame, reply, 3, [0, 1, 3])
    # the height scans of envs 1 and 3 are different images (different tiles or poses)
    assert reply is None or not np.array_equal(reply.obs["height_scan"][1], reply.obs["height_scan"][3])


BAD_SELECTS = {
    "env out of range": pack({"type": "select", "selected": 4}),
    "negative env": pack({"type": "select", "selected": -1}),
    "env not an int": pack({"type": "select", "selected": "two"}),
    "bool env": pack({"type": "select", "selected": True}),
    "missing env": pack({"type": "select"}),
    "wrong type": pack({"type": "step", "selected": 2}),
    "no version": msgpack.packb({"type": "select", "selected": 2}),
    "not msgpack": b"\xc1 not msgpack",
    "a pickle": pickle.dumps({"v": 1, "type": "select", "selected": 2}),
    "empty": b"",
}


def test_bad_selects_are_ignored_and_the_stream_goes_on(loopback, server, stream):
    client, frames = stream
    select(loopback.session, pack(SelectRequest(3).to_wire()))
    step_until(client, frames, lambda f: f.selected == 3)
    for payload in BAD_SELECTS.values():
        select(loopback.session, payload)
    # the server logged why it ignored the first (later ones within 5 s are counted, not logged)
    assert wait_until(lambda: (client.step(), any("ignored select" in line for line in server.output))[1],
                      timeout_s=10, poll_s=0.0), "".join(server.output[-20:])
    line = next(line for line in server.output if "ignored select" in line)
    assert "env 4 does not exist" in line and "4 envs" in line and "still streaming env 3" in line, line
    # it keeps stepping and streaming env 3: frames after all the bad selects still show it
    frames.take()
    for _ in range(5):
        client.step()
    frame, reply = step_until(client, frames, lambda f: True)
    assert_streams_env(client, frame, reply, 3, [0, 1, 3])
    assert server.proc.poll() is None
    # and a good select after the bad ones still works
    select(loopback.session, pack(SelectRequest(0).to_wire()))
    frame, reply = step_until(client, frames, lambda f: f.selected == 0)
    assert_streams_env(client, frame, reply, 0, [0, 1])
