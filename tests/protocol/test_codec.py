"""Codec: round trips and every refusal."""

import msgpack
import numpy as np
import pytest

from prior_common.protocol.codec import (
    ALLOWED_DTYPES, PROTOCOL_VERSION, Limits, ProtocolError, decode_array, decode_arrays, encode_array,
    mm_to_normalized_depth, normalized_depth_to_mm, pack, unpack, depth_to_mm, depth_from_mm,
)


def raw(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


@pytest.mark.parametrize("name", sorted(ALLOWED_DTYPES))
def test_array_round_trip_every_allowed_dtype(name):
    rng = np.random.default_rng(0)
    a = (rng.random((3, 4, 2)) * 100).astype(name)
    out = decode_array(unpack(pack({"a": a}))["a"], "a")
    assert out.dtype == np.dtype(name) and out.shape == a.shape
    np.testing.assert_array_equal(out, a)


def test_round_trip_nested_tree_and_scalars():
    msg = {"type": "x", "n": np.int64(3), "f": np.float32(0.5), "s": "é", "l": [1, 2.5, None, True],
           "m": {"arr": np.arange(6, dtype=np.int32).reshape(2, 3), "empty": np.zeros((0, 12), np.float32)}}
    back = decode_arrays(unpack(pack(msg)))
    assert back["v"] == PROTOCOL_VERSION and back["n"] == 3 and back["f"] == 0.5 and back["s"] == "é"
    assert back["l"] == [1, 2.5, None, True]
    np.testing.assert_array_equal(back["m"]["arr"], msg["m"]["arr"])
    assert back["m"]["empty"].shape == (0, 12)


def test_big_endian_and_non_contiguous_inputs_are_sent_little_endian_c_order():
    a = np.arange(12, dtype=">f4").reshape(3, 4).T
    out = decode_array(encode_array(a), "a")
    assert out.dtype == np.dtype("<f4")
    np.testing.assert_array_equal(out, a)


def test_depth_mm_round_trip_within_half_a_millimetre():
    depth = np.random.default_rng(1).random((4, 36, 64)).astype(np.float32)
    depth[0, 0, :3] = [0.0, 1.0, 1.0]
    mm = normalized_depth_to_mm(depth, 0.1, 3.0)
    assert mm.dtype == np.uint16
    back = mm_to_normalized_depth(mm, 0.1, 3.0)
    assert back.dtype == np.float32
    assert np.abs(back - depth).max() <= 0.5e-3 / 2.9 + 1e-6
    np.testing.assert_array_equal(depth_to_mm(np.array([-1.0, 0.0012, 70.0])), [0, 1, 65535])
    assert depth_from_mm(np.array([1500], np.uint16))[0] == pytest.approx(1.5)


@pytest.mark.parametrize("payload", [b"", b"\xc1", b"\x00garbage", b"\xff" * 100, raw([1, 2, 3]), raw("text"),
                                     raw({"v": 1}) + b"extra"])
def test_garbage_is_a_decode_error(payload):
    with pytest.raises(ProtocolError) as e:
        unpack(payload)
    assert e.value.code == "decode"


def test_none_payload_is_refused():
    with pytest.raises(ProtocolError):
        unpack(None)


@pytest.mark.parametrize("version", [None, 0, 2, "1", 1.0, True, [1]])
def test_wrong_or_missing_version(version):
    msg = {"type": "step"} if version is None else {"v": version}
    with pytest.raises(ProtocolError) as e:
        unpack(raw(msg))
    assert e.value.code == "version" and e.value.field == "v"


def test_non_string_map_keys_are_refused():
    with pytest.raises(ProtocolError):
        unpack(raw({"v": 1, 5: "x"}))


def test_ext_types_are_refused():
    payload = raw({"v": 1, "x": msgpack.ExtType(42, b"1234")})
    with pytest.raises(ProtocolError, match="ext"):
        unpack(payload)


def test_timestamp_ext_is_refused():
    import datetime
    payload = msgpack.packb({"v": 1, "t": datetime.datetime.now(datetime.timezone.utc)}, datetime=True)
    with pytest.raises(ProtocolError):
        unpack(payload)


def test_too_deep_nesting_is_refused():
    payload = b"\x91" * 5000 + b"\x00"  # 5000 nested one-element lists
    with pytest.raises(ProtocolError):
        unpack(payload)


def test_oversized_message_is_refused_before_decoding():
    limits = Limits(max_message_bytes=1024)
    payload = raw({"v": 1, "blob": b"x" * 2000})
    with pytest.raises(ProtocolError) as e:
        unpack(payload, limits=limits)
    assert e.value.code == "size"
    with pytest.raises(ProtocolError) as e:
        pack({"blob": b"x" * 2000}, limits=limits)
    assert e.value.code == "size"


def test_huge_container_header_is_refused():
    payload = b"\xdd\xff\xff\xff\xff"  # array32 claiming 4 billion items
    with pytest.raises(ProtocolError):
        unpack(payload)


def test_unencodable_object_is_an_encode_error():
    with pytest.raises(ProtocolError) as e:
        pack({"x": object()})
    assert e.value.code == "encode"
    with pytest.raises(ProtocolError) as e:
        encode_array(np.array(["a", "b"]))
    assert e.value.code == "dtype"


def arr(dtype="float32", shape=(2, 3), data=None):
    if data is None:
        data = bytes(int(np.prod(shape)) * np.dtype(dtype).itemsize)
    return {"dtype": dtype, "shape": list(shape), "data": data}


@pytest.mark.parametrize("bad, field, code", [
    ("not a map", "a", "type"),
    ({"dtype": "float32", "shape": [1]}, "a", "type"),
    ({**arr(), "extra": 1}, "a", "type"),
    (arr(dtype="object"), "a.dtype", "dtype"),
    (arr(dtype="complex64"), "a.dtype", "dtype"),
    ({**arr(), "dtype": 7}, "a.dtype", "dtype"),
    ({**arr(), "shape": "2,3"}, "a.shape", "shape"),
    ({**arr(), "shape": [2, -3]}, "a.shape", "shape"),
    ({**arr(), "shape": [2, 3.0]}, "a.shape", "shape"),
    ({**arr(), "shape": [True, 3]}, "a.shape", "shape"),
    ({**arr(), "shape": [1] * 7}, "a.shape", "shape"),
    ({**arr(), "data": "text"}, "a.data", "type"),
    ({**arr(), "data": bytes(23)}, "a.data", "shape"),
    ({**arr(), "data": bytes(25)}, "a.data", "shape"),
    ({**arr(), "shape": [2**40, 2**40]}, "a", "size"),
    (arr(dtype="bool", shape=(3,), data=b"\x00\x01\x07"), "a.data", "invalid"),
])
def test_array_refusals_name_the_field(bad, field, code):
    with pytest.raises(ProtocolError) as e:
        decode_array(bad, "a")
    assert (e.value.field, e.value.code) == (field, code)
    assert field in str(e.value)


def test_array_expected_dtype_and_shape():
    a = arr(shape=(4, 12))
    assert decode_array(a, "a", dtype="float32", shape=(4, 12)).shape == (4, 12)
    assert decode_array(a, "a", shape=(None, 12)).shape == (4, 12)
    with pytest.raises(ProtocolError, match=r"shape must be \(5, 12\)"):
        decode_array(a, "a", shape=(5, 12))
    with pytest.raises(ProtocolError, match=r"shape must be \(\*, 12, 1\)"):
        decode_array(a, "a", shape=(None, 12, 1))
    with pytest.raises(ProtocolError) as e:
        decode_array(a, "a", dtype="uint16")
    assert e.value.code == "dtype"


def test_array_byte_cap():
    with pytest.raises(ProtocolError) as e:
        decode_array(arr(shape=(100,)), "a", limits=Limits(max_array_bytes=399))
    assert e.value.code == "size"


def test_decoded_arrays_do_not_alias_sender_memory_beyond_the_payload():
    a = decode_array(arr(shape=(2,)), "a")
    assert not a.flags.writeable  # a read-only view of the received bytes
