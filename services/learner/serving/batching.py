"""Batched serving of the policy API, independent of the inference engine (torch or onnxruntime).

`BatchingServer` answers `prior/policy/act` and `prior/policy/info` for a `Backend` (policy_server.py:
the torch InferencePolicy; onnx_server.py: an exported graph on onnxruntime, no torch):

- **Batching.** Zenoh's callback only queues a query with its arrival time; one worker thread takes
  the queued calls, waits at most `window_ms` (default 1 ms) after the oldest one for more, and runs
  all of them through one forward pass of the backend. It closes the window early once every client
  active in the last second is in the batch, so a single robot never waits for the window.
- **Per-client state.** Each `client_id` has its own recurrent state (H1 proprio history, H2 depth
  stack, GRU state, per robot; the mirrored stream's too for a mirror-averaged policy) in a bounded
  `ClientTable`: an idle TTL, an explicit release, and, when the table is full, the least recently used
  client is evicted only if it has been idle for `evict_idle_s`; otherwise the newcomer is refused
  (`busy`), so new ids can never push out robots that are walking. An expired or evicted client is
  remembered: its next call gets `state_expired` (with the reason) instead of silently starting over.
- **Isolation.** Every call is decoded and checked on its own before it joins a batch: a malformed
  call gets its error reply at once and never reaches the forward pass; a client's calls are taken
  one per batch, in order (its state advances one frame per call), at most `max_pending` waiting;
  a batch holds at most `max_batch_robots` robots (the rest wait for the next one).

Timings of every stage (queue wait, decode, forward, reply) are kept in `stats()`, which info
returns: what `prior bench policy` reports as the profile. PROTOCOL.md 7 is the wire reference.
"""

from __future__ import annotations

import queue
import threading
import time
import uuid
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from prior_common.client import (
    ACT_TYPE, BUSY, INFO_TYPE, INTERNAL, RELEASE_TYPE, RELEASED_TYPE, SEQ, STATE_EXPIRED, ActReply, ActRequest,
    ObsSpec, PolicyError, PolicyInfo, error_message)
from prior_common.protocol import keys
from prior_common.protocol.codec import ProtocolError, pack, unpack

DEFAULT_WINDOW_MS = 1.0
DEFAULT_MAX_CLIENTS = 256
DEFAULT_TTL_S = 60.0
DEFAULT_EVICT_IDLE_S = 1.0
DEFAULT_MAX_ROBOTS = 1024  # per call
DEFAULT_MAX_BATCH_ROBOTS = 4096  # per forward pass
DEFAULT_MAX_PENDING = 4  # calls of one client waiting at once
ACTIVE_S = 1.0  # a client that called within this long is expected in the next batch
MAX_QUEUE = 4096


class Backend(Protocol):
    """What BatchingServer needs from an inference engine."""

    name: str  # "torch" | "onnxruntime"
    iteration: int

    def observation_spec(self) -> dict[str, ObsSpec]: ...

    def depth_range(self) -> tuple[float, float]: ...

    def info_fields(self) -> dict[str, Any]:
        """PolicyInfo's fields other than observation_spec, backend, server, batching, clients, stats."""
        ...

    def new_state(self, num_robots: int) -> Any: ...

    def act(self, states: list[Any], obs: list[dict[str, np.ndarray]], resets: list[np.ndarray | None]
            ) -> list[np.ndarray]:
        """One forward pass for every call: reset the flagged robots, push each call's frame into its
        state's histories, and return each call's actions (n_i, 12) float32, in order."""
        ...


# ----------------------------------------------------------------------------- the client table

@dataclass
class ClientEntry:
    state: Any
    num_robots: int
    next_seq: int = 0
    last_used: float = 0.0
    calls: int = 0


