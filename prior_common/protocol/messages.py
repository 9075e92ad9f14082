"""Message models of the sim-server protocol (see PROTOCOL.md).

Each model has ``to_wire() -> dict`` (pass it to codec.pack) and
``from_wire(message: dict, ...)`` (give it the map codec.unpack returned), which checks every
field and raises ProtocolError naming the field that is wrong.
"""

from __future__ import annotations

import re
import reprlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .codec import (
    DEFAULT_LIMITS,
    DEPTH_ENCODING,
    Limits,
    ProtocolError,
    decode_array,
    encode_array,
    mm_to_normalized_depth,
    normalized_depth_to_mm,
)

NUM_ACTIONS = 12
DEPTH_KEY = "depth"


# ----------------------------------------------------------------------------- field helpers

def expect_type(message: dict, expected: str) -> None:
    got = message.get("type")
    if got != expected:
        raise ProtocolError(f"message type must be {expected!r}, got {reprlib.repr(got)}", field="type", code="type")


def get_field(message: dict, name: str, kinds: type | tuple[type, ...], *, required: bool = True,
              default: Any = None, prefix: str = "") -> Any:
    if name not in message:
        if required:
            raise ProtocolError("missing field", field=prefix + name, code="missing")
        return default
    value = message[name]
    if value is None and not required:
        return default
    ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in _as_tuple(kinds))
    if not ok:
        names = "/".join(k.__name__ for k in _as_tuple(kinds))
        raise ProtocolError(f"must be {names}, got {type(value).__name__}", field=prefix + name, code="type")
    return value


def _as_tuple(kinds: type | tuple[type, ...]) -> tuple[type, ...]:
    return kinds if isinstance(kinds, tuple) else (kinds,)


def get_int(message: dict, name: str, *, minimum: int | None = 0, required: bool = True,
            default: int | None = None, prefix: str = "") -> int | None:
    value = get_field(message, name, int, required=required, default=default, prefix=prefix)
    if value is not None and minimum is not None and value < minimum:
        raise ProtocolError(f"must be >= {minimum}, got {value}", field=prefix + name, code="invalid")
    return value


def get_scalar_map(message: dict, name: str, *, required: bool = False, prefix: str = "") -> dict[str, float]:
    value = get_field(message, name, dict, required=required, default={}, prefix=prefix)
    out = {}
    for k, v in value.items():
        if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ProtocolError("must map str to float", field=f"{prefix}{name}.{k}", code="type")
        out[k] = float(v)
    return out


_INSTANCE = re.compile(r"[A-Za-z0-9_.\-]{1,64}")


def get_instance(message: dict) -> str:
    """The optional `instance` of a sim server's reply: 1-64 chars of [A-Za-z0-9_.-], "" when absent."""
    value = get_field(message, "instance", str, required=False, default="")
    if value and not _INSTANCE.fullmatch(value):
        raise ProtocolError(f"must be 1-64 characters of [A-Za-z0-9_.-], got {value[:80]!r}", field="instance",
                            code="invalid")
    return value


def require_finite(array: np.ndarray, field_name: str) -> None:
    finite = np.isfinite(array)
    if not finite.all():
        bad = np.argwhere(~finite)[0].tolist()
        raise ProtocolError(f"contains NaN or Inf (first at index {tuple(bad)})", field=field_name,
                            code="non_finite")


# ----------------------------------------------------------------------------- observations

@dataclass(frozen=True)
class ObsField:
    """One observation key: per-env shape, the env's dtype and the dtype on the wire."""

    shape: tuple[int, ...]
    dtype: str = "float32"
    wire_dtype: str = "float32"

    def to_wire(self) -> dict:
        return {"shape": list(self.shape), "dtype": self.dtype, "wire_dtype": self.wire_dtype}

    @classmethod
    def from_wire(cls, m: Any, prefix: str) -> ObsField:
        if not isinstance(m, dict):
            raise ProtocolError("must be a map", field=prefix, code="type")
        shape = get_field(m, "shape", list, prefix=prefix + ".")
        if not all(type(d) is int and d >= 0 for d in shape):
            raise ProtocolError("must be a list of non-negative ints", field=prefix + ".shape", code="shape")
        return cls(tuple(shape), get_field(m, "dtype", str, prefix=prefix + "."),
                   get_field(m, "wire_dtype", str, prefix=prefix + "."))


