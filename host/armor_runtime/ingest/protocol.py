"""The ARMOR wire protocol, host side: constants, packet layouts, encoder and decoder.

``docs/protocol.md`` is the specification; this module and ``firmware/esp32/armor_fw/packet.py``
implement it and are checked against each other byte for byte by shared test vectors.

A frame on the wire is ``0x00 COBS(header | body | crc32) 0x00``. COBS (Consistent Overhead
Byte Stuffing) is used because it removes every 0x00 from the payload for at most one byte
of overhead per 254, so the delimiter is unambiguous: after any corruption, or after text
that MicroPython prints on the same USB port (banner, tracebacks), the decoder drops bytes
up to the next 0x00 and the following frame decodes normally. A CRC-32 (IEEE, as
``zlib.crc32``) over header and body rejects damaged frames.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np
from cobs import cobs

PROTOCOL_VERSION = 2  # 2: boot id in every header (reboot detection, issue #16)

# Packet types (header byte 1)
RANGE = 1
HELLO = 2
HEALTH = 3
REQUEST = 4  # host -> board
TEXT = 5  # board -> host: a log line from the firmware
TYPE_NAMES = {RANGE: "RANGE", HELLO: "HELLO", HEALTH: "HEALTH", REQUEST: "REQUEST", TEXT: "TEXT"}

REQUEST_HELLO = 1
REQUEST_MAINTENANCE = 2  # the board reboots to a plain REPL without streaming (for mpremote)

BOARD_SLOT = 0xFF  # slot value of board-level packets (HELLO, HEALTH, TEXT)
TICKS_PERIOD_US = 1 << 30  # board timestamps are MicroPython ticks_us(): they wrap at 2**30

HEADER = struct.Struct("<BBBBIIHH")  # version, type, board, slot, seq, t_us, body_len, boot
CRC = struct.Struct("<I")
HEADER_SIZE = HEADER.size  # 16
SEQ_PERIOD = 1 << 32  # every sequence counter (RANGE per slot, board-level) wraps here
MAX_BODY = 1024
MAX_PAYLOAD = HEADER_SIZE + MAX_BODY + CRC.size  # 1044
# The longest COBS encoding of a payload, delimiters excluded: one code byte per started run of
# 254 data bytes (1049). The decoder holds at most this much of an unfinished frame.
MAX_FRAME = MAX_PAYLOAD + (MAX_PAYLOAD + 253) // 254

RANGE_HEAD = struct.Struct("<BB")  # zones (16 or 64), flags
# RANGE flags bit 0: the body holds the sensor's own blocks as read over I2C (each 4-byte word
# big-endian, distance in quarter millimetres), which the board forwards without a per-zone
# loop; the decoder converts them (docs/protocol.md, "RANGE"). Clear: int16 mm, uint8 status.
RANGE_SENSOR_ORDER = 0x01
HELLO_BODY = struct.Struct("<8sBBBBBBBBH")
# uid, fw major, minor, patch, protocol, slots configured (bit mask), slots alive (bit mask),
# zones per sensor, ranging rate Hz, I2C clock kHz
HEALTH_HEAD = struct.Struct("<IIIIB")  # uptime_s, loop_us_avg, loop_us_max, free_mem_bytes, n_slots
HEALTH_SLOT = struct.Struct("<IHHB")  # frames, i2c_errors, reinits, state

SENSOR_STATE_NAMES = {0: "absent", 1: "ok", 2: "fault"}

# VL53L5CX target status (UM2884 Table 4): 5 = valid; 6 and 9 = about 50 % confidence.
STATUS_VALID = 5
STATUS_HALF_CONFIDENCE = (6, 9)


@dataclass(frozen=True)
class Header:
    version: int
    type: int
    board: int
    slot: int
    seq: int
    t_us: int
    boot: int = 0  # random per boot of the board: a new value means the board restarted


@dataclass(frozen=True)
class RangeFrame:
    header: Header
    distance_mm: np.ndarray  # (zones,) int16, in the sensor's zone order
    status: np.ndarray  # (zones,) uint8, the sensor's target status per zone


@dataclass(frozen=True)
class Hello:
    header: Header
    uid: bytes
    firmware: tuple[int, int, int]
    protocol: int
    slots_configured: int
    slots_alive: int
    zones: int
    rate_hz: int
    i2c_khz: int


@dataclass(frozen=True)
class SlotHealth:
    frames: int
    i2c_errors: int
    reinits: int
    state: int


@dataclass(frozen=True)
class Health:
    header: Header
    uptime_s: int
    loop_us_avg: int
    loop_us_max: int
    free_mem: int
    slots: tuple[SlotHealth, ...]


@dataclass(frozen=True)
class Text:
    header: Header
    text: str


@dataclass(frozen=True)
class Request:
    header: Header
    what: int


Packet = RangeFrame | Hello | Health | Text | Request


# -- encoding (the host uses it for REQUEST, the simulator and tests for everything) ----------
def encode(ptype: int, board: int, slot: int, seq: int, t_us: int, body: bytes, boot: int = 0) -> bytes:
    """One complete wire frame, both delimiters included."""
    if len(body) > MAX_BODY:
        raise ValueError(f"body of {len(body)} bytes exceeds {MAX_BODY}")
    payload = HEADER.pack(PROTOCOL_VERSION, ptype, board, slot, seq % SEQ_PERIOD, t_us % TICKS_PERIOD_US,
                          len(body), boot & 0xFFFF) + body
    # A delimiter on both sides: text the board printed just before (a traceback) then ends
    # at the leading 0x00 and costs only itself, not the frame after it.
    return b"\x00" + cobs.encode(payload + CRC.pack(zlib.crc32(payload))) + b"\x00"


def encode_range(board: int, slot: int, seq: int, t_us: int, distance_mm, status, boot: int = 0) -> bytes:
    d = np.asarray(distance_mm, dtype="<i2")
    s = np.asarray(status, dtype=np.uint8)
    if d.shape != s.shape or d.size not in (16, 64):
        raise ValueError("distance and status must both have 16 or 64 zones")
    return encode(RANGE, board, slot, seq, t_us, RANGE_HEAD.pack(d.size, 0) + d.tobytes() + s.tobytes(), boot)


def encode_hello(board: int, seq: int, t_us: int, uid: bytes, firmware=(0, 1, 0), slots_configured=0xF,
                 slots_alive=0xF, zones=64, rate_hz=15, i2c_khz=1000, boot: int = 0) -> bytes:
    body = HELLO_BODY.pack(uid.ljust(8, b"\0")[:8], *firmware, PROTOCOL_VERSION, slots_configured, slots_alive,
                           zones, rate_hz, i2c_khz)
    return encode(HELLO, board, BOARD_SLOT, seq, t_us, body, boot)


def encode_health(board: int, seq: int, t_us: int, uptime_s: int, loop_us_avg: int, loop_us_max: int,
                  free_mem: int, slots: list[tuple[int, int, int, int]], boot: int = 0) -> bytes:
    body = HEALTH_HEAD.pack(uptime_s, loop_us_avg, loop_us_max, free_mem, len(slots))
    body += b"".join(HEALTH_SLOT.pack(*s) for s in slots)
    return encode(HEALTH, board, BOARD_SLOT, seq, t_us, body, boot)


def encode_request(what: int = REQUEST_HELLO, board: int = 0xFF, seq: int = 0) -> bytes:
    return encode(REQUEST, board, BOARD_SLOT, seq, 0, bytes([what]))


def encode_text(board: int, seq: int, t_us: int, text: str, boot: int = 0) -> bytes:
    return encode(TEXT, board, BOARD_SLOT, seq, t_us, text.encode("utf-8")[:MAX_BODY], boot)


# -- decoding ---------------------------------------------------------------------------------
class FrameError(ValueError):
    """One frame could not be decoded; the message says why (used for counters and logs)."""


class CRCError(FrameError):
    """The frame's CRC does not match its header and body (counted as a CRC error)."""