class ClientTable:
    """Bounded, LRU-ordered client states with an idle TTL; expiries and evictions are remembered
    (`gone`, bounded too) so that the client's next call is told, never silently restarted."""

    def __init__(self, max_clients: int = DEFAULT_MAX_CLIENTS, ttl_s: float = DEFAULT_TTL_S,
                 evict_idle_s: float = DEFAULT_EVICT_IDLE_S, clock=time.monotonic):
        if max_clients < 1 or ttl_s <= 0:
            raise ValueError("max_clients must be >= 1 and ttl_s > 0")
        self.max_clients, self.ttl_s, self.evict_idle_s, self.clock = max_clients, ttl_s, evict_idle_s, clock
        self.entries: OrderedDict[str, ClientEntry] = OrderedDict()
        self.gone: OrderedDict[str, str] = OrderedDict()  # client id -> why its state went
        self.expired = self.evicted = 0

    def __len__(self) -> int:
        return len(self.entries)

    def __contains__(self, client_id: str) -> bool:
        return client_id in self.entries

    def _forget(self, client_id: str, reason: str) -> None:
        self.entries.pop(client_id, None)
        self.gone[client_id] = reason
        self.gone.move_to_end(client_id)
        while len(self.gone) > 4 * self.max_clients:
            self.gone.popitem(last=False)

    def sweep(self, now: float | None = None) -> None:
        """Expire every client idle for longer than the TTL (the LRU order puts them first)."""
        now = self.clock() if now is None else now
        while self.entries:
            client_id, entry = next(iter(self.entries.items()))
            idle = now - entry.last_used
            if idle <= self.ttl_s:
                break
            self._forget(client_id, f"idle for {idle:.1f} s, longer than the server's client TTL of {self.ttl_s:g} s")
            self.expired += 1

    def get(self, client_id: str) -> ClientEntry | None:
        return self.entries.get(client_id)

    def admit(self, client_id: str, num_robots: int, state: Any, now: float | None = None) -> ClientEntry:
        """A new entry (replacing any for this id); when the table is full, evicts the least recently
        used client if it is idle enough, else refuses with `busy`."""
        now = self.clock() if now is None else now
        self.entries.pop(client_id, None)
        if len(self.entries) >= self.max_clients:
            oldest_id, oldest = next(iter(self.entries.items()))
            idle = now - oldest.last_used
            if idle < self.evict_idle_s:
                raise PolicyError(f"the server's table of {self.max_clients} clients is full of active clients "
                                  f"(the least recently used called {idle * 1000:.0f} ms ago); try later or release "
                                  "clients you no longer use", code=BUSY)
            self._forget(oldest_id, f"evicted: the server's table of {self.max_clients} clients was full and this "
                                    f"client was the least recently used (idle {idle:.1f} s)")
            self.evicted += 1
        self.gone.pop(client_id, None)
        entry = self.entries[client_id] = ClientEntry(state, num_robots, last_used=now)
        return entry

    def touch(self, client_id: str, now: float | None = None) -> None:
        entry = self.entries.get(client_id)
        if entry is not None:
            entry.last_used = self.clock() if now is None else now
            self.entries.move_to_end(client_id)

    def release(self, client_id: str) -> bool:
        self.gone.pop(client_id, None)
        return self.entries.pop(client_id, None) is not None

    def active(self, now: float, within_s: float = ACTIVE_S) -> int:
        """Clients that called within the last `within_s` (they are at the end of the LRU order)."""
        count = 0
        for entry in reversed(list(self.entries.values())):  # a snapshot: info reads it from Zenoh's thread
            if now - entry.last_used > within_s:
                break
            count += 1
        return count


# ----------------------------------------------------------------------------- stats

@dataclass
class Stats:
    queries: int = 0  # act calls answered with actions
    errors: int = 0
    batches: int = 0
    robots: int = 0
    wait_s: float = 0.0  # arrival -> its batch starts
    decode_s: float = 0.0
    forward_s: float = 0.0  # per batch
    reply_s: float = 0.0  # encode + send
    max_batch: int = 0
    server_ms: deque = field(default_factory=lambda: deque(maxlen=20000))  # arrival -> reply sent

    def to_wire(self) -> dict:
        q, b = max(self.queries, 1), max(self.batches, 1)
        lat = np.asarray(list(self.server_ms), dtype=np.float64)  # a snapshot (the worker appends)
        pct = (lambda p: float(np.percentile(lat, p)) if lat.size else 0.0)
        return {"queries": self.queries, "errors": self.errors, "batches": self.batches, "robots": self.robots,
                "batch_mean": self.queries / b, "batch_max": self.max_batch, "robots_per_batch": self.robots / b,
                "wait_ms_per_query": 1e3 * self.wait_s / q, "decode_ms_per_query": 1e3 * self.decode_s / q,
                "forward_ms_per_batch": 1e3 * self.forward_s / b, "forward_ms_per_query": 1e3 * self.forward_s / q,
                "reply_ms_per_query": 1e3 * self.reply_s / q, "server_p50_ms": pct(50), "server_p99_ms": pct(99)}


