"""Hostile PRIOR messages from a seeded generator (no hypothesis, no atheris): valid templates of every
message a process receives, mutated at the structure level (fields dropped, wrong types, unknown
versions, bad array maps: dtypes, huge / negative / too many dims, short or long data, NaN / Inf, non-string
keys, ext types, deep nesting, caps ± 1) and at the byte level (truncated, bit flips, trailing bytes,
garbage, headers that declare huge sizes), plus replayed and future counters.

    gen = Hostile(seed=0)
    payload, label = gen.message("sim_step", template)     # bytes, the mutation's name ("array.shape.huge", ...)

`accepts(target, payload, ...)` says what the receiving process should do with a payload, from the same
validators it runs (prior_common.protocol.messages, prior_common.client): True (a valid request: it is
answered normally or, for a stream, used), False (refused). A validator that raises anything but
ProtocolError is reported (`ValidatorCrash`): the receiving process would see the same exception.
"""

from __future__ import annotations

import copy
import functools
import itertools
import math
import random
from dataclasses import dataclass
from typing import Any, Callable

import msgpack

from prior_common.protocol.codec import DEFAULT_LIMITS, Limits, ProtocolError, unpack

SIM_REQUEST_BYTES = 4 * 1024 * 1024  # the sim server's default --max-request-bytes
SIM_LIMITS = Limits(max_message_bytes=SIM_REQUEST_BYTES, max_array_bytes=SIM_REQUEST_BYTES)

QUERY_TARGETS = ("sim_info", "sim_reset", "sim_step", "policy_act", "policy_info")
PUT_TARGETS = ("sim_select", "learner_status", "learner_estimates", "episodes")
TARGETS = QUERY_TARGETS + PUT_TARGETS

_DEEP = "\x00deep\x00"  # a placeholder whose packed bytes are replaced by a nesting msgpack cannot pack
_NAN, _INF = float("nan"), float("inf")
INTS = (0, -1, 1, 7, 255, 65536, 2**31 - 1, 2**31, -2**31 - 1, 2**53 + 1, 2**63 - 1, -2**63, 2**64 - 1, 10**12)
FLOATS = (_NAN, _INF, -_INF, -0.0, 0.5, 1e308, -1e308, 5e-324, 3.5e38, 1e-45)
STRS = ("", "x", "\x00", "é" * 9, "💥🤖", "a" * 65, "../../etc/passwd", "prior/**", "$*?#", "%s%n", "\ud800".encode(
    "utf-8", "surrogatepass").decode("utf-8", "replace"), " ", "None", "null", "NaN")
VERSIONS = (0, 2, -1, 255, 2**64 - 1, "1", 1.0, True, None, [1], {"v": 1}, b"\x01", 1.5, _NAN)
DTYPES = ("float64", "float16", "int32", "uint8", "bool", "int64", "uint16", "float128", "complex64", "<f4", ">f4",
          "object", "", "Float32", "float32 ", "S4", "V4", 5, None, ["float32"], b"float32", 4.0)


class ValidatorCrash(Exception):
    """A validator raised something other than ProtocolError on a payload (a bug in the receiver)."""

    def __init__(self, target: str, error: BaseException):
        super().__init__(f"{target}: {type(error).__name__}: {error}"[:300])
        self.target, self.error = target, error


@dataclass
class Mutation:
    label: str
    apply: Callable[[Any, random.Random], Any]


def _paths(obj: Any, prefix: tuple = (), depth: int = 0) -> list[tuple]:
    """Every path (tuple of keys / indices) into the dicts and lists of obj, up to depth 5."""
    out = []
    if depth > 5:
        return out
    if isinstance(obj, dict):
        for k, v in itertools.islice(obj.items(), 24):  # a mutation may have made a huge one
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,), depth + 1)
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:4]):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,), depth + 1)
    return out


def _array_paths(obj: Any) -> list[tuple]:
    """Paths to the array maps ({dtype, shape, data}) of a message."""
    out = []
    for p in _paths(obj):
        v = _get(obj, p)
        if isinstance(v, dict) and {"dtype", "shape", "data"} <= set(v):
            out.append(p)
    return out


def _get(obj: Any, path: tuple) -> Any:
    for k in path:
        obj = obj[k]
    return obj


def _set(obj: Any, path: tuple, value: Any) -> None:
    _get(obj, path[:-1])[path[-1]] = value


