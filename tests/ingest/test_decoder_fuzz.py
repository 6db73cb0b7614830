"""The stream decoder against anything: never raises, stays bounded, recovers the next frame."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armor_runtime.ingest import protocol


def _frames(n: int, seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        kind = i % 5
        if kind == 3:
            out.append(protocol.encode_text(1, i, i * 1000, "boot ok\r\n"))
        elif kind == 4:
            out.append(protocol.encode_health(1, i, i * 1000, 5, 900, 2000, 100_000, [(i, 0, 0, 1)] * 4))
        else:
            zones = 64 if kind else 16
            out.append(protocol.encode_range(1, i % 4, i, i * 66_000, rng.integers(-5, 4000, zones),
                                             rng.integers(0, 256, zones)))
    return out


def _key(p) -> tuple:
    if isinstance(p, protocol.RangeFrame):
        return (p.header, p.distance_mm.tobytes(), p.status.tobytes())
    return (p,)


def _feed_in_pieces(dec: protocol.StreamDecoder, data: bytes, cuts: list[int]) -> list:
    out, last = [], 0
    for c in sorted(set(min(c, len(data)) for c in cuts)) + [len(data)]:
        out += dec.feed(data[last:c])
        assert len(dec._buf) <= protocol.MAX_FRAME
        last = c
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=6000), st.lists(st.integers(0, 6000), max_size=20))
def test_any_bytes_never_raise_and_stay_bounded(data, cuts):
    dec = protocol.StreamDecoder()
    pkts = _feed_in_pieces(dec, data, cuts)
    assert dec.stats.bytes == len(data)
    assert dec.stats.frames == len(pkts)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31), st.lists(st.integers(0, 20000), max_size=8))
def test_splitting_the_stream_anywhere_changes_nothing(seed, cuts):
    frames = _frames(12, seed % 1000)
    stream = b"".join(frames)
    whole = protocol.StreamDecoder().feed(stream)
    pieces = _feed_in_pieces(protocol.StreamDecoder(), stream, cuts)
    assert [_key(p) for p in whole] == [_key(p) for p in pieces]
    assert len(whole) == 12


damage = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(0, 7)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.binary(min_size=1, max_size=3000)),
    st.tuples(st.just("delete"), st.integers(0, 10**6), st.integers(1, 400)),
    st.tuples(st.just("overwrite"), st.integers(0, 10**6), st.binary(min_size=1, max_size=300)),
    st.tuples(st.just("text"), st.integers(0, 10**6),
              st.sampled_from([b"Traceback (most recent call last):\r\n  File \"main.py\"\r\n",
                               b"MicroPython v1.27.0 on 2026-01-01; XIAO ESP32S3\r\n>>> "])),
    # A header claiming a huge body, then no end: the decoder must not wait for it forever.
    st.tuples(st.just("oversize"), st.integers(0, 10**6), st.integers(protocol.MAX_FRAME, 3 * protocol.MAX_FRAME)),
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 999), st.lists(damage, min_size=1, max_size=4), st.lists(st.integers(0, 20000), max_size=6))
def test_every_frame_outside_the_damage_is_recovered(seed, damages, cuts):
    frames = _frames(16, seed)
    starts = np.cumsum([0] + [len(f) for f in frames])
    stream = bytearray(b"".join(frames))
    touched = set()  # frames whose bytes (delimiters included) the damage reached
    # At most one damage per frame, applied from the back so earlier offsets stay valid.
    by_frame = {}
    for d in damages:
        pos = d[1] % len(stream)
        by_frame.setdefault(int(np.searchsorted(starts, pos, side="right") - 1), (pos, d))
    for i, (pos, d) in sorted(by_frame.items(), reverse=True):
        kind = d[0]
        if kind == "flip":
            stream[pos] ^= 1 << d[2]
        elif kind in ("insert", "text"):
            stream[pos:pos] = d[2]
        elif kind == "oversize":
            stream[pos:pos] = b"\x01" * d[2]
        elif kind == "delete":
            end = min(pos + d[2], int(starts[i + 1]))
            del stream[pos:end]
        else:
            end = min(pos + len(d[2]), int(starts[i + 1]))
            stream[pos:end] = d[2][: end - pos]
        touched.add(i)
        # A frame's trailing 0x00 is also the end of the frame before: damage at a frame's
        # first byte can merge it with its predecessor.
        if pos == starts[i] and i > 0:
            touched.add(i - 1)
    dec = protocol.StreamDecoder()
    got = [_key(p) for p in _feed_in_pieces(dec, bytes(stream), cuts)]
    want = [_key(p) for i, f in enumerate(frames) if i not in touched for p in protocol.StreamDecoder().feed(f)]
    originals = {_key(p) for f in frames for p in protocol.StreamDecoder().feed(f)}
    assert all(k in originals for k in got)  # nothing invented (CRC)
    it = iter(got)
    assert all(any(w == g for g in it) for w in want)  # every intact frame, in order


def test_a_length_field_that_lies_is_rejected_and_the_next_frame_decodes():
    import struct
    import zlib

    from cobs import cobs

    payload = protocol.HEADER.pack(protocol.PROTOCOL_VERSION, protocol.RANGE, 0, 0, 1, 0, 65535, 0) + bytes(130)
    liar = b"\x00" + cobs.encode(payload + struct.pack("<I", zlib.crc32(payload))) + b"\x00"
    good = protocol.encode_range(0, 1, 2, 0, np.full(64, 500), np.full(64, 5))
    dec = protocol.StreamDecoder()
    out = dec.feed(liar + b"\x01" * (3 * protocol.MAX_FRAME) + good)
    assert len(out) == 1 and out[0].header.slot == 1
    assert dec.stats.malformed == 1 and dec.stats.resyncs == 2 and len(dec._buf) == 0


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([16, 64]), st.integers(0, 2**32 - 1))
def test_sensor_order_bodies_decode_like_the_uld(zones, seed):
    # Reference: ST's ULD swaps each 4-byte word, reads int16 quarter-mm and clamps negatives.
    rng = np.random.default_rng(seed)
    q = rng.integers(-2**15, 2**15, zones).astype("<i2")
    s = rng.integers(0, 256, zones).astype(np.uint8)
    raw = protocol.zones_to_sensor_order(q, s)
    d, st_ = protocol.sensor_order_to_zones(raw, zones)
    assert d.dtype == np.dtype("<i2") and st_.dtype == np.uint8
    assert np.array_equal(d, np.where(q < 0, 0, q // 4)) and np.array_equal(st_, s)
    body = protocol.RANGE_HEAD.pack(zones, protocol.RANGE_SENSOR_ORDER) + raw
    (pkt,) = protocol.StreamDecoder().feed(protocol.encode(protocol.RANGE, 1, 2, 3, 4, body))
    assert np.array_equal(pkt.distance_mm, d) and np.array_equal(pkt.status, s)


def test_any_bytes_like_chunk_decodes_as_bytes_do():
    """A reader may hand the decoder a memoryview or bytearray of its buffer (feed raised
    AttributeError on a memoryview: it has no .find)."""
    stream = b"".join(_frames(5, 1))
    want = [_key(p) for p in protocol.StreamDecoder().feed(stream)]
    for kind in (memoryview, bytearray):
        dec = protocol.StreamDecoder()
        got = dec.feed(kind(stream[:100])) + dec.feed(kind(stream[100:]))
        assert [_key(p) for p in got] == want and dec.stats.bytes == len(stream)
