"""msgpack wire codec with limits: versioned maps, typed arrays, compact depth.

Every message is a msgpack map with ``"v": PROTOCOL_VERSION``. Arrays travel as maps
``{"dtype": str, "shape": [int, ...], "data": bin}`` (C order, little endian) with a dtype
allowlist; decoding checks shape × itemsize against the byte length and never trusts a size
the sender claims. No pickle, no ext types. See PROTOCOL.md.
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 1

# Wire dtype name -> numpy dtype (always little endian on the wire).
ALLOWED_DTYPES: dict[str, np.dtype] = {
    "float32": np.dtype("<f4"),
    "float16": np.dtype("<f2"),
    "float64": np.dtype("<f8"),
    "uint8": np.dtype("u1"),
    "uint16": np.dtype("<u2"),
    "int32": np.dtype("<i4"),
    "int64": np.dtype("<i8"),
    "bool": np.dtype("?"),
}
ARRAY_KEYS = frozenset(("dtype", "shape", "data"))

# Depth on the wire: uint16 millimetres (0 .. 65.535 m). See depth_to_mm / depth_from_mm.
DEPTH_WIRE_DTYPE = "uint16"
DEPTH_ENCODING = "uint16_mm"


class ProtocolError(ValueError):
    """A message that breaks the protocol. ``code`` is a short machine-readable kind,
    ``field`` the dotted path of the offending field (or None for the whole message)."""

    def __init__(self, message: str, *, field: str | None = None, code: str = "invalid"):
        self.code = code
        self.field = field
        self.reason = message
        super().__init__(f"{field}: {message}" if field else message)


@dataclass(frozen=True)
class Limits:
    """Caps applied while decoding (and encoding) a message."""

    max_message_bytes: int = 64 * 1024 * 1024
    max_array_bytes: int = 64 * 1024 * 1024
    max_dims: int = 6
    max_str_len: int = 1 << 20
    max_container_len: int = 1 << 16  # entries of one msgpack map or list


DEFAULT_LIMITS = Limits()


# ----------------------------------------------------------------------------- arrays

def dtype_name(dtype: np.dtype) -> str:
    """The wire name of a numpy dtype, or ProtocolError if it is not on the allowlist."""
    name = np.dtype(dtype).name
    if name not in ALLOWED_DTYPES:
        raise ProtocolError(f"dtype {name!r} is not allowed on the wire", code="dtype")
    return name


def encode_array(array: np.ndarray) -> dict[str, Any]:
    """numpy array -> wire map {dtype, shape, data} (C order, little endian)."""
    array = np.asarray(array)
    name = dtype_name(array.dtype)
    wire = np.ascontiguousarray(array, dtype=ALLOWED_DTYPES[name])
    return {"dtype": name, "shape": list(wire.shape), "data": wire.tobytes()}


def is_array_map(obj: Any) -> bool:
    return isinstance(obj, dict) and obj.keys() == ARRAY_KEYS


def decode_array(
    obj: Any,
    field: str,
    *,
    dtype: str | tuple[str, ...] | None = None,
    shape: tuple[int | None, ...] | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> np.ndarray:
    """Wire map -> read-only numpy array, checked against the allowlist and the limits.

    ``dtype``: the wire dtype(s) this field may have. ``shape``: the expected shape, None
    entries match any size (the number of dims always has to match).
    """
    if not isinstance(obj, dict):
        raise ProtocolError(f"expected an array map, got {type(obj).__name__}", field=field, code="type")
    if obj.keys() != ARRAY_KEYS:
        raise ProtocolError(
            f"array map needs exactly the keys dtype, shape, data; got {reprlib.repr(sorted(map(str, obj)))}",
            field=field, code="type")
    name, dims, data = obj["dtype"], obj["shape"], obj["data"]
    if not isinstance(name, str) or name not in ALLOWED_DTYPES:
        raise ProtocolError(f"dtype {reprlib.repr(name)} is not allowed (allowed: {', '.join(ALLOWED_DTYPES)})",
                            field=f"{field}.dtype", code="dtype")
    allowed = (dtype,) if isinstance(dtype, str) else dtype
    if allowed is not None and name not in allowed:
        raise ProtocolError(f"dtype must be {' or '.join(allowed)}, got {name}", field=f"{field}.dtype", code="dtype")
    if not isinstance(dims, list) or len(dims) > limits.max_dims:
        raise ProtocolError(f"shape must be a list of at most {limits.max_dims} ints", field=f"{field}.shape",
                            code="shape")
    if not all(type(d) is int and d >= 0 for d in dims):
        raise ProtocolError(f"shape entries must be non-negative ints, got {reprlib.repr(dims)}",
                            field=f"{field}.shape", code="shape")
    if shape is not None:
        if len(dims) != len(shape) or any(e is not None and d != e for d, e in zip(dims, shape)):
            want = "(" + ", ".join("*" if e is None else str(e) for e in shape) + ")"
            raise ProtocolError(f"shape must be {want}, got {tuple(dims)}", field=f"{field}.shape", code="shape")
    if not isinstance(data, bytes):
        raise ProtocolError(f"data must be bin, got {type(data).__name__}", field=f"{field}.data", code="type")
    np_dtype = ALLOWED_DTYPES[name]
    nbytes = math.prod(dims) * np_dtype.itemsize  # Python ints: no overflow
    if nbytes > limits.max_array_bytes:
        raise ProtocolError(f"array of {nbytes} bytes exceeds the cap of {limits.max_array_bytes}",
                            field=field, code="size")
    if nbytes != len(data):
        raise ProtocolError(f"shape {tuple(dims)} × {np_dtype.itemsize} bytes = {nbytes} bytes, "
                            f"but data holds {len(data)}", field=f"{field}.data", code="shape")
    array = np.frombuffer(data, dtype=np_dtype).reshape(dims)
    if name == "bool" and array.size and np.frombuffer(data, dtype=np.uint8).max() > 1:
        raise ProtocolError("bool array bytes must be 0 or 1", field=f"{field}.data", code="invalid")
    return array


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Depth in metres -> uint16 millimetres (rounded, clipped to 0 .. 65535)."""
    return np.clip(np.rint(np.asarray(depth_m, dtype=np.float32) * 1000.0), 0, 65535).astype(np.uint16)