@dataclass(frozen=True)
class DepthRange:
    """How depth is sent: uint16 mm of metric depth; near/far map it back to [0, 1]."""

    near_m: float
    far_m: float
    encoding: str = DEPTH_ENCODING

    def to_wire(self) -> dict:
        return {"encoding": self.encoding, "near_m": float(self.near_m), "far_m": float(self.far_m)}

    @classmethod
    def from_wire(cls, m: Any, prefix: str = "depth") -> DepthRange:
        if not isinstance(m, dict):
            raise ProtocolError("must be a map", field=prefix, code="type")
        encoding = get_field(m, "encoding", str, prefix=prefix + ".")
        if encoding != DEPTH_ENCODING:
            raise ProtocolError(f"unsupported depth encoding {encoding!r}", field=prefix + ".encoding")
        near = float(get_field(m, "near_m", (int, float), prefix=prefix + "."))
        far = float(get_field(m, "far_m", (int, float), prefix=prefix + "."))
        if not (0 <= near < far):
            raise ProtocolError(f"need 0 <= near_m < far_m, got {near}, {far}", field=prefix)
        return cls(near, far, encoding)


def encode_observations(obs: dict[str, np.ndarray], depth: DepthRange | None) -> dict[str, dict]:
    """Env observations -> wire arrays: depth as uint16 mm, everything else float32."""
    out = {}
    for name, value in obs.items():
        if name == DEPTH_KEY and depth is not None:
            out[name] = encode_array(normalized_depth_to_mm(value, depth.near_m, depth.far_m))
        else:
            out[name] = encode_array(np.asarray(value, dtype=np.float32))
    return out


def decode_observations(wire: Any, spec: dict[str, ObsField], num_envs: int, depth: DepthRange | None,
                        *, limits: Limits = DEFAULT_LIMITS, prefix: str = "obs") -> dict[str, np.ndarray]:
    """Wire arrays -> float32 observations (depth back in the env's [0, 1]), checked against spec."""
    if not isinstance(wire, dict):
        raise ProtocolError("must be a map of arrays", field=prefix, code="type")
    if wire.keys() != spec.keys():
        raise ProtocolError(f"keys {sorted(map(str, wire))} differ from the observation spec {sorted(spec)}",
                            field=prefix, code="invalid")
    out = {}
    for name, f in spec.items():
        array = decode_array(wire[name], f"{prefix}.{name}", dtype=f.wire_dtype, shape=(num_envs, *f.shape),
                             limits=limits)
        if name == DEPTH_KEY and f.wire_dtype == "uint16":
            if depth is None:
                raise ProtocolError("uint16 depth needs the depth range from info", field=f"{prefix}.{name}")
            out[name] = mm_to_normalized_depth(array, depth.near_m, depth.far_m)
        else:
            out[name] = array.astype(np.float32, copy=False)
    return out


def wire_observation_spec(env_spec: dict[str, tuple[tuple[int, ...], Any]], depth: DepthRange | None
                          ) -> dict[str, ObsField]:
    """The env's observation_spec (name -> (shape, dtype)) -> the spec announced in info."""
    out = {}
    for name, (shape, dtype) in env_spec.items():
        wire = "uint16" if name == DEPTH_KEY and depth is not None else "float32"
        out[name] = ObsField(tuple(int(d) for d in shape), np.dtype(dtype).name, wire)
    return out


# ----------------------------------------------------------------------------- requests

@dataclass
class StepRequest:
    """Apply ``actions`` as step number ``step`` (0 for the first step after a reset)."""

    step: int
    actions: np.ndarray  # (N, 12) float32, finite

    def to_wire(self) -> dict:
        return {"type": "step", "step": int(self.step), "actions": encode_array(np.asarray(self.actions, np.float32))}

    @classmethod
    def from_wire(cls, m: dict, *, num_envs: int | None = None, num_actions: int = NUM_ACTIONS,
                  limits: Limits = DEFAULT_LIMITS) -> StepRequest:
        expect_type(m, "step")
        step = get_int(m, "step")
        actions = decode_array(get_field(m, "actions", dict), "actions", dtype="float32",
                               shape=(num_envs, num_actions), limits=limits)
        require_finite(actions, "actions")
        return cls(step, actions)


