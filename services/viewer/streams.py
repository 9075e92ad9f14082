"""What the viewer hears over Zenoh, kept as "latest value per key" and never decoded in a callback.

Zenoh callbacks only store the payload bytes (and a counter) under a short lock, so they never
block the Zenoh threads, however slow the viewer's renderer or its browsers are: a frame that
was not rendered before the next one arrived is simply replaced (dropped). Decoding happens on
the viewer thread. Info queries (`prior/sim/<id>/info`) run on a worker thread.

Membership: liveliness tokens `prior/sim/<id>` (prior_common/protocol/membership.py), plus any
server that streams episodes. A liveliness DELETE followed by a PUT (a restart), a step counter
that goes back, or frames from a server whose info is missing schedule a fresh info query.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import ProtocolError, decode_arrays, pack, unpack
from prior_common.protocol.membership import LiveServers
from prior_common.protocol.messages import DepthRange, InfoReply, InfoRequest

INFO_TIMEOUT_S = 5.0
INFO_RETRY_S = 2.0
FORGET_AFTER_S = 120.0  # a gone server without frames for this long leaves the server list


MAX_ESTIMATE_STREAMS = 64  # m_hat streams kept (one per sim server): a bound against a flood of ids
MAX_ESTIMATES_BYTES = 256 * 1024  # a larger estimates message is dropped unread


@dataclass
class Latest:
    """The newest payload of one key: bytes, how many arrived so far, when the last did."""

    payload: bytes
    seq: int
    received: float


@dataclass
class ServerInfo:
    server_id: str
    generation: int  # bumps on every successful info fetch of this server
    num_envs: int = 0
    depth: DepthRange | None = None
    control_dt: float = 0.02
    episode_rate_hz: float = 30.0
    preset: str = ""
    config: dict = field(default_factory=dict)
    terrain: dict = field(default_factory=dict)
    fetched: float = 0.0


def _bytes(sample: zenoh.Sample) -> bytes:
    return sample.payload.to_bytes()


def parse_info(server_id: str, message: dict, generation: int) -> ServerInfo:
    """An info reply map → ServerInfo (strictly via InfoReply when it validates, else leniently)."""
    try:
        r = InfoReply.from_wire(message)
        terrain, config = r.terrain, r.config
        info = ServerInfo(server_id, generation, r.num_envs, r.depth, r.control_dt, r.episode_rate_hz, r.preset)
    except ProtocolError:
        terrain, config = message.get("terrain") or {}, message.get("config") or {}
        depth = None
        if isinstance(message.get("depth"), dict):
            try:
                depth = DepthRange.from_wire(message["depth"])
            except ProtocolError:
                depth = None
        info = ServerInfo(server_id, generation, int(message.get("num_envs") or 0), depth)
    info.terrain = decode_arrays(terrain) if terrain else {}
    info.config = decode_arrays(config) if isinstance(config, dict) else {}
    info.fetched = time.monotonic()
    return info


class StreamHub:
    """Subscriptions of one viewer. All public methods are thread safe and never block on Zenoh."""

    def __init__(self, session: zenoh.Session, *, info_timeout_s: float = INFO_TIMEOUT_S):
        self.session = session
        self.info_timeout_s = info_timeout_s
        self._lock = threading.Lock()
        self._membership_seq = 0
        self._frames: dict[str, Latest] = {}
        self._estimates: dict[str, Latest] = {}
        self._status: Latest | None = None
        self._infos: dict[str, ServerInfo] = {}
        self._info_generation = 0
        self._info_wanted: set[str] = set()
        self._info_pending: set[str] = set()
        self._info_last_try: dict[str, float] = {}
        self._last_step: dict[str, int] = {}
        self.errors: dict[str, str] = {}  # last error per topic, for the status line
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._closed = threading.Event()
        self._episodes_sub: Any = None
        self._subs: list[Any] = []
        self._worker = threading.Thread(target=self._info_worker, name="viewer-info", daemon=True)
        self._worker.start()
        self.live = LiveServers(session, on_change=self._on_liveliness)
        self._subs.append(session.declare_subscriber(keys.LEARNER_STATUS, self._on_status))
        self._subs.append(session.declare_subscriber(keys.LEARNER_ESTIMATES_ALL, self._on_estimates))

    # ---- zenoh callbacks (store and return) -------------------------------------------------

    def _on_liveliness(self, server_id: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self._info_wanted.add(server_id)
                self._info_last_try.pop(server_id, None)
            else:
                self._last_step.pop(server_id, None)
            self._membership_seq += 1
        if alive:
            self._queue.put(server_id)

    def _on_episode(self, sample: zenoh.Sample) -> None:
        server_id = str(sample.key_expr).rsplit("/", 1)[-1]
        data = _bytes(sample)
        now = time.monotonic()
        with self._lock:
            old = self._frames.get(server_id)
            self._frames[server_id] = Latest(data, old.seq + 1 if old else 1, now)
            if old is None:
                self._membership_seq += 1

    def _on_status(self, sample: zenoh.Sample) -> None:
        data = _bytes(sample)
        with self._lock:
            seq = self._status.seq + 1 if self._status else 1
            self._status = Latest(data, seq, time.monotonic())

    def _on_estimates(self, sample: zenoh.Sample) -> None:
        server_id = str(sample.key_expr).rsplit("/", 1)[-1]
        data = _bytes(sample)
        if len(data) > MAX_ESTIMATES_BYTES:  # the learner sends m_hat of a few envs: kilobytes
            return
        with self._lock:
            old = self._estimates.get(server_id)
            self._estimates[server_id] = Latest(data, old.seq + 1 if old else 1, time.monotonic())
            if len(self._estimates) > MAX_ESTIMATE_STREAMS:  # ids nobody sends frames for go first, oldest first
                alive = self.live.ids()
                stale = sorted(self._estimates, key=lambda s: (s in self._frames or s in alive,
                                                               self._estimates[s].received))
                for sid in stale[: len(self._estimates) - MAX_ESTIMATE_STREAMS]:
                    self._estimates.pop(sid, None)

    # ---- episode subscription (declared only while someone watches) ----------------------------

    def set_watching(self, watching: bool) -> None:
        """Subscribe to prior/episodes/* while True; undeclare while no browser is connected, so sim
        servers (whose publishers see no match) can skip the stream entirely."""
        if watching and self._episodes_sub is None and not self._closed.is_set():
            self._episodes_sub = self.session.declare_subscriber(keys.EPISODES_ALL, self._on_episode)
        elif not watching and self._episodes_sub is not None:
            sub, self._episodes_sub = self._episodes_sub, None
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass

    @property
    def watching(self) -> bool:
        return self._episodes_sub is not None

    # ---- reads for the viewer thread ---------------------------------------------------------

    def servers(self, forget_after_s: float = FORGET_AFTER_S) -> tuple[int, list[str], set[str]]:
        """(membership counter, known server ids sorted, the alive ones). A server whose token is
        gone and that sent no frame for `forget_after_s` is forgotten."""
        now = time.monotonic()
        alive = self.live.ids()
        with self._lock:
            stale = [s for s, f in self._frames.items() if s not in alive and now - f.received > forget_after_s]
            for sid in stale:
                self._frames.pop(sid, None)
                self._estimates.pop(sid, None)
                self._infos.pop(sid, None)
                self._membership_seq += 1
            for sid in [s for s, e in self._estimates.items() if s not in alive and s not in self._frames
                        and now - e.received > forget_after_s]:
                self._estimates.pop(sid, None)
            for sid in [s for s, i in self._infos.items() if s not in alive and s not in self._frames
                        and now - i.fetched > forget_after_s]:
                self._infos.pop(sid, None)
                self._membership_seq += 1
            known = alive | set(self._frames) | set(self._infos)
            return self._membership_seq, sorted(known), alive

    def gone_since(self, server_id: str) -> float | None:
        """Seconds since the server's token went (None while alive or never seen)."""
        return self.live.gone_since(server_id)

    def frame(self, server_id: str) -> Latest | None:
        with self._lock:
            return self._frames.get(server_id)

    def estimates(self, server_id: str) -> Latest | None:
        with self._lock:
            return self._estimates.get(server_id)

    def status(self) -> Latest | None:
        with self._lock:
            return self._status

    def info(self, server_id: str) -> ServerInfo | None:
        with self._lock:
            return self._infos.get(server_id)

    def info_fetches(self) -> int:
        with self._lock:
            return self._info_generation

    def note_step(self, server_id: str, step: int) -> None:
        """Called by the viewer with each decoded frame's step: a counter that goes back means the
        server restarted (possibly faster than its liveliness token was seen to go), so refetch."""
        refetch = False
        with self._lock:
            last = self._last_step.get(server_id)
            self._last_step[server_id] = step
            if last is not None and step + 1 < last:
                refetch = True
            if server_id not in self._infos and server_id not in self._info_pending:
                t = self._info_last_try.get(server_id, 0.0)
                refetch = refetch or time.monotonic() - t > INFO_RETRY_S
        if refetch:
            self.request_info(server_id)

    def request_info(self, server_id: str) -> None:
        with self._lock:
            self._info_wanted.add(server_id)
            self._info_last_try.pop(server_id, None)
        self._queue.put(server_id)

    def forget(self, server_id: str) -> None:
        with self._lock:
            self._frames.pop(server_id, None)
            self._estimates.pop(server_id, None)
            self._membership_seq += 1

    # ---- info worker ------------------------------------------------------------------------

    def _info_worker(self) -> None:
        while not self._closed.is_set():
            try:
                server_id = self._queue.get(timeout=0.5)
            except queue.Empty:
                self._retry_missing()
                continue
            if server_id is None:
                return
            with self._lock:
                if server_id not in self._info_wanted or server_id in self._info_pending:
                    continue
                self._info_pending.add(server_id)
                self._info_last_try[server_id] = time.monotonic()
            try:
                info = self._fetch_info(server_id)
            except Exception as err:  # noqa: BLE001 - keep the worker alive, retry later
                info = None
                self.errors[f"info/{server_id}"] = f"{type(err).__name__}: {err}"
            with self._lock:
                self._info_pending.discard(server_id)
                if info is not None:
                    self._info_wanted.discard(server_id)
                    self._infos[server_id] = info
                    self._membership_seq += 1

    def _retry_missing(self) -> None:
        now = time.monotonic()
        with self._lock:
            due = [s for s in self._info_wanted
                   if s not in self._info_pending and now - self._info_last_try.get(s, 0.0) > INFO_RETRY_S]
        for s in due:
            self._queue.put(s)

    def _fetch_info(self, server_id: str) -> ServerInfo | None:
        replies = self.session.get(keys.sim_info(server_id), payload=pack(InfoRequest().to_wire()),
                                   timeout=self.info_timeout_s)
        for reply in replies:
            if reply.ok is None:
                self.errors[f"info/{server_id}"] = "error reply"
                continue
            message = unpack(reply.ok.payload.to_bytes())
            with self._lock:
                self._info_generation += 1
                generation = self._info_generation
            self.errors.pop(f"info/{server_id}", None)
            return parse_info(server_id, message, generation)
        self.errors.setdefault(f"info/{server_id}", "no reply")
        return None

    # ---- lifetime ---------------------------------------------------------------------------

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._queue.put(None)
        self.set_watching(False)
        self.live.close()
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001
                pass
        self._subs.clear()
        self._worker.join(timeout=self.info_timeout_s + 1)
