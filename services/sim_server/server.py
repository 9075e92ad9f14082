"""SimServer: one LocomotionEnv answering the PRIOR protocol over a Zenoh session.

Zenoh delivers queries on its own threads; the callbacks only put them on a queue. All env
work (reset, step, episode frames) runs on the thread that calls `serve()`, because the
mujoco Batch is not thread-safe. Every request is validated; a bad one gets an error reply
(Query.reply_err with an ErrorReply map) and the server goes on serving.

Viewers pick the env whose depth and height scan the episode stream carries with a put on
`prior/sim/<id>/select` (SelectRequest). The subscriber callback validates it and sets one int that
the serve thread reads; a bad one is logged (rate-limited) and ignored.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from typing import Any

import numpy as np
import zenoh

from prior_common.protocol import keys
from prior_common.protocol.codec import Limits, ProtocolError, normalized_depth_to_mm, pack, unpack
from prior_common.protocol.messages import (
    DEPTH_KEY,
    NUM_ACTIONS,
    DepthRange,
    ErrorReply,
    InfoReply,
    InfoRequest,
    ResetReply,
    ResetRequest,
    SelectRequest,
    StepReply,
    StepRequest,
    wire_observation_spec,
)

log = logging.getLogger("prior.sim_server")

DEFAULT_MAX_REQUEST_BYTES = 4 * 1024 * 1024  # step requests carry N × 48 bytes of actions
MAX_QUEUED_REQUESTS = 64  # more waiting requests than this are refused with "busy"
SELECT_WARN_PERIOD_S = 5.0  # ignored selects: one log line per this period at most (a flood stays quiet)
REPLY_LIMITS = Limits(max_message_bytes=512 * 1024 * 1024, max_array_bytes=512 * 1024 * 1024)


class SimServer:
    """Serves `env` (a LocomotionEnv) as ``prior/sim/<server_id>``."""

    def __init__(self, env: Any, session: zenoh.Session, server_id: str, *, preset: str = "",
                 max_request_bytes: int = DEFAULT_MAX_REQUEST_BYTES, episode_rate_hz: float = 30.0,
                 watched_envs: int = 16):
        self.env = env
        self.session = session
        self.server_id = keys.check_server_id(server_id)
        # This process's instance: new at every start, in every info/reset/step reply, so a learner never takes
        # a restarted server (same id, fresh envs, step counter unset) for the one it joined.
        self.instance = uuid.uuid4().hex[:16]
        self.preset = preset
        self.request_limits = Limits(max_message_bytes=max_request_bytes, max_array_bytes=max_request_bytes)
        self.episode_period = 1.0 / episode_rate_hz if episode_rate_hz > 0 else float("inf")
        self.episode_rate_hz = episode_rate_hz
        self.watched = np.arange(min(int(watched_envs), env.num_envs))
        self.selected = 0  # the env whose depth and height scan the episode stream carries

        cfg = env.cfg
        spec = env.observation_spec
        self.depth = DepthRange(cfg.sensors.depth.near, cfg.sensors.depth.far) if DEPTH_KEY in spec else None
        self.spec = wire_observation_spec(spec, self.depth)
        self.next_step: int | None = None  # None until the first reset
        self.last_log: dict[str, float] = {}
        self.requests = 0
        self.errors = 0
        self.selects = 0  # accepted select messages
        self.selects_ignored = 0
        self._select_warned_at = -float("inf")
        self._select_unlogged = 0

        self._queue: queue.Queue = queue.Queue(maxsize=MAX_QUEUED_REQUESTS)
        self._last_frame_t = 0.0
        self._entities: list = []
        self._token = None
        self._publisher = None

    # ---- lifecycle -------------------------------------------------------------------------

    def declare(self) -> None:
        """Declare the queryables and the episode publisher, then the liveliness token (last, so
        whoever sees the token can already query)."""
        s = self.session
        for kind, key in (("info", keys.sim_info(self.server_id)), ("reset", keys.sim_reset(self.server_id)),
                          ("step", keys.sim_step(self.server_id))):
            self._entities.append(s.declare_queryable(key, self._enqueue(kind, key)))
        self._entities.append(s.declare_subscriber(keys.sim_select(self.server_id), self._on_select))
        self._publisher = s.declare_publisher(keys.episodes(self.server_id),
                                              congestion_control=zenoh.CongestionControl.DROP,
                                              priority=zenoh.Priority.BACKGROUND)
        self._token = s.liveliness().declare_token(keys.sim_liveliness(self.server_id))

    def undeclare(self) -> None:
        """Withdraw the liveliness token first, so the learner drops this server cleanly."""
        for entity in [self._token, self._publisher, *self._entities]:
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:  # the session may already be closed
                    pass
        self._token, self._publisher, self._entities = None, None, []

    def _enqueue(self, kind: str, key: str):
        def callback(query: zenoh.Query) -> None:
            try:
                self._queue.put_nowait((kind, key, query))
            except queue.Full:  # a flood: refuse here rather than queue without bound
                query.reply_err(pack(ErrorReply("busy", f"{MAX_QUEUED_REQUESTS} requests already waiting").to_wire()))
        return callback

    def _on_select(self, sample: zenoh.Sample) -> None:
        """A viewer's SelectRequest (Zenoh thread): validate, then stream that env from the next frame on."""
        try:
            request = SelectRequest.from_wire(unpack(self._payload_bytes(sample.payload), limits=self.request_limits),
                                              num_envs=self.env.num_envs)
        except ProtocolError as e:
            self._ignore_select(str(ErrorReply.from_exception(e)))
            return
        except Exception as e:  # noqa: BLE001 - whatever a sender puts there, the server keeps serving
            self._ignore_select(f"{type(e).__name__}: {e}")
            return
        if request.selected != self.selected:
            log.info("episode stream: selected env %d (was %d)", request.selected, self.selected)
        self.selected = request.selected
        self.selects += 1

    def _ignore_select(self, reason: str) -> None:
        self.selects_ignored += 1
        now = time.monotonic()
        if now - self._select_warned_at < SELECT_WARN_PERIOD_S:
            self._select_unlogged += 1
            return
        more = f" ({self._select_unlogged} more ignored since the last report)" if self._select_unlogged else ""
        self._select_warned_at, self._select_unlogged = now, 0
        log.warning("ignored select message on %s: %s; still streaming env %d%s",
                    keys.sim_select(self.server_id), reason, self.selected, more)

    def serve(self, stop: threading.Event | None = None, poll_s: float = 0.1) -> None:
        """Handle requests on this thread until `stop` is set."""
        stop = stop or threading.Event()
        while not stop.is_set():
            try:
                kind, key, query = self._queue.get(timeout=poll_s)
            except queue.Empty:
                continue
            self.handle(kind, key, query)
            del query  # dropping the last reference finalises the query (no more replies)

    # ---- requests --------------------------------------------------------------------------

    def _payload_bytes(self, payload: zenoh.ZBytes | None) -> bytes:
        """A request's payload as bytes (b"" when there is none), refused with code "size" above the cap
        before it is copied."""
        size = len(payload) if payload is not None else 0
        if size > self.request_limits.max_message_bytes:
            raise ProtocolError(f"payload of {size} bytes exceeds the cap of {self.request_limits.max_message_bytes}",
                                code="size")
        return payload.to_bytes() if payload is not None else b""

    def handle(self, kind: str, key: str, query: zenoh.Query) -> None:
        self.requests += 1
        try:
            data = self._payload_bytes(query.payload)
            if kind == "info":
                if data:
                    InfoRequest.from_wire(unpack(data, limits=self.request_limits))
                query.reply(key, pack(self.info().to_wire(), limits=REPLY_LIMITS))
            elif kind == "reset":
                request = ResetRequest.from_wire(unpack(data, limits=self.request_limits))
                query.reply(key, pack(self.reset(request.stagger).to_wire(self.depth), limits=REPLY_LIMITS))
            else:
                request = StepRequest.from_wire(unpack(data, limits=self.request_limits),
                                                num_envs=self.env.num_envs, num_actions=NUM_ACTIONS,
                                                limits=self.request_limits)
                self.check_counter(request.step)
                reply = self.step(request)
                query.reply(key, pack(reply.to_wire(self.depth), limits=REPLY_LIMITS))
                self.maybe_publish_frame()
        except StepCounterError as e:
            self._reply_error(query, kind, ErrorReply(e.code, str(e), "step", expected_step=e.expected))
        except ProtocolError as e:
            self._reply_error(query, kind, ErrorReply.from_exception(e))
        except Exception as e:  # an env failure: report it and keep serving
            log.exception("%s request failed", kind)
            self._reply_error(query, kind, ErrorReply("internal", f"{type(e).__name__}: {e}"))

    def _reply_error(self, query: zenoh.Query, kind: str, error: ErrorReply) -> None:
        self.errors += 1
        log.warning("refused %s request: %s", kind, error)
        try:
            query.reply_err(pack(error.to_wire()))
        except Exception as e:  # the querier may be gone (timed out): nothing more to do
            log.warning("could not send the error reply: %s", e)

    def check_counter(self, step: int) -> None:
        if self.next_step is None:
            raise StepCounterError("step before the first reset: send a reset request first", None, "not_reset")
        if step != self.next_step:
            what = "duplicated or late" if step < self.next_step else "ahead of the server"
            raise StepCounterError(f"step counter {step} refused ({what}): expected {self.next_step}",
                                   self.next_step)

    def info(self) -> InfoReply:
        env, cfg = self.env, self.env.cfg
        return InfoReply(
            server_id=self.server_id, num_envs=env.num_envs, num_actions=NUM_ACTIONS, observation_spec=self.spec,
            depth=self.depth, max_episode_length=int(env.max_episode_length), control_dt=float(env.dt),
            next_step=self.next_step, preset=self.preset,
            max_request_bytes=self.request_limits.max_message_bytes, episode_rate_hz=self.episode_rate_hz,
            config=cfg.model_dump(mode="json"), terrain=env.terrain_description(), selected=self.selected,
            instance=self.instance)

    def reset(self, stagger: bool = False) -> ResetReply:
        obs = self.env.reset(stagger)
        self.next_step = 0
        return ResetReply(self.server_id, 0, obs, self.instance)

    def step(self, request: StepRequest) -> StepReply:
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.env.step(request.actions)
        sim_s = time.perf_counter() - t0
        self.next_step = request.step + 1
        self.last_log = info.get("log", {})
        return StepReply(self.server_id, request.step, obs, reward, terminated, truncated, self.last_log, sim_s,
                         self.instance)

    # ---- viewer stream -----------------------------------------------------------------------

    def maybe_publish_frame(self) -> None:
        """Publish an episode frame if the last one is older than 1/rate and someone listens.
        DROP + background priority: a slow viewer never holds up a step."""
        now = time.monotonic()
        if self._publisher is None or now - self._last_frame_t < self.episode_period:
            return
        matching = self._publisher.matching_status
        if not getattr(matching, "matching", matching):
            return
        self._last_frame_t = now
        try:
            self._publisher.put(pack(self.episode_frame()))
        except Exception:
            log.exception("episode frame not published")

    def watched_envs(self, selected: int) -> np.ndarray:
        """The first `watched_envs` envs, and the selected one after them when it is not among them."""
        return self.watched if selected < self.watched.size else np.append(self.watched, selected)

    def episode_frame(self) -> dict:
        selected = self.selected  # one read: a select arriving meanwhile applies to the next frame
        frame = dict(self.env.episode_frame(self.watched_envs(selected), selected))
        if self.depth is not None and frame.get("depth") is not None:
            frame["depth"] = normalized_depth_to_mm(frame["depth"], self.depth.near_m, self.depth.far_m)
        steps = self.next_step or 0
        frame.update(type="episode_frame", server_id=self.server_id, step=steps, sim_time=steps * float(self.env.dt),
                     reward_terms={k[len("reward/"):]: v for k, v in self.last_log.items() if k.startswith("reward/")})
        return frame


class StepCounterError(Exception):
    """A step whose counter is not the expected one (code "step_counter"), or a step before
    the first reset (code "not_reset")."""

    def __init__(self, message: str, expected: int | None, code: str = "step_counter"):
        super().__init__(message)
        self.expected = expected
        self.code = code
