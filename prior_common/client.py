"""The policy API's messages and PolicyClient: ask a remote PRIOR policy for actions over Zenoh
(no torch needed). PROTOCOL.md, "Policy API", is the reference; the servers
(services/learner/serving/: policy_server.py with torch, onnx_server.py with onnxruntime, and the
learner's live policy) validate requests with the same models.

    client = PolicyClient(connect="tcp/127.0.0.1:7447")
    info = client.info()                                      # PolicyInfo: observation spec, joints, scales
    actions = client.act({"proprio": o, "phase": phi}, reset=first_step)   # (n, 12) float32
    reply = client.act_reply(obs)                             # ActReply: actions, iteration, batch, server_ms
    client.release()                                          # drop this client's state on the server

The server keeps each client's recurrent state (proprio and depth histories, GRU state) between
calls. When that state is gone (idle past the server's TTL, evicted from its bounded table, or the
server restarted) the next call raises `StateExpired`: start new episodes (`reset` all true), as a
robot does after any interruption. `PolicyClient` reopens its Zenoh session when the router it
talks to went away, and retries until `reconnect_s`.
"""

from __future__ import annotations

import time
import reprlib
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prior_common.protocol import keys
from prior_common.protocol.codec import ProtocolError, decode_array, encode_array, mm_to_normalized_depth, pack, unpack
from prior_common.protocol.messages import get_field, get_int, require_finite

ACT_TYPE = "policy_act"  # request and reply share it (the reply also has "actions")
INFO_TYPE = "policy_info"
RELEASE_TYPE = "policy_release"
RELEASED_TYPE = "policy_released"
MAX_CLIENT_ID = 64
NUM_ACTIONS = 12

# Error codes of the policy API besides the codec's (decode, version, type, missing, dtype, shape, size,
# non_finite, invalid): see PROTOCOL.md 7.4.
STATE_EXPIRED = "state_expired"  # the server has no state for this client any more: reset every robot
SEQ = "seq"  # a call out of order (a lost reply, a duplicate): reset every robot
BUSY = "busy"  # the client table is full of active clients, or too many calls of this client wait
INTERNAL = "internal"


class PolicyError(ProtocolError):
    """An error reply of a policy server (`code`, `field`, the server's message; `details` the rest)."""

    def __init__(self, message: str, *, field: str | None = None, code: str = "invalid", details: dict | None = None):
        super().__init__(message, field=field, code=code)
        self.details = details or {}


class StateExpired(PolicyError):
    """The server no longer holds this client's recurrent state (`reason` says why): send the next
    call with `reset` true for every robot (`details["reason"]`: idle, evicted, unknown)."""


def error_message(code: str, message: str, field: str | None = None, **details: Any) -> dict:
    """The wire map of an error reply (PROTOCOL.md 4.5 / 7.4)."""
    return {"type": "error", "error": {"code": code, "message": message, "field": field, **details}}


def raise_if_error(reply: dict) -> dict:
    if reply.get("type") != "error":
        return reply
    e = reply.get("error") if isinstance(reply.get("error"), dict) else {}
    code, message = str(e.get("code", "error")), str(e.get("message", "error"))
    details = {k: v for k, v in e.items() if k not in ("code", "message", "field")}
    kind = StateExpired if code == STATE_EXPIRED else PolicyError
    raise kind(message, field=e.get("field"), code=code, details=details)


# ----------------------------------------------------------------------------- observations

@dataclass(frozen=True)
class ObsSpec:
    """One observation a policy reads, per robot: shape, the wire dtypes it accepts, and its units."""

    shape: tuple[int, ...]
    dtypes: tuple[str, ...] = ("float32",)
    units: str = ""

    def to_wire(self) -> dict:
        return {"shape": list(self.shape), "dtypes": list(self.dtypes), "units": self.units}

    @classmethod
    def from_wire(cls, m: Any, prefix: str) -> ObsSpec:
        if not isinstance(m, dict):
            raise ProtocolError("must be a map", field=prefix, code="type")
        shape = get_field(m, "shape", list, prefix=prefix + ".")
        dtypes = get_field(m, "dtypes", list, prefix=prefix + ".")
        return cls(tuple(int(d) for d in shape), tuple(str(d) for d in dtypes),
                   str(get_field(m, "units", str, required=False, default="", prefix=prefix + ".")))