def _delete(obj: Any, path: tuple) -> None:
    parent = _get(obj, path[:-1])
    if isinstance(parent, dict):
        parent.pop(path[-1], None)
    else:
        del parent[path[-1]]


def _deep_bytes(depth: int, rng: random.Random) -> bytes:
    """A msgpack value nested `depth` levels (arrays of one, or maps of one), which packb refuses beyond ~1000."""
    if rng.random() < 0.5:
        return b"\x91" * depth + b"\xc0"
    return b"\x81\xa1k" * depth + b"\xc0"


@functools.lru_cache(maxsize=4)
def _big_map(n: int) -> dict:
    return {str(i): 0 for i in range(n)}


def pack_raw(obj: Any, deep: bytes | None = None) -> bytes:
    data = msgpack.packb(obj, use_bin_type=True, strict_types=False)
    if deep is not None:
        data = data.replace(msgpack.packb(_DEEP), deep, 1)
    return data


class Hostile:
    """Seeded generator of hostile payloads (see the module docstring)."""

    def __init__(self, seed: int = 0):
        self.rng = random.Random(seed)
        self.labels: dict[str, int] = {}

    # ---- values --------------------------------------------------------------------------------------
    def value(self, depth: int = 0) -> Any:
        r = self.rng
        kind = r.random()
        if kind < 0.25:
            return r.choice(INTS)
        if kind < 0.45:
            return r.choice(FLOATS)
        if kind < 0.6:
            return r.choice(STRS)
        if kind < 0.65:
            return r.choice((b"", b"\x00" * 13, bytes(r.getrandbits(8) for _ in range(r.randint(1, 64)))))
        if kind < 0.7:
            return r.choice((None, True, False))
        if kind < 0.75:
            return msgpack.ExtType(r.randint(0, 127), b"\x01" * r.randint(0, 9))
        if kind < 0.78:
            return msgpack.Timestamp(r.randint(0, 2**32 - 1), 0)
        if kind < 0.82:
            return {"dtype": "float32", "shape": [1], "data": b"\x00\x00\x80\x7f"}  # an array (of +Inf) out of place
        if depth > 2:
            return None
        if kind < 0.91:
            return [self.value(depth + 1) for _ in range(r.randint(0, 5))]
        return {r.choice(("a", "type", "v", "data", "shape", "")): self.value(depth + 1) for _ in range(r.randint(0, 4))}

    # ---- mutations -------------------------------------------------------------------------------------
    def _struct(self, m: dict) -> tuple[dict, bytes | None, str]:
        """One structural mutation of the message map `m` (changed in place); (m, deep bytes or None, label)."""
        r = self.rng
        paths = _paths(m)
        arrays = _array_paths(m)
        kind = r.random()
        if kind < 0.10 and paths:
            _delete(m, r.choice(paths))
            return m, None, "field.drop"
        if kind < 0.28 and paths:
            _set(m, r.choice(paths), self.value())
            return m, None, "field.wrong_type"
        if kind < 0.36:
            if r.random() < 0.2:
                m.pop("v", None)
                return m, None, "version.missing"
            m["v"] = r.choice(VERSIONS)
            return m, None, "version.unknown"
        if kind < 0.42:
            m["type"] = r.choice(("step", "reset", "info", "select", "policy_act", "policy_release", "policy_info",
                                  "learner_status", "learner_estimates", "episode_frame", "error", "step_reply", "",
                                  None, 1, ["step"], "STEP"))
            return m, None, "type.other"
        if kind < 0.47:
            for _ in range(r.randint(1, 40)):
                m[r.choice(("extra", "x" * r.randint(1, 200), "__class__", "eval", "v2", "\x00"))] = self.value()
            return m, None, "field.unknown_extra"
        if kind < 0.72 and arrays:
            return m, None, self._array(_get(m, r.choice(arrays)))
        if kind < 0.78 and paths:
            depth = r.choice((50, 500, 900, 990, 1000, 1010, 1020, 1023, 1024, 1030, 5000))
            _set(m, r.choice(paths), _DEEP)
            return m, _deep_bytes(depth, r), f"nesting.depth_{depth}"
        if kind < 0.80:
            depth = r.choice((990, 1000, 1010, 1020))
            m["type"] = _DEEP
            return m, _deep_bytes(depth, r), f"nesting.type_depth_{depth}"
        if kind < 0.87 and paths:
            path = r.choice(paths)
            _set(m, path, r.choice(INTS + FLOATS))
            return m, None, "number.boundary"
        if kind < 0.92 and paths:
            path = r.choice(paths)
            parent = _get(m, path[:-1])
            if isinstance(parent, dict):
                parent[r.choice((1, -1, 2**64 - 1, 1.5, True, None, b"type"))] = self.value()
                return m, None, "keys.non_string"
        if kind < 0.93 and paths:
            n = r.choice((65536, 65537))
            _set(m, r.choice(paths), [None] * n if r.random() < 0.5 else dict(_big_map(n)))
            return m, None, f"container.entries_{n}"
        if kind < 0.94 and paths:
            n = r.choice((1 << 20, (1 << 20) + 1))
            _set(m, r.choice(paths), "s" * n)
            return m, None, f"string.len_{n}"
        if paths:
            _set(m, r.choice(paths), r.choice((msgpack.ExtType(r.randint(0, 127), b"x" * r.randint(0, 20)),
                                               msgpack.Timestamp(0, 0))))
            return m, None, "ext_type"
        return m, None, "identity"

    def _array(self, a: dict) -> str:
        """Corrupt one array map in place; its label."""
        r = self.rng
        dims = a.get("shape")
        if not (isinstance(dims, list) and all(type(d) is int for d in dims)):
            dims = [1]
        kind = r.random()
        if kind < 0.14:
            a["dtype"] = r.choice(DTYPES)
            return "array.dtype"
        if kind < 0.24:
            a["shape"] = r.choice(([2**62, 12], [2**40] * 3, [2**64 - 1], [2**31, 2**31], [10**9, 12],
                                   [2**63 - 1, 0], [0, 2**63 - 1]))
            return "array.shape.huge"
        if kind < 0.31:
            a["shape"] = [-1, *dims[1:]] if dims else [-1]
            if r.random() < 0.5:
                a["shape"] = [(-d if i == len(dims) - 1 else d) for i, d in enumerate(dims)] or [-5]
            return "array.shape.negative"
        if kind < 0.37:
            a["shape"] = [1] * r.choice((7, 8, 32, 100))
            return "array.shape.too_many_dims"
        if kind < 0.45:
            a["shape"] = r.choice(([float(d) for d in dims], [True] + dims[1:], [str(d) for d in dims], None,
                                   "x".join(map(str, dims)), {"0": 1}, dims[::-1], dims + [1], dims[:-1], [],
                                   [d + 1 for d in dims], [0] + dims[1:]))
            return "array.shape.wrong"
        data = a.get("data") if isinstance(a.get("data"), bytes) else b""
        if kind < 0.55:
            cut = r.randint(0, max(len(data) - 1, 0))
            a["data"] = data[:cut] if r.random() < 0.6 else data + b"\x00" * r.randint(1, 64)
            return "array.data.length"
        if kind < 0.62:
            a["data"] = r.choice((None, "data", list(data[:8]), 0, {}, bytearray(data).hex()))
            return "array.data.type"
        dtype = a.get("dtype") if isinstance(a.get("dtype"), str) else ""
        itemsize = {"float32": 4, "float16": 2, "float64": 8}.get(dtype, 0)
        if kind < 0.76 and itemsize and data and len(data) % itemsize == 0:
            import numpy as np

            dt = np.dtype({"float32": "<f4", "float16": "<f2", "float64": "<f8"}[dtype])
            values = np.frombuffer(data, dt).copy()
            special = r.choice((np.nan, np.inf, -np.inf, 3.4e38 if dt.itemsize == 4 else 6e4, -3.4e38, 1e-45))
            idx = r.randrange(values.size)
            if r.random() < 0.3:
                values[:] = special
            else:
                values[idx] = special
            a["data"] = values.tobytes()
            return "array.values.non_finite" if not math.isfinite(float(special)) else "array.values.extreme"
        if kind < 0.8 and a.get("dtype") == "bool" and data:
            a["data"] = bytes(r.choice((2, 255, 0x80)) if i == 0 else b for i, b in enumerate(data))
            return "array.bool_bytes"
        if kind < 0.88:
            a[r.choice(("extra", "order", "strides", "DTYPE"))] = self.value()
            return "array.extra_key"
        if kind < 0.94:
            a.pop(r.choice(("dtype", "shape", "data")), None)
            return "array.missing_key"
        a["dtype"], a["shape"] = "uint8", [len(data)]
        return "array.reinterpreted"

    def _bytes(self, data: bytes) -> tuple[bytes, str]:
        r = self.rng
        kind = r.random()
        if kind < 0.3 and data:
            return data[:r.randrange(len(data))], "bytes.truncated"
        if kind < 0.55 and data:
            b = bytearray(data)
            for _ in range(r.randint(1, 8)):
                b[r.randrange(len(b))] ^= 1 << r.randrange(8)
            return bytes(b), "bytes.bitflip"
        if kind < 0.65:
            return data + bytes(r.getrandbits(8) for _ in range(r.randint(1, 16))), "bytes.trailing"
        if kind < 0.75:
            return bytes(r.getrandbits(8) for _ in range(r.choice((0, 1, 2, 7, 64, 4096)))), "bytes.garbage"
        if kind < 0.85:
            return r.choice((msgpack.packb([1, 2]), msgpack.packb(1), msgpack.packb("step"), msgpack.packb(None),
                             msgpack.packb(b"\x81\xa1v\x01"), msgpack.packb(True), b"\x90", b"\x80")), "bytes.not_a_map"
        # headers that declare far more than follows: bin32 / str32 / array32 / map32 of 4 G, ext32
        head = r.choice((b"\xc6\xff\xff\xff\xff", b"\xdb\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff",
                         b"\xdf\xff\xff\xff\xff", b"\xc9\xff\xff\xff\xff\x01", b"\xc5\xff\xff", b"\xdc\xff\xff"))
        if r.random() < 0.5:  # inside a map with a valid version
            return b"\x82\xa1v\x01\xa4data" + head + b"\x00" * r.randint(0, 32), "bytes.declared_size"
        return head + b"\x00" * r.randint(0, 32), "bytes.declared_size"

    def big(self, m: dict, size: int) -> tuple[bytes, str]:
        """The message with a bin field that brings it to about `size` bytes."""
        m = dict(m)
        base = len(pack_raw(m))
        m["padding"] = b"\x00" * max(0, size - base - 16)
        return pack_raw(m), f"size.{size}"

    def message(self, target: str, template: dict, *, caps: tuple[int, ...] = ()) -> tuple[bytes, str]:
        """One hostile payload for `target` made from `template` (a valid message map, left unchanged)."""
        r = self.rng
        kind = r.random()
        m = copy.deepcopy(template)
        if kind < 0.003 and caps:  # at and around the receiver's size caps
            cap = r.choice(caps)
            data, label = self.big(m, cap + r.choice((-64, 1, 64)))
        elif kind < 0.008:
            data, label = self.big(m, r.choice((64 << 10, 1 << 20)))
        elif kind < 0.72:
            deep = None
            labels = []
            for _ in range(r.choice((1, 1, 1, 2, 3))):
                m, d, label = self._struct(m)
                deep = deep or d
                labels.append(label)
            try:
                data = pack_raw(m, deep)
            except (ValueError, TypeError, OverflowError):
                data, labels = self._bytes(pack_raw(template))[0], labels + ["unpackable"]
            label = "+".join(labels)
        else:
            if r.random() < 0.5:
                m, deep, first = self._struct(m)
                try:
                    base = pack_raw(m, deep)
                except (ValueError, TypeError, OverflowError):
                    base, first = pack_raw(template), "identity"
                data, label = self._bytes(base)
                label = f"{first}+{label}"
            else:
                data, label = self._bytes(pack_raw(template))
        self.labels[label.split("+")[0]] = self.labels.get(label.split("+")[0], 0) + 1
        return data, label


