"""LiveServers on real Zenoh over loopback: tokens declared before and after it appear, an undeclared
one disappears and is reported as left once, and a token that comes back is no longer left."""

import threading

from prior_common.protocol import keys
from prior_common.protocol.membership import LiveServers
from prior_common.protocol.session import open_session
from tests.sim_server.processes import LoopbackRouter, live_ids, wait_until


def test_tokens_appear_and_leave():
    router = LoopbackRouter()
    servers = open_session("client", connect=router.endpoint)  # where the sim servers' tokens live
    watcher = open_session("client", connect=router.endpoint)
    changes: list[tuple[str, bool]] = []
    lock = threading.Lock()

    def on_change(server_id: str, alive: bool) -> None:
        with lock:
            changes.append((server_id, alive))

    early = servers.liveliness().declare_token(keys.sim_liveliness("early"))
    assert wait_until(lambda: "early" in live_ids(router.session))  # the router knows it
    live = LiveServers(watcher, on_change=on_change)
    try:
        assert wait_until(lambda: live.ids() == {"early"})  # history: declared before the subscriber
        late = servers.liveliness().declare_token(keys.sim_liveliness("late"))
        assert wait_until(lambda: live.ids() == {"early", "late"})
        # the liveliness query can come back empty under load (why LiveServers also trusts its subscriber)
        assert wait_until(lambda: live.query() == {"early", "late"}) and live.take_left() == set()
        assert live.gone_since("late") is None

        late.undeclare()
        assert wait_until(lambda: live.ids() == {"early"})
        assert wait_until(lambda: live.query() == {"early"})
        assert live.take_left() == {"late"} and live.take_left() == set()  # reported once
        assert live.gone_since("late") >= 0.0 and live.gone_since("early") is None

        early.undeclare()  # gone and back before the next look: not left
        assert wait_until(lambda: live.ids() == set())
        early = servers.liveliness().declare_token(keys.sim_liveliness("early"))
        assert wait_until(lambda: live.ids() == {"early"})
        assert live.take_left() == set() and live.gone_since("early") is None
        with lock:
            assert changes == [("early", True), ("late", True), ("late", False), ("early", False),
                               ("early", True)]
        early.undeclare()
    finally:
        live.close()
        watcher.close()
        servers.close()
        router.close()