PROPRIO_UNITS = ("o_t (45): ang vel rad/s x0.25, projected gravity, command (vx m/s x2, vy m/s x2, wz rad/s x0.25), "
                 "leg q - q_default rad, leg qd rad/s x0.05, previous action (DEPLOY.md)")
PHASE_UNITS = "gait phase in [0, 1), advanced by dt/T per control step"
DEPTH_UNITS = "normalised depth in [0, 1] (float32) or uint16 mm; one camera frame, the server stacks distinct frames"


def observation_spec(depth_shape: tuple[int, int] | None, privileged: dict[str, int] | None = None
                     ) -> dict[str, ObsSpec]:
    """What a policy reads per robot: proprio (45), phase (1), depth (H, W) when it uses depth, and a
    privileged teacher's true base velocity (3) and height scan (187)."""
    spec = {"proprio": ObsSpec((45,), ("float32",), PROPRIO_UNITS), "phase": ObsSpec((1,), ("float32",), PHASE_UNITS)}
    if depth_shape is not None:
        spec["depth"] = ObsSpec(tuple(depth_shape), ("float32", "uint16"), DEPTH_UNITS)
    for name, dim in (privileged or {}).items():
        spec[name] = ObsSpec((dim,), ("float32",), "privileged (teacher)")
    return spec


# ----------------------------------------------------------------------------- messages

@dataclass
class ActRequest:
    """`prior/policy/act`: the current frame of n robots of one client.

    seq: this client's call counter (0, 1, 2, ... over successful calls). A server without state for
    the client refuses seq > 0 unless every robot resets (`state_expired`); one with state refuses a
    seq other than the next (`seq`: a lost reply or a duplicate would shift the histories)."""

    client_id: str
    obs: dict[str, np.ndarray]
    reset: np.ndarray | None = None  # (n,) bool
    seq: int | None = None

    @property
    def num_robots(self) -> int:
        return int(self.obs["proprio"].shape[0])

    @property
    def resets_all(self) -> bool:
        return self.reset is not None and bool(self.reset.all())

    def to_wire(self) -> dict:
        msg: dict[str, Any] = {"type": ACT_TYPE, "client_id": self.client_id,
                               "obs": {k: encode_array(np.ascontiguousarray(v)) for k, v in self.obs.items()}}
        if self.reset is not None:
            msg["reset"] = encode_array(np.asarray(self.reset, dtype=bool).reshape(-1))
        if self.seq is not None:
            msg["seq"] = int(self.seq)
        return msg

    @classmethod
    def from_wire(cls, m: dict, spec: dict[str, ObsSpec], *, max_robots: int = 1024,
                  depth_range: tuple[float, float] | None = None) -> ActRequest:
        """Check every field against the policy's observation spec; float32 observations out (uint16 mm
        depth normalised with depth_range). Raises ProtocolError naming the field."""
        kind = m.get("type")
        if kind is not None and kind != ACT_TYPE:
            raise ProtocolError(f"message type must be {ACT_TYPE!r} (or {RELEASE_TYPE!r}), got {reprlib.repr(kind)}",
                                field="type", code="type")
        client = get_field(m, "client_id", str, required=False, default="default")
        if not 0 < len(client) <= MAX_CLIENT_ID:
            raise ProtocolError(f"client_id must be 1-{MAX_CLIENT_ID} characters", field="client_id", code="invalid")
        seq = get_int(m, "seq", required=False)
        wire = get_field(m, "obs", dict)
        unknown = sorted(set(map(str, wire)) - set(spec))
        if unknown:
            raise ProtocolError(f"unknown observations {reprlib.repr(unknown)}; this policy reads {sorted(spec)}",
                                field="obs", code="invalid")
        obs: dict[str, np.ndarray] = {}
        n = None
        for name, s in spec.items():
            if name not in wire:
                raise ProtocolError(f"this policy needs obs.{name} {('(n', *s.shape)}", field=f"obs.{name}",
                                    code="missing")
            array = decode_array(wire[name], f"obs.{name}", dtype=s.dtypes)
            if name == "phase" and array.ndim == 1:
                array = array.reshape(-1, 1)
            if array.ndim != 1 + len(s.shape) or tuple(array.shape[1:]) != s.shape:
                raise ProtocolError(f"must be (n, {', '.join(map(str, s.shape))}), got {tuple(array.shape)}",
                                    field=f"obs.{name}", code="shape")
            if n is None:
                n = array.shape[0]
                if not 0 < n <= max_robots:
                    raise ProtocolError(f"n must be 1..{max_robots} robots per call, got {n}", field=f"obs.{name}",
                                        code="size" if n > max_robots else "shape")
            elif array.shape[0] != n:
                raise ProtocolError(f"must have n = {n} rows (as obs.proprio), got {array.shape[0]}",
                                    field=f"obs.{name}", code="shape")
            if array.dtype == np.uint16:
                if depth_range is None:
                    raise ProtocolError("uint16 depth needs the policy's depth range", field=f"obs.{name}",
                                        code="dtype")
                array = mm_to_normalized_depth(array, *depth_range)  # as the learner decodes the sim's depth
            else:
                array = np.array(array, dtype=np.float32)  # a writable copy (the wire buffer is read-only)
                require_finite(array, f"obs.{name}")
            obs[name] = array
        reset = None
        if m.get("reset") is not None:
            reset = decode_array(m["reset"], "reset", dtype="bool").reshape(-1)
            if reset.shape[0] != n:
                raise ProtocolError(f"must be (n,) bool with n = {n}, got {reset.shape[0]}", field="reset", code="shape")
        return cls(client, obs, reset, seq)


