"""Wire protocol of PRIOR: msgpack codec with limits, message models, key expressions and
Zenoh session configuration. Documented in PROTOCOL.md."""

from .codec import (
    ALLOWED_DTYPES,
    DEFAULT_LIMITS,
    PROTOCOL_VERSION,
    Limits,
    ProtocolError,
    decode_array,
    decode_arrays,
    depth_from_mm,
    depth_to_mm,
    encode_array,
    mm_to_normalized_depth,
    normalized_depth_to_mm,
    pack,
    unpack,
)
from .messages import (
    DepthRange,
    EpisodeFrame,
    ErrorReply,
    InfoReply,
    InfoRequest,
    ObsField,
    ResetReply,
    ResetRequest,
    SelectRequest,
    StepReply,
    StepRequest,
)

__all__ = [
    "ALLOWED_DTYPES", "DEFAULT_LIMITS", "PROTOCOL_VERSION", "Limits", "ProtocolError", "decode_array",
    "decode_arrays", "depth_from_mm", "depth_to_mm", "encode_array", "mm_to_normalized_depth",
    "normalized_depth_to_mm", "pack", "unpack", "DepthRange", "EpisodeFrame", "ErrorReply", "InfoReply",
    "InfoRequest", "ObsField", "ResetReply", "ResetRequest", "SelectRequest", "StepReply", "StepRequest",
]