@dataclass
class ResetRequest:
    """Reset every env of the server; the next step is number 0. `stagger`: each env's episode clock starts at a
    random point of an episode (LocomotionEnv.reset), so that the envs' episodes do not end together."""

    seed: int | None = None
    stagger: bool = False

    def to_wire(self) -> dict:
        return {"type": "reset", "seed": self.seed, "stagger": self.stagger}

    @classmethod
    def from_wire(cls, m: dict) -> ResetRequest:
        expect_type(m, "reset")
        return cls(get_int(m, "seed", required=False), get_field(m, "stagger", bool, required=False, default=False))


@dataclass
class InfoRequest:
    """Ask for the server description. An empty query payload means the same."""

    def to_wire(self) -> dict:
        return {"type": "info"}

    @classmethod
    def from_wire(cls, m: dict) -> InfoRequest:
        expect_type(m, "info")
        return cls()


@dataclass
class SelectRequest:
    """A viewer's ask (a put on ``prior/sim/<id>/select``): stream env `selected` (its depth and height
    scan; it joins the watched envs) from now on. No reply; a bad one is logged and ignored."""

    selected: int

    def to_wire(self) -> dict:
        return {"type": "select", "selected": int(self.selected)}

    @classmethod
    def from_wire(cls, m: dict, *, num_envs: int | None = None) -> SelectRequest:
        expect_type(m, "select")
        selected = get_int(m, "selected")
        if num_envs is not None and selected >= num_envs:
            raise ProtocolError(f"env {selected} does not exist: the server has {num_envs} envs (0-{num_envs - 1})",
                                field="selected", code="invalid")
        return cls(selected)


# ----------------------------------------------------------------------------- replies

@dataclass
class StepReply:
    server_id: str
    step: int  # the counter of the step just done
    obs: dict[str, np.ndarray]  # after auto-reset of done envs
    reward: np.ndarray  # (N,) float32
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    log: dict[str, float] = field(default_factory=dict)
    sim_s: float = 0.0  # seconds the server spent in env.step
    instance: str = ""  # the answering server process (InfoReply.instance); "" from a server that sends none

    def to_wire(self, depth: DepthRange | None) -> dict:
        return {
            "type": "step_reply", "server_id": self.server_id, "instance": self.instance, "step": int(self.step),
            "obs": encode_observations(self.obs, depth),
            "reward": encode_array(np.asarray(self.reward, np.float32)),
            "terminated": encode_array(np.asarray(self.terminated, bool)),
            "truncated": encode_array(np.asarray(self.truncated, bool)),
            "log": {k: float(v) for k, v in self.log.items()}, "sim_s": float(self.sim_s),
        }

    @classmethod
    def from_wire(cls, m: dict, *, spec: dict[str, ObsField], num_envs: int, depth: DepthRange | None,
                  limits: Limits = DEFAULT_LIMITS) -> StepReply:
        expect_type(m, "step_reply")
        n = (num_envs,)
        return cls(
            server_id=get_field(m, "server_id", str), step=get_int(m, "step"),
            obs=decode_observations(m.get("obs"), spec, num_envs, depth, limits=limits),
            reward=decode_array(m.get("reward"), "reward", dtype="float32", shape=n, limits=limits),
            terminated=decode_array(m.get("terminated"), "terminated", dtype="bool", shape=n, limits=limits),
            truncated=decode_array(m.get("truncated"), "truncated", dtype="bool", shape=n, limits=limits),
            log=get_scalar_map(m, "log"), sim_s=float(get_field(m, "sim_s", (int, float), required=False, default=0.0)),
            instance=get_instance(m),
        )


@dataclass
class ResetReply:
    server_id: str
    next_step: int  # always 0: the counter the next StepRequest must carry
    obs: dict[str, np.ndarray]
    instance: str = ""  # the answering server process (InfoReply.instance)

    def to_wire(self, depth: DepthRange | None) -> dict:
        return {"type": "reset_reply", "server_id": self.server_id, "instance": self.instance,
                "next_step": int(self.next_step), "obs": encode_observations(self.obs, depth)}

    @classmethod
    def from_wire(cls, m: dict, *, spec: dict[str, ObsField], num_envs: int, depth: DepthRange | None,
                  limits: Limits = DEFAULT_LIMITS) -> ResetReply:
        expect_type(m, "reset_reply")
        return cls(get_field(m, "server_id", str), get_int(m, "next_step"),
                   decode_observations(m.get("obs"), spec, num_envs, depth, limits=limits), get_instance(m))