@dataclass
class ActReply:
    """The actions of one act call, and where they came from."""

    actions: np.ndarray  # (n, 12) float32
    iteration: int  # the policy's training iteration (the live learner's changes between calls)
    client_id: str = ""
    seq: int | None = None
    batch: int = 1  # act calls that shared this forward pass
    server_ms: float = 0.0  # arrival at the server to reply, ms
    server: str = ""  # the serving instance (a new one after a restart)

    def to_wire(self) -> dict:
        msg = {"type": ACT_TYPE, "actions": encode_array(np.asarray(self.actions, np.float32)),
               "iteration": int(self.iteration), "client_id": self.client_id, "batch": int(self.batch),
               "server_ms": float(self.server_ms), "server": self.server}
        if self.seq is not None:
            msg["seq"] = int(self.seq)
        return msg

    @classmethod
    def from_wire(cls, m: dict) -> ActReply:
        raise_if_error(m)
        actions = decode_array(get_field(m, "actions", dict), "actions", dtype="float32")
        if actions.ndim != 2 or actions.shape[1] != NUM_ACTIONS:
            raise ProtocolError(f"must be (n, 12), got {actions.shape}", field="actions", code="shape")
        return cls(actions, int(get_field(m, "iteration", int, required=False, default=-1)),
                   str(get_field(m, "client_id", str, required=False, default="")),
                   get_int(m, "seq", required=False), int(get_field(m, "batch", int, required=False, default=1)),
                   float(get_field(m, "server_ms", (int, float), required=False, default=0.0)),
                   str(get_field(m, "server", str, required=False, default="")))