def decode_frame(encoded: bytes) -> Packet:
    """Decode one COBS frame (without its 0x00 delimiter). Raises :class:`FrameError`."""
    try:
        raw = cobs.decode(encoded)
    except cobs.DecodeError as e:
        raise FrameError(f"bad COBS ({e})") from None
    if len(raw) < HEADER_SIZE + CRC.size:
        raise FrameError(f"frame of {len(raw)} bytes is shorter than header and CRC")
    payload, (crc,) = raw[:-4], CRC.unpack_from(raw, len(raw) - 4)
    if zlib.crc32(payload) != crc:
        raise CRCError("CRC mismatch")
    ver, ptype, board, slot, seq, t_us, blen, boot = HEADER.unpack_from(payload)
    if ver != PROTOCOL_VERSION:
        raise FrameError(f"protocol version {ver}, expected {PROTOCOL_VERSION}")
    body = payload[HEADER_SIZE:]
    if len(body) != blen:
        raise FrameError(f"body length {len(body)} != header's {blen}")
    if blen > MAX_BODY:
        raise FrameError(f"body of {blen} bytes exceeds MAX_BODY ({MAX_BODY})")
    h = Header(ver, ptype, board, slot, seq, t_us, boot)
    try:
        return _decode_body(h, body)
    except struct.error as e:
        raise FrameError(f"{TYPE_NAMES.get(ptype, ptype)} body malformed ({e})") from None


