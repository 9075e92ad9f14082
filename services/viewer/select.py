"""Which env the viewer shows, and the handshake that makes its sim server stream it: the depth
image and height scan come for one env per server, the one a `prior/sim/<id>/select` put names."""

from __future__ import annotations

import time
from typing import Any

import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import pack
from prior_common.protocol.messages import EpisodeFrame, SelectRequest

from .streams import StreamHub

SELECT_RETRY_S = 2.0  # a select the stream does not show after this long is sent again ...
SELECT_TRIES = 3  # ... this many times at most (two viewers that want different envs do not fight forever)


class EnvSelection:
    """The env the user picked in the Env list (None: the server's choice) and the select sent for it."""

    def __init__(self, session: zenoh.Session, hub: StreamHub):
        self.session, self.hub = session, hub
        self.picked: int | None = None
        self.env_ids: list[int] = []  # the Env list's options
        self._requested: tuple[str, int, int] | None = None  # (server, env, info generation) asked for
        self._sent_at = 0.0
        self._tries = 0

    def pick(self, value: str) -> None:
        self.picked = int(value) if value.lstrip("-").isdigit() else None

    def current(self, frame: EpisodeFrame | None) -> int | None:
        """The env shown: the picked one when the frame has it, else the one the server streams."""
        if frame is None or frame.env_ids.size == 0:
            return None
        ids = [int(i) for i in frame.env_ids]
        if self.picked is not None and self.picked in ids:
            return self.picked
        return int(frame.selected) if int(frame.selected) in ids else ids[0]

    def sync(self, frame: EpisodeFrame, dropdown: Any, server_id: str | None) -> None:
        """The Env list follows the frame's envs; a picked env the server does not stream is asked for."""
        ids = [int(i) for i in frame.env_ids]
        if ids != self.env_ids:
            self.env_ids = ids
            options = tuple(str(i) for i in ids) or ("–",)
            dropdown.options = options
            env = self.current(frame)
            dropdown.value = str(env) if env is not None else options[0]
        env = self.current(frame)
        if env is not None and dropdown.value != str(env) and self.picked is None:
            dropdown.value = str(env)
        self._request(frame, server_id)

    def _request(self, frame: EpisodeFrame, server_id: str | None) -> None:
        """Ask the server to stream depth / height scan of the env the user picked: once per (server, env,
        server incarnation: a restarted server streams env 0 again), and again while the stream does not
        show it after SELECT_RETRY_S (a dropped put), SELECT_TRIES times at most."""
        want = self.picked
        if want is None or want == int(frame.selected) or server_id is None:
            return
        info = self.hub.info(server_id)
        key = (server_id, want, info.generation if info is not None else 0)
        now = time.monotonic()
        if key != self._requested:
            self._requested, self._tries = key, 0
        elif self._tries >= SELECT_TRIES or now - self._sent_at < SELECT_RETRY_S:
            return
        self._sent_at = now
        self._tries += 1
        try:
            self.session.put(keys.sim_select(server_id), pack(SelectRequest(want).to_wire()),
                             congestion_control=zenoh.CongestionControl.DROP)
        except Exception as err:  # noqa: BLE001
            self.hub.errors["select"] = str(err)