@dataclass
class InfoReply:
    server_id: str
    num_envs: int
    num_actions: int
    observation_spec: dict[str, ObsField]
    depth: DepthRange | None  # None when the env has no depth observation
    max_episode_length: int  # control steps
    control_dt: float  # seconds per control step
    next_step: int | None  # counter the next step must carry; None before the first reset
    preset: str = ""
    max_request_bytes: int = 0
    episode_rate_hz: float = 30.0
    config: dict = field(default_factory=dict)  # free-form config summary
    terrain: dict = field(default_factory=dict)  # TerrainGrid description, see PROTOCOL.md
    selected: int = 0  # the env whose depth and height scan the episode stream carries now
    instance: str = ""  # this server process (new at every start): a restart with the same id is a new server

    def to_wire(self) -> dict:
        return {
            "type": "info_reply", "selected": int(self.selected), "server_id": self.server_id,
            "instance": self.instance, "num_envs": self.num_envs,
            "num_actions": self.num_actions,
            "observation_spec": {k: f.to_wire() for k, f in self.observation_spec.items()},
            "depth": self.depth.to_wire() if self.depth else None,
            "max_episode_length": int(self.max_episode_length), "control_dt": float(self.control_dt),
            "next_step": self.next_step, "preset": self.preset, "max_request_bytes": int(self.max_request_bytes),
            "episode_rate_hz": float(self.episode_rate_hz), "config": self.config, "terrain": self.terrain,
        }

    @classmethod
    def from_wire(cls, m: dict) -> InfoReply:
        expect_type(m, "info_reply")
        spec_wire = get_field(m, "observation_spec", dict)
        spec = {k: ObsField.from_wire(v, f"observation_spec.{k}") for k, v in spec_wire.items()}
        depth_wire = m.get("depth")
        return cls(
            server_id=get_field(m, "server_id", str), num_envs=get_int(m, "num_envs", minimum=1),
            num_actions=get_int(m, "num_actions", minimum=1), observation_spec=spec,
            depth=DepthRange.from_wire(depth_wire) if depth_wire is not None else None,
            max_episode_length=get_int(m, "max_episode_length", minimum=1),
            control_dt=float(get_field(m, "control_dt", (int, float))),
            next_step=get_int(m, "next_step", required=False),
            preset=get_field(m, "preset", str, required=False, default=""),
            max_request_bytes=get_int(m, "max_request_bytes", required=False, default=0),
            episode_rate_hz=float(get_field(m, "episode_rate_hz", (int, float), required=False, default=30.0)),
            config=get_field(m, "config", dict, required=False, default={}),
            terrain=get_field(m, "terrain", dict, required=False, default={}),
            selected=get_int(m, "selected", required=False, default=0, minimum=0),
            instance=get_instance(m),
        )


@dataclass
class ErrorReply:
    """Sent with Query.reply_err. ``code`` names the kind of problem, ``field`` the field."""

    code: str
    message: str
    field: str | None = None
    expected_step: int | None = None  # with code "step_counter"

    def to_wire(self) -> dict:
        error = {"code": self.code, "message": self.message, "field": self.field}
        if self.expected_step is not None:
            error["expected_step"] = int(self.expected_step)
        return {"type": "error", "error": error}

    @classmethod
    def from_exception(cls, e: ProtocolError) -> ErrorReply:
        return cls(e.code, e.reason, e.field)

    @classmethod
    def from_wire(cls, m: dict) -> ErrorReply:
        expect_type(m, "error")
        error = get_field(m, "error", dict)
        return cls(get_field(error, "code", str, prefix="error."), get_field(error, "message", str, prefix="error."),
                   get_field(error, "field", str, required=False, prefix="error."),
                   get_int(error, "expected_step", required=False, prefix="error."))

    def __str__(self) -> str:
        where = f" (field {self.field})" if self.field else ""
        return f"[{self.code}]{where} {self.message}"


# ----------------------------------------------------------------------------- viewer stream

EPISODE_PER_ENV_FIELDS = {  # name -> (trailing shape, wire dtype); leading dim is n watched envs
    "env_ids": ((), "int32"), "tile": ((2,), "int32"), "command": ((3,), "float32"),
    "base_lin_vel": ((3,), "float32"), "phase": ((), "float32"), "episode_return": ((), "float32"),
}