# ----------------------------------------------------------------------------- the server

@dataclass
class _Call:
    query: Any  # a zenoh.Query, or a _Local for in-process calls
    arrival: float  # perf_counter at the callback
    request: ActRequest | None = None
    carried: bool = False  # deferred from an earlier batch


class _Local:
    """An in-process stand-in for a zenoh.Query (BatchingServer.handle_act): keeps the reply."""

    def __init__(self, payload: bytes | None):
        self.payload_bytes = payload
        self.reply_bytes: bytes | None = None
        self.done = threading.Event()


class BatchingServer:
    def __init__(self, backend: Backend, *, window_ms: float = DEFAULT_WINDOW_MS,
                 max_clients: int = DEFAULT_MAX_CLIENTS, ttl_s: float = DEFAULT_TTL_S,
                 evict_idle_s: float = DEFAULT_EVICT_IDLE_S, max_robots: int = DEFAULT_MAX_ROBOTS,
                 max_batch_robots: int = DEFAULT_MAX_BATCH_ROBOTS, max_pending: int = DEFAULT_MAX_PENDING,
                 max_request_bytes: int | None = None, clock=time.monotonic):
        self.backend = backend
        self.window_s = max(0.0, window_ms) / 1e3
        self.table = ClientTable(max_clients, ttl_s, evict_idle_s, clock)
        self.clock = clock
        self.max_robots = max_robots
        self.max_batch_robots = max(max_batch_robots, max_robots)
        self.max_pending = max_pending
        spec = backend.observation_spec()
        per_robot = sum(4 * int(np.prod(s.shape)) for s in spec.values()) + 8
        self.max_request_bytes = max_request_bytes or (per_robot * max_robots + (64 << 10))
        self.instance = uuid.uuid4().hex[:12]
        self.stats_ = Stats()
        self.lock = threading.Lock()  # one forward pass at a time (the learner swaps weights under it)
        self._queue: queue.Queue[_Call] = queue.Queue()
        self._carry: list[_Call] = []  # decoded calls deferred to the next batch (a client's later calls)
        self._pending: dict[str, int] = {}  # client id -> its carried calls
        self._decode_s = 0.0
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None

    # ---- info ------------------------------------------------------------------------------------
    def info(self) -> PolicyInfo:
        now = self.clock()
        return PolicyInfo(
            **self.backend.info_fields(), observation_spec=self.backend.observation_spec(),
            max_robots=self.max_robots, backend=self.backend.name, server=self.instance,
            batching={"window_ms": self.window_s * 1e3, "max_batch_robots": self.max_batch_robots,
                      "max_pending_per_client": self.max_pending, "max_request_bytes": self.max_request_bytes},
            clients={"max": self.table.max_clients, "ttl_s": self.table.ttl_s, "evict_idle_s": self.table.evict_idle_s,
                     "count": len(self.table), "active": self.table.active(now), "expired": self.table.expired,
                     "evicted": self.table.evicted},
            stats=self.stats())

    def stats(self) -> dict:
        return self.stats_.to_wire()

    def handle_info(self, payload: bytes | None = None) -> bytes:
        return pack(self.info().to_wire())

    # ---- one call in process (tests, the learner's own use) -----------------------------------------
    def handle_act(self, payload: bytes | None) -> bytes:
        """Answer one act payload as the worker would (a batch of one when no worker runs)."""
        call = _Call(_Local(payload), time.perf_counter())
        if self._worker is not None and self._worker.is_alive():
            self._enqueue(call)
            call.query.done.wait()
        else:
            self._run_batch([call])
        return call.query.reply_bytes

    # ---- Zenoh ---------------------------------------------------------------------------------------
    def serve(self, session, stop: threading.Event | None = None) -> None:
        """Declare the queryables, run the worker, and block until `stop` is set (or forever)."""
        self.start()

        def on_act(query):
            self._enqueue(_Call(query, time.perf_counter()))

        def on_info(query):
            _reply(query, self.handle_info())

        q_act = session.declare_queryable(keys.POLICY_ACT, on_act)
        q_info = session.declare_queryable(keys.POLICY_INFO, on_info)
        try:
            while not self._stop.is_set() and (stop is None or not stop.is_set()):
                (stop or self._stop).wait(0.2)
        finally:
            q_act.undeclare()
            q_info.undeclare()
            self.close()

    def start(self) -> None:
        if self._worker is None or not self._worker.is_alive():
            self._stop.clear()
            self._worker = threading.Thread(target=self._work, name="policy-batcher", daemon=True)
            self._worker.start()

    def close(self) -> None:
        self._stop.set()
        worker, self._worker = self._worker, None
        if worker is not None and worker is not threading.current_thread():
            worker.join(5)

    def _enqueue(self, call: _Call) -> None:
        if self._queue.qsize() >= MAX_QUEUE:
            self._reply_error(call, PolicyError(f"{MAX_QUEUE} calls are waiting; try again", code=BUSY))
            return
        self._queue.put(call)

    # ---- the worker ----------------------------------------------------------------------------------
    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                calls = self._collect()
            except Exception:  # noqa: BLE001 - the calls it held were answered by _decode; keep serving
                calls = []
            if calls:
                try:
                    self._run_batch(calls)
                except Exception as err:  # noqa: BLE001 - the server keeps serving
                    for call in calls:
                        self._reply_error(call, PolicyError(f"internal error: {err!r}", code=INTERNAL))
            else:
                self.table.sweep()

    def _collect(self) -> list[_Call]:
        """The decoded calls of the next batch: the carried-over ones, the queued ones, and whatever
        arrives until the window after the oldest closes (or every active client is in)."""
        calls = list(self._carry)
        self._carry = []
        if not calls:
            try:
                first = self._queue.get(timeout=0.2)
            except queue.Empty:
                return []
            if self._decode(first) is None:
                return []
            calls.append(first)
        deadline = calls[0].arrival + self.window_s
        ids = {c.request.client_id for c in calls}
        while True:
            try:
                while True:
                    call = self._queue.get_nowait()
                    if self._decode(call) is not None:
                        calls.append(call)
                        ids.add(call.request.client_id)
            except queue.Empty:
                pass
            now = time.perf_counter()
            if now >= deadline or len(ids) >= max(1, self.table.active(self.clock())):
                break
            try:
                call = self._queue.get(timeout=deadline - now)
            except queue.Empty:
                break
            if self._decode(call) is not None:
                calls.append(call)
                ids.add(call.request.client_id)
        return calls

    def _decode(self, call: _Call) -> ActRequest | None:
        """The call's request, or None after an immediate reply (an error, or a release)."""
        if call.request is not None:
            return call.request
        t0 = time.perf_counter()
        try:
            return self._decode_payload(call)
        finally:
            self._decode_s += time.perf_counter() - t0

    def _decode_payload(self, call: _Call) -> ActRequest | None:
        query = call.query
        payload = query.payload_bytes if isinstance(query, _Local) else (
            query.payload.to_bytes() if query.payload is not None else None)
        try:
            if payload is not None and len(payload) > self.max_request_bytes:
                raise ProtocolError(f"request of {len(payload)} bytes exceeds this server's cap of "
                                    f"{self.max_request_bytes} ({self.max_robots} robots)", code="size")
            message = unpack(payload)
            if message.get("type") == RELEASE_TYPE:
                client = message.get("client_id")
                released = isinstance(client, str) and self.table.release(client)
                self._reply(call, pack({"type": RELEASED_TYPE, "client_id": str(client), "released": released}))
                return None
            call.request = ActRequest.from_wire(message, self.backend.observation_spec(), max_robots=self.max_robots,
                                                depth_range=self.backend.depth_range())
            return call.request
        except ProtocolError as err:
            self._reply_error(call, err)
            return None
        except Exception as err:  # noqa: BLE001 - a validator's own failure must not end the worker
            self._reply_error(call, ProtocolError(f"invalid request ({type(err).__name__})", code="invalid"))
            return None

    def _admit(self, request: ActRequest):
        """The client's table entry for this call (created or replaced when the call may start over),
        or PolicyError (state_expired, seq, shape, busy)."""
        client, n = request.client_id, request.num_robots
        entry = self.table.get(client)
        starts_over = request.resets_all
        if entry is None:
            reason = self.table.gone.get(client)
            if not starts_over:
                if reason is not None:
                    raise PolicyError(f"this client's state expired ({reason}): send reset true for every robot",
                                      code=STATE_EXPIRED, details={"reason": reason})
                if request.seq is not None and request.seq > 0:
                    reason = ("unknown client at call seq > 0: the server restarted or never saw it "
                              f"(server instance {self.instance})")
                    raise PolicyError(f"this client's state expired ({reason}): send reset true for every robot",
                                      code=STATE_EXPIRED, details={"reason": reason})
            return self.table.admit(client, n, self.backend.new_state(n))
        if entry.num_robots != n:
            if not starts_over:
                raise PolicyError(f"this client's state holds {entry.num_robots} robots, the call has {n}: send "
                                  "reset true for every robot to start over with another count", field="obs.proprio",
                                  code="shape")
            entry = self.table.admit(client, n, self.backend.new_state(n))
        elif request.seq is not None and request.seq != entry.next_seq and not starts_over:
            raise PolicyError(f"call seq {request.seq} out of order, expected {entry.next_seq} (a lost reply or a "
                              "duplicate): send reset true for every robot", field="seq", code=SEQ,
                              details={"expected_seq": entry.next_seq})
        return entry

    def _run_batch(self, calls: list[_Call]) -> None:
        start = time.perf_counter()
        batch: list[tuple[_Call, ActRequest, ClientEntry]] = []
        seen: set[str] = set()  # clients in this batch, or with a call carried to the next one
        robots = 0
        self.table.sweep()
        for call in calls:
            request = self._decode(call)
            if request is None:
                continue
            client = request.client_id
            if call.carried:
                call.carried = False
                self._pending[client] -= 1
                if self._pending[client] <= 0:
                    del self._pending[client]
            if client in seen or robots + request.num_robots > self.max_batch_robots:
                seen.add(client)  # its later calls wait too: a client's calls run in order
                waiting = self._pending.get(client, 0)
                if waiting >= self.max_pending:
                    self._reply_error(call, PolicyError(f"{waiting} calls of this client are waiting; wait for "
                                                        "the replies", code=BUSY))
                else:
                    self._pending[client] = waiting + 1
                    call.carried = True
                    self._carry.append(call)
                continue
            try:
                entry = self._admit(request)
            except ProtocolError as err:
                self._reply_error(call, err)
                continue
            self.table.touch(client)  # in use: a newcomer later in this batch cannot evict it
            seen.add(client)
            robots += request.num_robots
            batch.append((call, request, entry))
        if not batch:
            return
        t_forward = time.perf_counter()
        with self.lock:
            actions = self.backend.act([e.state for _, _, e in batch], [r.obs for _, r, _ in batch],
                                       [r.reset for _, r, _ in batch])
            iteration = self.backend.iteration
        t_reply = time.perf_counter()
        now = self.clock()
        for (call, request, entry), a in zip(batch, actions):
            entry.next_seq = (request.seq if request.seq is not None else entry.next_seq) + 1
            entry.calls += 1
            self.table.touch(request.client_id, now)
            reply = ActReply(a, iteration, request.client_id, request.seq, len(batch),
                             1e3 * (time.perf_counter() - call.arrival), self.instance)
            self._reply(call, pack(reply.to_wire()))
            self.stats_.server_ms.append(1e3 * (time.perf_counter() - call.arrival))
        end = time.perf_counter()
        s = self.stats_
        s.queries += len(batch)
        s.batches += 1
        s.robots += robots
        s.max_batch = max(s.max_batch, len(batch))
        s.wait_s += sum(start - c.arrival for c, _, _ in batch)
        s.decode_s += self._decode_s
        self._decode_s = 0.0
        s.forward_s += t_reply - t_forward
        s.reply_s += end - t_reply

    # ---- replies -------------------------------------------------------------------------------------
    def _reply(self, call: _Call, payload: bytes) -> None:
        if isinstance(call.query, _Local):
            call.query.reply_bytes = payload
            call.query.done.set()
        else:
            _reply(call.query, payload)

    def _reply_error(self, call: _Call, err: ProtocolError) -> None:
        self.stats_.errors += 1
        details = getattr(err, "details", {}) or {}
        self._reply(call, pack(error_message(err.code, err.reason, err.field, **details)))


def _reply(query, payload: bytes) -> None:
    """Reply (express: no batching delay in Zenoh's transmit queue) and finalise the query at once, so
    the querier's get ends with this reply."""
    try:
        query.reply(query.key_expr, payload, express=True)
    except Exception:  # noqa: BLE001 - the querier may have gone (timed out, closed)
        pass
    finally:
        try:
            query.drop()
        except Exception:  # noqa: BLE001
            pass


__all__ = ["ACT_TYPE", "INFO_TYPE", "Backend", "BatchingServer", "ClientTable", "Stats"]
