"""Protocol messages, strict parsers (with hypothesis fuzzing) and the .lfp codec."""

from __future__ import annotations

import contextlib
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from glassloc_ros.lytro import lfp
from glassloc_ros.lytro import protocol as p
from glassloc_ros.lytro.errors import LfpFormatError, LfpIntegrityError, ProtocolError


def test_message_round_trip_and_layout():
    msg = p.command(p.CommandClass.READ, p.Read.CHUNK, expect=4096, offset=123456)
    raw = msg.encode()
    assert len(raw) == p.HEADER_SIZE
    magic, length, flags, cls, cmd = struct.unpack_from("<IIIHB", raw)
    assert (magic, length, flags, cls, cmd) == (0xFAAA55AF, 4096, p.FLAG_NO_PAYLOAD, 0xC4, 0x01)
    assert struct.unpack_from("<I", raw, 15)[0] == 123456
    (back,) = p.parse_messages(raw)
    assert back == msg and back.offset() == 123456
    resp = p.response(msg, b"x" * 10)
    (rb,) = p.parse_messages(resp.encode())
    assert rb.is_response and rb.payload == b"x" * 10


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda b: b"\0" + b[1:], "magic"),
        (lambda b: b[:8] + struct.pack("<I", 0x80) + b[12:], "flag"),
        (lambda b: b[:12] + struct.pack("<H", 0xC8) + b[14:], "class"),
        (lambda b: b[:14] + b"\x7f" + b[15:], "command"),
        (lambda b: b[:4] + struct.pack("<I", 2**31) + b[8:], "exceeds"),
        (lambda b: b[:20], "truncated"),
    ],
)
def test_strict_parser_rejects(mutate, match):
    good = p.command(p.CommandClass.LOAD, p.Load.PICTURE, payload=p.picture_load_payload("sha1-abc")).encode()
    with pytest.raises(ProtocolError, match=match):
        p.parse_messages(mutate(good), max_payload=1024)


def test_camera_info_and_picture_list_round_trip():
    info = p.CameraInfo("Lytro, Inc.", "A123", "1.2.2", "sw")
    raw = info.encode()
    assert len(raw) == 644 and raw[256:260] == b"A123" and raw[384:389] == b"1.2.2"
    assert p.CameraInfo.decode(raw) == info
    recs = [p.PictureRecord(picture_id=f"sha1-{i:040d}", file=i) for i in range(3)]
    assert p.PictureList.decode(p.PictureList(recs).encode()).records == recs
    with pytest.raises(ProtocolError):
        p.PictureList.decode(p.PictureList(recs).encode()[:-1])
    with pytest.raises(ProtocolError):
        p.PictureList.decode(struct.pack("<3I", 1, 128, 10**9))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_protocol_parser_only_typed_errors(data):
    with contextlib.suppress(ProtocolError):
        p.parse_messages(data, max_payload=64)
    for decode in (p.PictureList.decode, p.CameraInfo.decode, p.parse_picture_load_payload):
        with contextlib.suppress(ProtocolError):
            decode(data)


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=0, max_size=120), st.integers(0, 27), st.integers(0, 255))
def test_fuzz_mutated_valid_messages(extra, pos, value):
    good = bytearray(p.response(p.command(p.CommandClass.QUERY, p.Query.BATTERY, expect=4), b"abcd").encode())
    good[pos] = value
    with contextlib.suppress(ProtocolError):
        p.parse_messages(bytes(good) + extra, max_payload=64)


def test_pack12_round_trip_and_layout():
    rng = np.random.default_rng(1234)
    img = rng.integers(0, 4096, (6, 8), dtype=np.uint16)
    packed = lfp.pack12(img)
    assert len(packed) == 6 * 8 * 3 // 2
    a, b = int(img[0, 0]), int(img[0, 1])
    assert packed[:3] == bytes([a >> 4, ((a & 15) << 4) | (b >> 8), b & 255])
    np.testing.assert_array_equal(lfp.unpack12(packed, 8, 6), img)
    with pytest.raises(LfpFormatError):
        lfp.unpack12(packed[:-1], 8, 6)


def _capture() -> lfp.RawCapture:
    rng = np.random.default_rng(1234)
    return lfp.RawCapture(
        bayer=rng.integers(0, 4096, (16, 20), dtype=np.uint16), metadata={"type": "lightField"}, private={"k": 1}
    )


def test_lfp_round_trip_layout_and_sha1():
    data = lfp.encode_raw_capture(_capture())
    assert data[:12] == lfp.FILE_MAGIC
    assert data[16:28] == lfp.LFM_MAGIC
    secs = lfp.read_container(data)
    assert [s.kind for s in secs] == ["LFM", "LFM", "LFM", "LFC"]
    assert all(len(s.data) for s in secs)
    back = lfp.decode_raw_capture(data)
    np.testing.assert_array_equal(back.bayer, _capture().bayer)
    assert back.private == {"k": 1} and back.metadata["image"]["width"] == 20
    corrupted = bytearray(data)
    corrupted[-20] ^= 0x01  # inside the image section
    with pytest.raises(LfpIntegrityError, match="sha1"):
        lfp.decode_raw_capture(bytes(corrupted))


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_fuzz_lfp_parser_only_typed_errors(data):
    good = bytearray(lfp.encode_raw_capture(_capture()))
    kind = data.draw(st.sampled_from(["flip", "truncate", "random", "length"]))
    if kind == "flip":
        i = data.draw(st.integers(0, len(good) - 1))
        good[i] = data.draw(st.integers(0, 255))
    elif kind == "truncate":
        good = good[: data.draw(st.integers(0, len(good) - 1))]
    elif kind == "random":
        good = bytearray(data.draw(st.binary(max_size=300)))
    else:  # a hostile section length
        good[28:32] = struct.pack(">I", data.draw(st.integers(0, 2**32 - 1)))
    with contextlib.suppress(LfpFormatError):
        lfp.decode_raw_capture(bytes(good))


def test_lfp_unverified_json_is_still_checked():
    toc = lfp.Section("LFM", b"[1, 2]")
    with pytest.raises(LfpFormatError, match="JSON object"):
        lfp.decode_raw_capture(lfp.write_container([toc]))