@dataclass
class PolicyInfo:
    """`prior/policy/info`: what the served policy reads and how its actions are applied."""

    checkpoint: str
    iteration: int
    preset: str
    observation_spec: dict[str, ObsSpec]
    depth_range_m: tuple[float, float]
    num_actions: int
    action_scale: float
    clip_actions: float
    joint_names: list[str]
    default_joint_pos: list[float]
    control_dt: float
    max_robots: int
    symmetric_inference: bool = False
    backend: str = "torch"
    server: str = ""
    batching: dict = field(default_factory=dict)  # window_ms, max_batch_robots
    clients: dict = field(default_factory=dict)  # max, ttl_s, active
    stats: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)  # the run's PriorConfig (torch servers; {} otherwise)

    @property
    def observations(self) -> dict[str, list[int]]:
        return {k: list(v.shape) for k, v in self.observation_spec.items()}

    def to_wire(self) -> dict:
        return {"type": INFO_TYPE, "checkpoint": self.checkpoint, "iteration": int(self.iteration),
                "preset": self.preset, "observations": self.observations,
                "observation_spec": {k: v.to_wire() for k, v in self.observation_spec.items()},
                "depth_encoding": "float32 normalised [0, 1] or uint16 mm",
                "depth_range_m": [float(x) for x in self.depth_range_m], "num_actions": int(self.num_actions),
                "action_scale": float(self.action_scale), "clip_actions": float(self.clip_actions),
                "joint_names": list(self.joint_names), "default_joint_pos": [float(x) for x in self.default_joint_pos],
                "control_dt": float(self.control_dt), "max_robots": int(self.max_robots),
                "symmetric_inference": bool(self.symmetric_inference), "backend": self.backend,
                "server": self.server, "batching": self.batching, "clients": self.clients, "stats": self.stats,
                "config": self.config}

    @classmethod
    def from_wire(cls, m: dict) -> PolicyInfo:
        raise_if_error(m)
        if m.get("type") != INFO_TYPE:
            raise ProtocolError(f"message type must be {INFO_TYPE!r}, got {reprlib.repr(m.get('type'))}", field="type",
                                code="type")
        spec_wire = get_field(m, "observation_spec", dict, required=False, default=None)
        if spec_wire is None:  # a server before typed info: shapes only
            spec = {k: ObsSpec(tuple(v)) for k, v in get_field(m, "observations", dict).items()}
        else:
            spec = {k: ObsSpec.from_wire(v, f"observation_spec.{k}") for k, v in spec_wire.items()}
        near, far = get_field(m, "depth_range_m", list)
        return cls(
            checkpoint=str(get_field(m, "checkpoint", str)), iteration=int(get_field(m, "iteration", int)),
            preset=str(get_field(m, "preset", str, required=False, default="")), observation_spec=spec,
            depth_range_m=(float(near), float(far)), num_actions=int(get_field(m, "num_actions", int)),
            action_scale=float(get_field(m, "action_scale", (int, float))),
            clip_actions=float(get_field(m, "clip_actions", (int, float), required=False, default=10.0)),
            joint_names=list(get_field(m, "joint_names", list)),
            default_joint_pos=[float(x) for x in get_field(m, "default_joint_pos", list)],
            control_dt=float(get_field(m, "control_dt", (int, float))), max_robots=int(get_field(m, "max_robots", int)),
            symmetric_inference=bool(get_field(m, "symmetric_inference", bool, required=False, default=False)),
            backend=str(get_field(m, "backend", str, required=False, default="torch")),
            server=str(get_field(m, "server", str, required=False, default="")),
            batching=dict(get_field(m, "batching", dict, required=False, default={})),
            clients=dict(get_field(m, "clients", dict, required=False, default={})),
            stats=dict(get_field(m, "stats", dict, required=False, default={})),
            config=dict(get_field(m, "config", dict, required=False, default={})))


# ----------------------------------------------------------------------------- the client