def _decode_body(h: Header, body: bytes) -> Packet:
    if h.type == RANGE:
        zones, flags = RANGE_HEAD.unpack_from(body)
        if zones not in (16, 64) or len(body) != RANGE_HEAD.size + 3 * zones:
            raise FrameError(f"RANGE with {zones} zones and {len(body)} body bytes")
        if flags & ~RANGE_SENSOR_ORDER:
            raise FrameError(f"RANGE with unknown flags 0x{flags:02x}")
        if flags & RANGE_SENSOR_ORDER:
            return RangeFrame(h, *sensor_order_to_zones(body[RANGE_HEAD.size:], zones))
        d = np.frombuffer(body, dtype="<i2", count=zones, offset=RANGE_HEAD.size)
        s = np.frombuffer(body, dtype=np.uint8, count=zones, offset=RANGE_HEAD.size + 2 * zones)
        return RangeFrame(h, d, s)
    if h.type == HELLO:
        if len(body) != HELLO_BODY.size:
            raise FrameError(f"HELLO body of {len(body)} bytes, expected {HELLO_BODY.size}")
        uid, fa, fb, fc, proto, conf, alive, zones, rate, khz = HELLO_BODY.unpack(body)
        return Hello(h, uid, (fa, fb, fc), proto, conf, alive, zones, rate, khz)
    if h.type == HEALTH:
        up, avg, mx, free, n = HEALTH_HEAD.unpack_from(body)
        if len(body) != HEALTH_HEAD.size + n * HEALTH_SLOT.size:
            raise FrameError(f"HEALTH for {n} slots has {len(body)} body bytes")
        slots = tuple(SlotHealth(*HEALTH_SLOT.unpack_from(body, HEALTH_HEAD.size + i * HEALTH_SLOT.size))
                      for i in range(n))
        return Health(h, up, avg, mx, free, slots)
    if h.type == TEXT:
        return Text(h, body.decode("utf-8", errors="replace"))
    if h.type == REQUEST:
        if len(body) != 1:
            raise FrameError("REQUEST body must be one byte")
        return Request(h, body[0])
    raise FrameError(f"unknown packet type {h.type}")


