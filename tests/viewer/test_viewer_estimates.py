"""The learner's estimates follow the env a sim server streams: a real sim server subprocess, the
learner (RemoteVecEnv + LearnerRunner + the status publisher) in this process, real Zenoh on
loopback. A viewer's select moves both the episode stream and `prior/learner/estimates/<id>` to
that env; a bad select moves neither."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from prior_common.config import load_preset
from prior_common.protocol import EpisodeFrame, SelectRequest, decode_arrays, pack, unpack
from prior_common.protocol import keys
from services.learner.envs.remote_env import RemoteVecEnv
from services.learner.runner import LearnerRunner
from services.learner.serving.status_publisher import make_publishers
from tests.sim_server.processes import LoopbackRouter, ServerProcess, live_ids, wait_until

pytestmark = pytest.mark.slow  # real processes (and a browser): `-m "not slow"` skips them

pytestmark = pytest.mark.timeout(120)

SERVER_ID = "est-sim"


class Received:
    """Every message of one key, decoded, in arrival order."""

    def __init__(self, session, key: str, decode):
        self.lock = threading.Lock()
        self.messages: list = []
        self.decode = decode
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        m = self.decode(unpack(sample.payload.to_bytes()))
        with self.lock:
            self.messages.append(m)

    def clear(self) -> None:
        with self.lock:
            self.messages.clear()

    def all(self) -> list:
        with self.lock:
            return list(self.messages)


@pytest.fixture(scope="module")
def system():
    router = LoopbackRouter()
    server = ServerProcess(router.endpoint, SERVER_ID, "--envs", "4", "--watch", "2",
                           "--set", "sensors.depth.enabled=false")
    try:
        assert wait_until(lambda: SERVER_ID in live_ids(router.session))
        env = RemoteVecEnv(router.session, min_servers=1, wait_for_servers_s=20)
        cfg = load_preset("cpu-small", {"sensors": {"depth": {"enabled": False}}, "learner": {
            "num_steps_per_env": 8, "num_learning_epochs": 1, "num_mini_batches": 1, "device": "cpu",
            "use_depth": False, "num_threads": 1, "actor_hidden_dims": [32], "critic_hidden_dims": [32]}}).learner
        on_iteration, on_estimates = make_publishers(router.session, env)
        runner = LearnerRunner(env, cfg, on_iteration=on_iteration, on_estimates=on_estimates,
                               estimate_env_ids=[0], estimates_interval_s=0.0, print_progress=False)
        estimates = Received(router.session, keys.learner_estimates(SERVER_ID), decode_arrays)
        frames = Received(router.session, keys.episodes(SERVER_ID), EpisodeFrame.from_wire)
        yield router, runner, estimates, frames
        estimates.sub.undeclare()
        frames.sub.undeclare()
        on_estimates.close()
        runner.close()
        env.close()
    finally:
        server.kill()
        router.close()


def run_until_streamed(runner, estimates, frames, env: int) -> tuple[dict, EpisodeFrame]:
    """Train iterations until the stream shows `env` and the estimates that follow name it; returns the
    last estimate and frame."""
    def shown() -> bool:
        estimates.clear()
        frames.clear()
        runner.learn(1)
        fs, es = frames.all(), estimates.all()
        return bool(fs and es and fs[-1].selected == env and es[-1]["env_ids"].tolist() == [env])

    assert wait_until(shown, timeout_s=60, poll_s=0.0), (estimates.all()[-1:], frames.all()[-1:])
    return estimates.all()[-1], frames.all()[-1]


def test_estimates_follow_the_streamed_env(system):
    router, runner, estimates, frames = system
    est, frame = run_until_streamed(runner, estimates, frames, 0)
    assert est["type"] == "learner_estimates" and est["server_id"] == SERVER_ID
    # the reconstruction m̂ and the velocity estimate v̂ of the streamed env
    assert est["height_scan_hat"].shape == (1, 17, 11) and est["height_scan_hat"].dtype == np.float32
    assert est["base_lin_vel_hat"].shape == (1, 3) and np.isfinite(est["base_lin_vel_hat"]).all()

    router.session.put(keys.sim_select(SERVER_ID), pack(SelectRequest(3).to_wire()))
    est, frame = run_until_streamed(runner, estimates, frames, 3)
    assert frame.env_ids.tolist() == [0, 1, 3]  # beyond the watched envs: it joins the frame
    assert est["height_scan_hat"].shape == (1, 17, 11) and est["base_lin_vel_hat"].shape == (1, 3)

    # an env the server does not have: the server and the learner both keep env 3
    router.session.put(keys.sim_select(SERVER_ID), pack({"type": "select", "selected": 4}))
    router.session.put(keys.sim_select(SERVER_ID), b"\x00 not msgpack")
    for _ in range(2):  # both have heard them by the second iteration: nothing moved
        est, frame = run_until_streamed(runner, estimates, frames, 3)
    assert all(f.selected == 3 for f in frames.all()) and all(e["env_ids"].tolist() == [3] for e in estimates.all())
    assert runner.on_estimates.env_ids() == [3]

    # a learner that joins now (a restart with --resume while the servers and viewer run on) starts its
    # estimates at the env the server streams, which the server's info reply carries
    late_env = RemoteVecEnv(router.session, min_servers=1, wait_for_servers_s=20)
    try:
        late_env.sync_membership()
        _, late_estimates = make_publishers(router.session, late_env)
        assert late_env.members[0].info.selected == 3 and late_estimates.env_ids() == [3]
        late_estimates.close()
    finally:
        late_env.close()