# ----------------------------------------------------------------------------- valid templates

def _array(shape: tuple[int, ...], dtype: str = "float32", fill: float = 0.0) -> dict:
    import numpy as np

    from prior_common.protocol.codec import encode_array

    return encode_array(np.full(shape, fill, dtype))


def templates(num_envs: int, *, server_id: str = "fuzzsim", step: int = 0, client_id: str = "h0", robots: int = 1,
              seq: int | None = 0, episode_frame: dict | None = None) -> dict[str, dict]:
    """A valid message map per target (arrays as wire maps, "v" set)."""
    import numpy as np

    from prior_common.protocol.messages import LearnerEstimates, LearnerStatus, ServerShare

    act = {"v": 1, "type": "policy_act", "client_id": client_id,
           "obs": {"proprio": _array((robots, 45), fill=0.1), "phase": _array((robots, 1), fill=0.25)},
           "reset": _array((robots,), "bool", True)}
    if seq is not None:
        act["seq"] = seq
    status = LearnerStatus(iteration=5, num_envs=num_envs, steps_per_s=100.0, mean_reward=1.0,
                           terrain_levels={"plane": 0.0}, losses={"kl": 0.01},
                           servers=[ServerShare(server_id, num_envs)]).to_wire()
    estimates = LearnerEstimates(server_id, np.arange(1, dtype=np.int32),
                                 height_scan_hat=np.zeros((1, 17, 11), np.float32),
                                 base_lin_vel_hat=np.zeros((1, 3), np.float32)).to_wire()
    frame = episode_frame or {
        "type": "episode_frame", "server_id": server_id, "step": 1, "sim_time": 0.02,
        "env_ids": _array((1,), "int32"), "qpos": _array((1, 30), fill=0.1), "tile": _array((1, 2), "int32"),
        "command": _array((1, 3)), "base_lin_vel": _array((1, 3)), "phase": _array((1,)),
        "episode_return": _array((1,)), "reward_terms": {"alive": 1.0}, "selected": 0,
        "height_scan": _array((17, 11))}
    return {
        "sim_info": {"v": 1, "type": "info"},
        "sim_reset": {"v": 1, "type": "reset", "seed": None},
        "sim_step": {"v": 1, "type": "step", "step": step, "actions": _array((num_envs, 12))},
        "sim_select": {"v": 1, "type": "select", "selected": 0},
        "policy_act": act,
        "policy_info": {"v": 1, "type": "policy_info"},
        "learner_status": {"v": 1, **status},
        "learner_estimates": {"v": 1, **estimates},
        "episodes": {"v": 1, **frame},
    }


