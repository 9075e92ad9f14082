"""Which sim servers are alive: their liveliness tokens `prior/sim/<id>`, followed by one subscriber.

    live = LiveServers(session, on_change=lambda server_id, alive: ...)
    live.ids()          # heard alive so far (the subscriber has history: tokens declared before it too)
    live.query()        # asks the network now (waits for the replies)
    live.take_left()    # gone since the last call, and not back
    live.departures(id) # how often its token went so far: a change means the server left (and maybe came back)
    live.close()

Shared by the learner's RemoteVecEnv and the viewer's StreamHub.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import zenoh

from prior_common.protocol import keys


class LiveServers:
    """The ids of the live sim servers, kept from liveliness samples; thread safe. `on_change(id, alive)`
    runs in the Zenoh callback after each change (outside this object's lock), once per change."""

    def __init__(self, session: zenoh.Session, on_change: Callable[[str, bool], None] | None = None):
        self.session = session
        self._on_change = on_change
        self._lock = threading.Lock()
        self._live: set[str] = set()
        self._gone: dict[str, float] = {}  # id -> when its token went
        self._left: set[str] = set()  # gone since the last take_left()
        self._departures: dict[str, int] = {}  # id -> DELETE samples seen (a token that went, even if back since)
        self._subscriber = session.liveliness().declare_subscriber(keys.SIM_LIVELINESS_ALL, self._on_sample,
                                                                   history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        server_id = keys.server_id_from_key(str(sample.key_expr))
        if server_id is None:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            # a token declared while the subscriber starts can arrive twice (its history reply and its
            # declaration): a sample that changes nothing is not reported
            changed = alive != (server_id in self._live)
            if alive:
                self._live.add(server_id)
                self._gone.pop(server_id, None)
                self._left.discard(server_id)
            else:
                self._live.discard(server_id)
                self._gone[server_id] = time.monotonic()
                self._left.add(server_id)
                self._departures[server_id] = self._departures.get(server_id, 0) + 1
        if self._on_change is not None and changed:
            self._on_change(server_id, alive)

    def ids(self) -> set[str]:
        """The servers whose token this subscriber has seen appear and not go."""
        with self._lock:
            return set(self._live)

    def query(self, timeout_s: float = 2.0) -> set[str]:
        """The servers whose token is alive now, asked of the network (not only what was heard so far)."""
        live = set()
        for reply in self.session.liveliness().get(keys.SIM_LIVELINESS_ALL, timeout=timeout_s):
            if reply.ok is not None:
                server_id = keys.server_id_from_key(str(reply.ok.key_expr))
                if server_id is not None:
                    live.add(server_id)
        return live

    def take_left(self) -> set[str]:
        """The servers whose token went since the last call (and did not come back), once."""
        with self._lock:
            left, self._left = self._left, set()
        return left

    def departures(self, server_id: str) -> int:
        """How many times the server's token went so far. A member whose count grew since it joined left at least
        once: a restart with the same id (a new process, fresh envs), or a link that broke (a router restart),
        even when its token is back by now."""
        with self._lock:
            return self._departures.get(server_id, 0)

    def gone_since(self, server_id: str) -> float | None:
        """Seconds since the server's token went (None while alive or never seen)."""
        with self._lock:
            t = self._gone.get(server_id)
        return None if t is None else time.monotonic() - t

    def close(self) -> None:
        try:
            self._subscriber.undeclare()
        except Exception:  # noqa: BLE001 - the session may be closing
            pass