@dataclass
class EpisodeFrame:
    """One frame of the viewer stream ``prior/episodes/<server_id>``."""

    server_id: str
    step: int
    sim_time: float
    env_ids: np.ndarray  # (n,) int32
    qpos: np.ndarray  # (n, nq) float32
    tile: np.ndarray | None = None  # (n, 2) int32 (row, col)
    command: np.ndarray | None = None  # (n, 3) float32
    base_lin_vel: np.ndarray | None = None  # (n, 3) float32
    phase: np.ndarray | None = None  # (n,) float32
    episode_return: np.ndarray | None = None  # (n,) float32
    reward_terms: dict[str, float] = field(default_factory=dict)
    selected: int = 0
    depth: np.ndarray | None = None  # (H, W) uint16 mm of the selected env
    height_scan: np.ndarray | None = None  # (17, 11) float32 of the selected env
    extra: dict = field(default_factory=dict)  # anything else the env adds (msgpack-able)

    def to_wire(self) -> dict:
        m = {"type": "episode_frame", **self.extra, "server_id": self.server_id, "step": int(self.step),
             "sim_time": float(self.sim_time), "env_ids": encode_array(np.asarray(self.env_ids, np.int32)),
             "qpos": encode_array(np.asarray(self.qpos, np.float32)),
             "reward_terms": {k: float(v) for k, v in self.reward_terms.items()}, "selected": int(self.selected)}
        for name, (_, dtype) in EPISODE_PER_ENV_FIELDS.items():
            value = getattr(self, name)
            if value is not None and name != "env_ids":
                m[name] = encode_array(np.asarray(value, dtype))
        if self.depth is not None:
            m["depth"] = encode_array(np.asarray(self.depth, np.uint16))
        if self.height_scan is not None:
            m["height_scan"] = encode_array(np.asarray(self.height_scan, np.float32))
        return m

    @classmethod
    def from_wire(cls, m: dict, *, limits: Limits = DEFAULT_LIMITS) -> EpisodeFrame:
        expect_type(m, "episode_frame")
        env_ids = decode_array(m.get("env_ids"), "env_ids", dtype=("int32", "int64"), shape=(None,), limits=limits)
        n = env_ids.shape[0]
        kwargs: dict[str, Any] = {}
        for name, (trailing, dtype) in EPISODE_PER_ENV_FIELDS.items():
            if name != "env_ids" and m.get(name) is not None:
                kwargs[name] = decode_array(m[name], name, dtype=(dtype, "float64", "int64"), shape=(n, *trailing),
                                            limits=limits)
        if m.get("depth") is not None:
            kwargs["depth"] = decode_array(m["depth"], "depth", dtype="uint16", shape=(None, None), limits=limits)
        if m.get("height_scan") is not None:
            kwargs["height_scan"] = decode_array(m["height_scan"], "height_scan", dtype="float32",
                                                 shape=(None, None), limits=limits)
        known = {"v", "type", "server_id", "step", "sim_time", "env_ids", "qpos", "reward_terms", "selected",
                 "depth", "height_scan", *EPISODE_PER_ENV_FIELDS}
        return cls(
            server_id=get_field(m, "server_id", str), step=get_int(m, "step"),
            sim_time=float(get_field(m, "sim_time", (int, float))), env_ids=env_ids,
            qpos=decode_array(m.get("qpos"), "qpos", dtype="float32", shape=(n, None), limits=limits),
            reward_terms=get_scalar_map(m, "reward_terms"),
            selected=get_int(m, "selected", required=False, default=0),
            extra={k: v for k, v in m.items() if k not in known}, **kwargs)


# ----------------------------------------------------------------------------- learner streams

@dataclass
class ServerShare:
    """A sim server's part of the learner's env: its id and how many envs it contributes."""

    server_id: str
    num_envs: int