# ----------------------------------------------------------------------------- what the receiver does

def accepts(target: str, payload: bytes, *, num_envs: int | None = None, policy_spec: dict | None = None,
            policy_limits_bytes: int | None = None, max_robots: int = 1024) -> tuple[bool, Any]:
    """(accepted, the decoded request or None) as the receiving process decides, from its own validators.
    Raises ValidatorCrash when a validator raises anything but ProtocolError."""
    from prior_common.client import RELEASE_TYPE, ActRequest
    from prior_common.protocol.messages import (EpisodeFrame, InfoRequest, LearnerEstimates, LearnerStatus,
                                                ResetRequest, SelectRequest, StepRequest)

    try:
        if target == "sim_info":
            if not payload:
                return True, None
            return True, InfoRequest.from_wire(unpack(payload, limits=SIM_LIMITS))
        if target == "sim_reset":
            return True, ResetRequest.from_wire(unpack(payload, limits=SIM_LIMITS))
        if target == "sim_step":
            return True, StepRequest.from_wire(unpack(payload, limits=SIM_LIMITS), num_envs=num_envs, num_actions=12,
                                               limits=SIM_LIMITS)
        if target == "sim_select":
            return True, SelectRequest.from_wire(unpack(payload, limits=SIM_LIMITS), num_envs=num_envs)
        if target == "policy_info":
            return True, None
        if target == "policy_act":
            if policy_limits_bytes is not None and len(payload) > policy_limits_bytes:
                return False, None
            message = unpack(payload)
            if message.get("type") == RELEASE_TYPE:
                return True, ("release", message.get("client_id"))
            return True, ActRequest.from_wire(message, policy_spec, max_robots=max_robots)
        if target == "learner_status":
            return True, LearnerStatus.from_wire(unpack(payload))
        if target == "learner_estimates":
            return True, LearnerEstimates.from_wire(unpack(payload))
        if target == "episodes":
            return True, EpisodeFrame.from_wire(unpack(payload))
    except ProtocolError:
        return False, None
    except Exception as e:  # noqa: BLE001 - what the receiver would see too
        raise ValidatorCrash(target, e) from e
    raise ValueError(f"unknown target {target!r}")


__all__ = ["DEFAULT_LIMITS", "Hostile", "PUT_TARGETS", "QUERY_TARGETS", "SIM_LIMITS", "TARGETS", "ValidatorCrash",
           "accepts", "pack_raw"]