def sensor_order_to_zones(raw: bytes, zones: int) -> tuple[np.ndarray, np.ndarray]:
    """VL53L5CX blocks (distance int16 quarter-mm, then target status) in the sensor's wire
    order -> ``(distance_mm (zones,) int16, status (zones,) uint8)`` in zone order.

    The sensor sends every 32-bit word big-endian (ST ULD swaps each 4-byte group before
    reading little-endian), so reversing each group of 4 bytes gives zone order; distances
    are then divided by 4 and negatives reported as 0, as the ULD does."""
    # One gather with a precomputed byte permutation does the word swaps of both blocks (this
    # runs for every frame: 600 a second).
    z = np.frombuffer(raw, dtype=np.uint8, count=3 * zones)[_SWAP32[zones]]
    d = np.maximum(z[: 2 * zones].view("<i2"), 0) >> 2
    return d, z[2 * zones :]


# Byte order of each 4-byte group reversed, over the distance and status blocks of 16 or 64 zones.
_SWAP32 = {n: (np.arange(3 * n).reshape(-1, 4)[:, ::-1]).reshape(-1) for n in (16, 64)}


def zones_to_sensor_order(distance_q: np.ndarray, status: np.ndarray) -> bytes:
    """Inverse of :func:`sensor_order_to_zones` for quarter-mm distances (tests, simulators)."""
    q = np.asarray(distance_q, dtype="<i2").view(np.uint8).reshape(-1, 4)[:, ::-1]
    s = np.asarray(status, dtype=np.uint8).reshape(-1, 4)[:, ::-1]
    return q.tobytes() + s.tobytes()


@dataclass
class DecoderStats:
    bytes: int = 0
    frames: int = 0
    crc_errors: int = 0
    malformed: int = 0
    resyncs: int = 0  # times bytes were discarded to find the next delimiter
    discarded_bytes: int = 0
    last_error: str = ""
    by_type: dict[int, int] = field(default_factory=dict)


class StreamDecoder:
    """Incremental decoder for one byte stream. Never raises on bad bytes; holds at most
    :data:`MAX_FRAME` bytes of an unfinished frame, discarding anything longer (an oversized
    or unterminated frame) until the next delimiter."""

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Packet]:
        """Packets completed by ``data``. Any bytes-like object is taken (a reader's ``memoryview``
        of its buffer, a ``bytearray``): the search for delimiters needs ``bytes``, so others are
        copied once here rather than failing with an AttributeError deep inside."""
        if not isinstance(data, bytes):
            data = bytes(data)
        self.stats.bytes += len(data)
        out: list[Packet] = []
        start = 0
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                self._append(data[start:])
                return out
            if self._buf or self._overflow:
                self._append(data[start:end])
                frame, overflow = bytes(self._buf), self._overflow
                self._buf.clear()
                self._overflow = False
            else:  # the common case: a whole frame inside this read, no copy into the buffer
                frame = data[start:end]
                overflow = len(frame) > MAX_FRAME
                if overflow:
                    self.stats.resyncs += 1
                    self.stats.discarded_bytes += len(frame)
            start = end + 1
            if overflow or not frame:
                continue
            try:
                pkt = decode_frame(frame)
            except FrameError as e:
                self.stats.last_error = str(e)
                if isinstance(e, CRCError):
                    self.stats.crc_errors += 1
                else:
                    self.stats.malformed += 1
                self.stats.resyncs += 1
                self.stats.discarded_bytes += len(frame) + 1
                continue
            self.stats.frames += 1
            t = pkt.header.type
            self.stats.by_type[t] = self.stats.by_type.get(t, 0) + 1
            out.append(pkt)

    def reset(self) -> None:
        """Drop the unfinished frame (the stream was cut, e.g. a port reopened); keep the counters."""
        if self._buf:
            self.stats.discarded_bytes += len(self._buf)
        self._buf.clear()
        self._overflow = False

    def _append(self, chunk: bytes) -> None:
        if self._overflow:
            self.stats.discarded_bytes += len(chunk)
            return
        if len(self._buf) + len(chunk) > MAX_FRAME:
            self._overflow = True
            self.stats.resyncs += 1
            self.stats.discarded_bytes += len(self._buf) + len(chunk)
            self._buf.clear()
            return
        self._buf += chunk