def depth_from_mm(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> float32 metres."""
    return np.asarray(depth_mm, dtype=np.float32) * np.float32(1e-3)


def normalized_depth_to_mm(depth: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """Env depth in [0, 1] (0 = near clip, 1 = far clip or miss) -> uint16 mm."""
    return depth_to_mm(near_m + np.asarray(depth, dtype=np.float32) * np.float32(far_m - near_m))


def mm_to_normalized_depth(depth_mm: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """uint16 mm -> env depth in [0, 1] as float32 (the inverse of normalized_depth_to_mm)."""
    scale = np.float32(1e-3 / (far_m - near_m))
    offset = np.float32(near_m / (far_m - near_m))
    return np.clip(np.asarray(depth_mm, dtype=np.float32) * scale - offset, 0.0, 1.0)


# ----------------------------------------------------------------------------- messages

def _to_wire(obj: Any) -> Any:
    """msgpack `default` hook: numpy arrays become array maps, numpy scalars Python scalars."""
    if isinstance(obj, np.ndarray):
        return encode_array(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot send {type(obj).__name__} on the wire")


def pack(message: dict[str, Any], *, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """A message map -> msgpack bytes, with ``"v"`` set. numpy arrays anywhere in the map
    are encoded as array maps."""
    body = {"v": PROTOCOL_VERSION, **message}
    try:
        data = msgpack.packb(body, default=_to_wire, use_bin_type=True, strict_types=False)
    except (TypeError, ValueError, OverflowError) as e:
        raise ProtocolError(f"cannot encode message: {e}", code="encode") from e
    if len(data) > limits.max_message_bytes:
        raise ProtocolError(f"message of {len(data)} bytes exceeds the cap of {limits.max_message_bytes}",
                            code="size")
    return data


def _refuse_ext(code: int, data: bytes) -> Any:
    raise ProtocolError(f"msgpack ext type {code} is not allowed", code="decode")


def unpack(data: bytes | bytearray | memoryview | None, *, limits: Limits = DEFAULT_LIMITS) -> dict[str, Any]:
    """msgpack bytes -> message map, checked for size, structure and version.

    Array maps stay maps; decode them with decode_array (the message models do)."""
    if data is None or len(data) == 0:
        raise ProtocolError("empty payload", code="decode")
    if len(data) > limits.max_message_bytes:
        raise ProtocolError(f"payload of {len(data)} bytes exceeds the cap of {limits.max_message_bytes}",
                            code="size")
    try:
        message = msgpack.unpackb(
            data, raw=False, strict_map_key=True, use_list=True, ext_hook=_refuse_ext, max_ext_len=0,
            max_str_len=limits.max_str_len, max_bin_len=min(len(data), limits.max_message_bytes),
            max_array_len=limits.max_container_len, max_map_len=limits.max_container_len)
    except ProtocolError:
        raise
    except Exception as e:  # msgpack raises many kinds (ExtraData, FormatError, StackError, ValueError, ...)
        raise ProtocolError(f"payload is not a valid msgpack message ({type(e).__name__}: {e})",
                            code="decode") from e
    if not isinstance(message, dict):
        raise ProtocolError(f"message must be a msgpack map, got {type(message).__name__}", code="decode")
    version = message.get("v")
    if type(version) is not int or version != PROTOCOL_VERSION:  # not 1.0, not True
        raise ProtocolError(f"protocol version {reprlib.repr(version)} is not supported "
                            f"(this side speaks {PROTOCOL_VERSION})",
                            field="v", code="version")
    return message


def decode_arrays(tree: Any, *, limits: Limits = DEFAULT_LIMITS, path: str = "") -> Any:
    """Recursively turn every array map in a decoded tree into a numpy array (for viewers
    and tools that read free-form maps such as the terrain description or episode frames)."""
    if is_array_map(tree):
        return decode_array(tree, path or "<root>", limits=limits)
    if isinstance(tree, dict):
        return {k: decode_arrays(v, limits=limits, path=f"{path}.{k}" if path else str(k)) for k, v in tree.items()}
    if isinstance(tree, list):
        return [decode_arrays(v, limits=limits, path=f"{path}[{i}]") for i, v in enumerate(tree)]
    return tree
