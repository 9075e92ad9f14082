"""A real `prior policy-server` process SIGKILLed and started again under a PolicyClient: the client's next
call (made while the server is still down) waits for it, gets `state_expired` (the new server does not know
this client), and the call after it, with every robot reset, goes on with the same actions a fresh episode
gets. Both ways the server can sit on the network: as its own router (the client's session breaks with
it, so the client opens a new one) and as a client of a standalone `prior router` (the session stays)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from prior_common.client import PolicyClient, StateExpired
from tests.sim_server.processes import free_endpoint

ROBOTS = 2


def frames(steps: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [{"proprio": (0.1 * rng.standard_normal((ROBOTS, 45))).astype(np.float32),
             "phase": np.full((ROBOTS, 1), (t * 0.02) % 1.0, np.float32)} for t in range(steps)]


@pytest.mark.parametrize("topology", ["server-is-router", "standalone-router"])
def test_policy_server_restarted_under_a_client(launcher, tmp_path, topology):
    endpoint = free_endpoint()
    router = None
    if topology == "server-is-router":
        server_args = ["policy-server", "--checkpoint", "flat-blind", "--mode", "router", "--listen", endpoint]
    else:
        router = launcher.start(["router", "--listen", endpoint], tmp_path / "router.log")
        router.wait_for("READY", 60)
        server_args = ["policy-server", "--checkpoint", "flat-blind", "--connect", endpoint]
    server = launcher.start(server_args, tmp_path / "policy-0.log")
    restarted = None
    client = None
    seq = frames(4)
    reset = np.ones(ROBOTS, bool)
    try:
        server.wait_for("READY", 120)
        client = PolicyClient(connect=endpoint, reconnect_s=60, timeout_s=5)
        first = client.act_reply(seq[0], reset)
        client.act(seq[1])

        server.kill()
        restarted = launcher.start(server_args, tmp_path / "policy-1.log")  # not waited for: the call waits
        t0 = time.monotonic()
        with pytest.raises(StateExpired, match="restarted"):
            client.act(seq[2])
        waited = time.monotonic() - t0
        assert restarted.alive() and "READY" in restarted.output()

        again = client.act_reply(seq[0], reset)  # a new episode from the same frame: the same actions
        np.testing.assert_allclose(again.actions, first.actions, atol=1e-5)
        assert again.server != first.server
        client.act(seq[1])  # and on
        if topology == "server-is-router":
            assert client.reconnects >= 1  # its own session went with the router; it opened a new one
        else:
            assert client.reconnects == 0 and router.alive()
    finally:
        if client is not None:
            client.close()
        for p in (server, restarted, router):
            if p is not None:
                p.kill()
    print(f"\n{topology}: the first call after the kill waited {waited:.1f} s for the restarted server")
