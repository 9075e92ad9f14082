"""The remote policy API on real Zenoh: a trained checkpoint answers prior/policy/act with the
same actions as the in-process InferencePolicy, keeps per-client estimator state, and refuses bad
requests with a clear error while it goes on serving."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from prior_common.client import PolicyClient
from prior_common.protocol.codec import ProtocolError
from prior_common.protocol.session import open_session
from services.learner.serving.policy import InferencePolicy
from services.learner.serving.policy_server import PolicyService, serve
from services.learner.serving.shipped import load_policy
from tests.learner.helpers import small_runner
from tests.sim_server.processes import free_endpoint


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    runner = small_runner(num_envs=4, depth=False)
    path = runner.save(tmp_path_factory.mktemp("ckpt") / "policy.pt")
    endpoint = free_endpoint()
    router = open_session("router", listen=endpoint)
    service = PolicyService(str(path))
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(router, service, stop), daemon=True)
    thread.start()
    client = PolicyClient(connect=endpoint)
    yield path, client
    client.close()
    stop.set()
    thread.join(5)
    router.close()


def _obs(rng, n):
    return {"proprio": rng.standard_normal((n, 45)).astype(np.float32),
            "phase": rng.random((n, 1)).astype(np.float32)}


def test_remote_actions_equal_local_inference_over_a_sequence(served):
    path, client = served
    info = client.info()
    assert info["num_actions"] == 12 and info["observations"]["proprio"] == [45]
    local = InferencePolicy(load_policy(str(path)).actor, 3)
    rng = np.random.default_rng(0)
    for step in range(5):  # the GRU state and histories carry over between calls
        obs = _obs(rng, 3)
        remote = client.act(obs, reset=np.full(3, step == 0))
        np.testing.assert_allclose(remote, local(obs), atol=1e-5)


def test_bad_requests_get_errors_and_the_server_keeps_serving(served):
    _, client = served
    rng = np.random.default_rng(1)
    bad = _obs(rng, 2)
    bad["proprio"] = bad["proprio"][:, :40]
    with pytest.raises(ProtocolError, match="obs.proprio"):
        client.act(bad)
    nan = _obs(rng, 2)
    nan["proprio"][0, 0] = np.nan
    with pytest.raises(ProtocolError, match="NaN"):
        client.act(nan)
    assert client.act(_obs(rng, 2)).shape == (2, 12)