class PolicyClient:
    """One client of the policy API (one `client_id`, one recurrent state per robot on the server).

    session: an open Zenoh session to use (not closed by close()), or None to open a client session
    to `connect`. timeout_s: per query. reconnect_s: how long a call keeps retrying while no server
    answers (the server restarting, the router gone: then an own session is reopened); 0 fails at once.
    """

    def __init__(self, session=None, connect: str | None = None, timeout_s: float = 5.0,
                 client_id: str | None = None, reconnect_s: float = 10.0, zenoh_config: str | None = None):
        self._own = session is None
        self._connect, self._zenoh_config = connect, zenoh_config
        self.timeout_s = timeout_s
        self.reconnect_s = reconnect_s
        self.session = session or self._open_retrying()
        self.client_id = client_id or uuid.uuid4().hex[:16]
        self.seq = 0  # successful act calls so far
        self.server: str | None = None  # instance id of the server that answered last
        self.reconnects = 0

    def _open(self):
        from prior_common.protocol.session import open_session

        return open_session("client", connect=self._connect, config_file=self._zenoh_config, connect_timeout_s=2.0)

    def _open_retrying(self):
        """A client session, retrying for reconnect_s while the router is not up yet."""
        deadline = time.monotonic() + self.reconnect_s
        while True:
            try:
                return self._open()
            except Exception:  # noqa: BLE001 - zenoh.ZError: nobody listens there (yet)
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.2)

    def _router_gone(self) -> bool:
        try:
            return self.session.is_closed() or not list(self.session.info.routers_zid())
        except Exception:  # noqa: BLE001 - a session in a bad state
            return True

    def _query(self, key: str, message: dict) -> dict:
        payload = pack(message)
        deadline = time.monotonic() + self.reconnect_s
        while True:
            try:
                handler = self.session.get(key, payload=payload, timeout=self.timeout_s)
            except Exception:  # noqa: BLE001 - zenoh.ZError: the session broke with its router; reconnect below
                handler = ()
                time.sleep(0.2)
            for r in handler:  # the first reply (one server answers each query)
                raw = (r.ok if r.ok is not None else r.err).payload.to_bytes()
                if r.ok is None and raw == b"Timeout":  # Zenoh's own reply when the query timed out: no answer
                    break
                return unpack(raw)
            if time.monotonic() >= deadline:
                raise TimeoutError(f"no policy server answered {key} within {self.timeout_s} s"
                                   + (f" (retried for {self.reconnect_s} s)" if self.reconnect_s else ""))
            if self._own and self._router_gone():  # the router went away: a new session once it is back
                try:
                    self.session.close()
                except Exception:  # noqa: BLE001
                    pass
                try:
                    self.session = self._open()
                    self.reconnects += 1
                except Exception:  # noqa: BLE001 - not back yet
                    time.sleep(0.2)
            else:
                time.sleep(0.05)

    def info(self) -> dict:
        """The raw info map (PolicyInfo.from_wire types it: `info_typed`)."""
        return raise_if_error(self._query(keys.POLICY_INFO, {"type": INFO_TYPE}))

    def info_typed(self) -> PolicyInfo:
        return PolicyInfo.from_wire(self._query(keys.POLICY_INFO, {"type": INFO_TYPE}))

    def act_reply(self, obs: dict[str, np.ndarray], reset: np.ndarray | None = None) -> ActReply:
        request = ActRequest(self.client_id, obs, None if reset is None else np.asarray(reset, bool).reshape(-1),
                             self.seq)
        reply = ActReply.from_wire(self._query(keys.POLICY_ACT, request.to_wire()))
        self.seq += 1
        self.server = reply.server
        return reply

    def act(self, obs: dict[str, np.ndarray], reset: np.ndarray | None = None) -> np.ndarray:
        """Actions (n, 12) float32 for this frame; raises StateExpired when the server lost this
        client's state (call again with reset all true), PolicyError for a refused request."""
        return self.act_reply(obs, reset).actions

    def release(self) -> bool:
        """Drop this client's state on the server (its slot frees at once); True if it had one."""
        reply = raise_if_error(self._query(keys.POLICY_ACT, {"type": RELEASE_TYPE, "client_id": self.client_id}))
        self.seq = 0
        return bool(reply.get("released", False))

    def close(self) -> None:
        if self._own:
            self.session.close()