@dataclass
class LearnerStatus:
    """``prior/learner/status``, once per iteration (or play report): what a viewer's status panel shows."""

    iteration: int
    num_envs: int
    steps_per_s: float
    mode: str = "train"  # "train" or "play"
    mean_reward: float = 0.0
    mean_episode_length: float = 0.0
    terrain_level: float = 0.0
    terrain_levels: dict[str, float] = field(default_factory=dict)  # terrain type -> mean level
    collection_s: float = 0.0
    update_s: float = 0.0
    losses: dict[str, float] = field(default_factory=dict)
    servers: list[ServerShare] = field(default_factory=list)

    def to_wire(self) -> dict:
        return {"type": "learner_status", "mode": self.mode, "iteration": int(self.iteration),
                "num_envs": int(self.num_envs), "steps_per_s": float(self.steps_per_s),
                "mean_reward": float(self.mean_reward), "mean_episode_length": float(self.mean_episode_length),
                "terrain_level": float(self.terrain_level),
                "terrain_levels": {k: float(v) for k, v in self.terrain_levels.items()},
                "collection_s": float(self.collection_s), "update_s": float(self.update_s),
                "losses": {k: float(v) for k, v in self.losses.items()},
                "servers": [{"id": s.server_id, "envs": int(s.num_envs)} for s in self.servers]}

    @classmethod
    def from_wire(cls, m: dict) -> LearnerStatus:
        expect_type(m, "learner_status")
        mode = get_field(m, "mode", str, required=False, default="train")
        if mode not in ("train", "play"):
            raise ProtocolError(f"must be 'train' or 'play', got {mode!r}", field="mode", code="invalid")
        servers = []
        for i, s in enumerate(get_field(m, "servers", list, required=False, default=[])):
            if not isinstance(s, dict):
                raise ProtocolError("must be a map", field=f"servers[{i}]", code="type")
            servers.append(ServerShare(get_field(s, "id", str, prefix=f"servers[{i}]."),
                                       get_int(s, "envs", prefix=f"servers[{i}].")))

        def number(name: str) -> float:
            return float(get_field(m, name, (int, float), required=False, default=0.0))

        return cls(iteration=get_int(m, "iteration"), num_envs=get_int(m, "num_envs"),
                   steps_per_s=number("steps_per_s"), mode=mode, mean_reward=number("mean_reward"),
                   mean_episode_length=number("mean_episode_length"), terrain_level=number("terrain_level"),
                   terrain_levels=get_scalar_map(m, "terrain_levels"), collection_s=number("collection_s"),
                   update_s=number("update_s"), losses=get_scalar_map(m, "losses"), servers=servers)


@dataclass
class LearnerEstimates:
    """``prior/learner/estimates/<server_id>``: the estimator's outputs for the envs a server streams
    (server-side env ids): m̂ (n, 17, 11) in the height scan's units, v̂ (n, 3) m/s, base frame."""

    server_id: str
    env_ids: np.ndarray  # (n,) int32
    height_scan_hat: np.ndarray | None = None  # (n, rows, cols) float32; None without height estimation
    base_lin_vel_hat: np.ndarray | None = None  # (n, 3) float32

    def to_wire(self) -> dict:
        m: dict[str, Any] = {"type": "learner_estimates", "server_id": self.server_id,
                             "env_ids": encode_array(np.asarray(self.env_ids, np.int32))}
        if self.height_scan_hat is not None:
            m["height_scan_hat"] = encode_array(np.asarray(self.height_scan_hat, np.float32))
        if self.base_lin_vel_hat is not None:
            m["base_lin_vel_hat"] = encode_array(np.asarray(self.base_lin_vel_hat, np.float32))
        return m

    @classmethod
    def from_wire(cls, m: dict, *, limits: Limits = DEFAULT_LIMITS) -> LearnerEstimates:
        expect_type(m, "learner_estimates")
        env_ids = decode_array(m.get("env_ids"), "env_ids", dtype=("int32", "int64"), shape=(None,), limits=limits)
        n = env_ids.shape[0]
        out = cls(get_field(m, "server_id", str), env_ids)
        if m.get("height_scan_hat") is not None:
            out.height_scan_hat = decode_array(m["height_scan_hat"], "height_scan_hat", dtype="float32",
                                               shape=(n, None, None), limits=limits)
        if m.get("base_lin_vel_hat") is not None:
            out.base_lin_vel_hat = decode_array(m["base_lin_vel_hat"], "base_lin_vel_hat", dtype="float32",
                                                shape=(n, 3), limits=limits)
        return out

    def row(self, env: int, name: str) -> np.ndarray | None:
        """`name`'s row for server-side env `env`, or None when it is not among env_ids or absent."""
        value = getattr(self, name)
        ids = [int(i) for i in np.asarray(self.env_ids).reshape(-1)]
        return None if value is None or env not in ids else np.asarray(value)[ids.index(env)]
