"""DYNAMIXEL Protocol 2.0 on the wire: packets, byte stuffing, CRC-16 and a stream parser.

Pure Python, no I/O. Written from the ROBOTIS e-manual (Protocol 2.0):

* Instruction packet: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params... | CRC_L CRC_H``;
  status packet: the same with INST = 0x55 and an ERROR byte before the params.
  LEN counts INST (+ ERROR) + params + the two CRC bytes, after byte stuffing.
* Byte stuffing: inside INST..params, every ``FF FF FD`` gets an extra ``FD``; the
  receiver finds the header ignoring ``FF FF FD FD``, checks the CRC over the stuffed
  bytes, then removes the stuffing. Fast Sync/Bulk Read status packets are not stuffed.
* CRC-16: polynomial 0x8005 (x^16 + x^15 + x^2 + 1), initial value 0, not reflected,
  over everything from the first header byte to the last parameter byte.
* ERROR byte: bit 7 is the Alert bit (a hardware error is latched, see Hardware Error
  Status); bits 0..6 are an error number (:data:`ERROR_NAMES`).
"""
from __future__ import annotations

import dataclasses

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
MAX_PACKET_LENGTH = 1024  # LEN values above this are treated as noise (the SDK's buffer size)

# Instructions (e-manual "Instruction" table).
PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
CLEAR = 0x10
STATUS = 0x55
SYNC_READ = 0x82
SYNC_WRITE = 0x83
FAST_SYNC_READ = 0x8A
BULK_READ = 0x92
BULK_WRITE = 0x93
FAST_BULK_READ = 0x9A

INSTRUCTION_NAMES = {
    PING: "PING", READ: "READ", WRITE: "WRITE", REG_WRITE: "REG_WRITE", ACTION: "ACTION",
    FACTORY_RESET: "FACTORY_RESET", REBOOT: "REBOOT", CLEAR: "CLEAR", STATUS: "STATUS",
    SYNC_READ: "SYNC_READ", SYNC_WRITE: "SYNC_WRITE", FAST_SYNC_READ: "FAST_SYNC_READ",
    BULK_READ: "BULK_READ", BULK_WRITE: "BULK_WRITE", FAST_BULK_READ: "FAST_BULK_READ",
}

# Status packet ERROR field.
ERR_NONE = 0x00
ERR_RESULT_FAIL = 0x01
ERR_INSTRUCTION = 0x02
ERR_CRC = 0x03
ERR_DATA_RANGE = 0x04
ERR_DATA_LENGTH = 0x05
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07
ALERT = 0x80

ERROR_NAMES = {
    ERR_RESULT_FAIL: "result fail", ERR_INSTRUCTION: "instruction error", ERR_CRC: "CRC error",
    ERR_DATA_RANGE: "data range error", ERR_DATA_LENGTH: "data length error",
    ERR_DATA_LIMIT: "data limit error", ERR_ACCESS: "access error",
}


def _crc_table(poly: int = 0x8005) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16 (poly 0x8005, MSB first) of ``data``, continuing from ``crc``."""
    table = CRC_TABLE
    for b in data:
        crc = ((crc << 8) ^ table[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert an 0xFD after every ``FF FF FD`` in INST..params (the header must never recur)."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-2] == 0xFF and out[-3] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the stuffing that :func:`stuff` inserts (drop the FD after ``FF FF FD``)."""
    out = bytearray()
    i = 0
    n = len(body)
    while i < n:
        b = body[i]
        out.append(b)
        if b == 0xFD and i + 1 < n and body[i + 1] == 0xFD and len(out) >= 3 \
                and out[-2] == 0xFF and out[-3] == 0xFF:
            i += 1  # skip the stuffed byte
        i += 1
    return bytes(out)


def _frame(packet_id: int, body: bytes, stuffed: bool = True) -> bytes:
    body = stuff(body) if stuffed else body
    length = len(body) + 2
    head = HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    crc = crc16(head + body)
    return head + body + bytes((crc & 0xFF, crc >> 8))


def instruction_packet(packet_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete, stuffed instruction packet."""
    if not 0 <= packet_id <= 0xFE or packet_id == 0xFD:
        raise ValueError(f"packet_id: must be 0..252 or 254 (broadcast), got {packet_id}")
    return _frame(packet_id, bytes((instruction,)) + bytes(params))


def status_packet(servo_id: int, error: int, params: bytes = b"") -> bytes:
    """A complete, stuffed status packet (INST 0x55) from ``servo_id``."""
    return _frame(servo_id, bytes((STATUS, error)) + bytes(params))


def fast_status_packet(chunks, length: int | None = None) -> bytes:
    """The one status packet of a Fast Sync/Bulk Read, not stuffed (e-manual).

    ``chunks`` is a sequence of ``(error, servo_id, data)``. Each device appends
    ERROR, ID, data and a CRC; that CRC is the running CRC of the packet so far, so the
    last one is the packet's CRC. The header is ID 0xFE and LEN covers every chunk
    (``length`` overrides it: the LEN announced when some devices will not add theirs).
    """
    chunks = list(chunks)
    if length is None:
        length = 1 + sum(4 + len(data) for _, _, data in chunks)
    out = bytearray(HEADER + bytes((BROADCAST_ID, length & 0xFF, length >> 8, STATUS)))
    for error, servo_id, data in chunks:
        out += bytes((error, servo_id)) + bytes(data)
        crc = crc16(out)
        out += bytes((crc & 0xFF, crc >> 8))
    return bytes(out)


@dataclasses.dataclass(frozen=True)
class Packet:
    """A received packet; ``params`` are unstuffed. ``error`` is None for instructions."""

    packet_id: int
    instruction: int
    params: bytes
    error: int | None = None
    raw: bytes = b""
    arrival: float = 0.0  # time the header's first byte was read (caller's clock), s

    @property
    def name(self) -> str:
        return INSTRUCTION_NAMES.get(self.instruction, f"0x{self.instruction:02X}")


@dataclasses.dataclass(frozen=True)
class CrcMismatch:
    """A complete frame whose CRC did not match; ``packet_id`` as received (may be damaged)."""

    packet_id: int
    raw: bytes
    arrival: float = 0.0


class PacketParser:
    """Incremental Protocol 2.0 frame parser for a byte stream (either direction).

    ``feed(data, now)`` returns the :class:`Packet` and :class:`CrcMismatch` events that
    completed. Bytes that are not part of a frame are dropped and counted in
    ``discarded``. A frame with a bad CRC is reported and the search resumes one byte
    after its header, so a corrupted length cannot swallow the frames behind it.

    Args:
        unstuff_status: remove byte stuffing from status packets too (False for the
            unstuffed Fast Sync Read replies).
    """

    def __init__(self, unstuff_status: bool = True):
        self._buf = bytearray()
        self._times: list[tuple[int, float]] = []  # (buffer offset of a chunk, its arrival time)
        self.unstuff_status = unstuff_status
        self.discarded = 0

    def _drop(self, n: int, discarded: bool):
        if discarded:
            self.discarded += n
        first = self._time_at(n)
        del self._buf[:n]
        later = [(off - n, t) for off, t in self._times if off > n]
        self._times = ([(0, first)] if self._buf and not (later and later[0][0] == 0) else []) + later

    def _time_at(self, offset: int) -> float:
        """Arrival time of the chunk that holds byte ``offset`` of the buffer."""
        t = 0.0
        for off, tt in self._times:
            if off > offset:
                break
            t = tt
        return t

    def feed(self, data: bytes, now: float = 0.0) -> list:
        if data:
            self._times.append((len(self._buf), now))
            self._buf += data
        events = []
        buf = self._buf
        while True:
            start = buf.find(b"\xff\xff\xfd")
            if start < 0:
                # keep a possible partial header at the end
                keep = 2 if buf.endswith(b"\xff\xff") else 1 if buf.endswith(b"\xff") else 0
                if len(buf) > keep:
                    self._drop(len(buf) - keep, True)
                return events
            if start:
                self._drop(start, True)
            if len(buf) < 7:
                return events
            if buf[3] != 0x00 or buf[4] in (0xFD, 0xFF):
                # "FF FF FD FD" is stuffing, not a header; a bad reserved byte or ID is noise
                self._drop(1, True)
                continue
            length = buf[5] | (buf[6] << 8)
            if length < 3 or length > MAX_PACKET_LENGTH:
                self._drop(1, True)
                continue
            total = 7 + length
            if len(buf) < total:
                return events
            frame = bytes(buf[:total])
            arrival = self._time_at(0)
            crc = frame[-2] | (frame[-1] << 8)
            if crc16(frame[:-2]) != crc:
                events.append(CrcMismatch(frame[4], frame, arrival))
                self._drop(1, True)
                continue
            self._drop(total, False)
            instruction = frame[7]
            body = frame[8:-2]
            if instruction == STATUS:
                if self.unstuff_status:
                    body = unstuff(frame[7:-2])[1:]
                if not body:
                    self.discarded += total
                    continue
                events.append(Packet(frame[4], STATUS, bytes(body[1:]), body[0], frame, arrival))
            else:
                body = unstuff(frame[7:-2])[1:]
                events.append(Packet(frame[4], instruction, bytes(body), None, frame, arrival))


def wire_time(num_bytes: int, baudrate: int) -> float:
    """Seconds a UART needs for ``num_bytes`` at ``baudrate`` (8N1: 10 bits a byte)."""
    return num_bytes * 10.0 / baudrate


_OVERSAMPLING = 16  # samples a bit, as a UART receiver takes them


def collide(frames, baudrate: int) -> bytes:
    """What a UART receives when several devices transmit at once on the half-duplex line.

    The line is idle high; any device driving a 0 pulls it low (wired-AND), so the frames'
    bit streams (8N1: start bit 0, 8 data bits LSB first, stop bit 1) combine bitwise.
    The receiver resynchronises on each falling edge, samples every bit at its middle and
    delivers a byte with a bad stop bit as 0x00 (Linux, raw mode, a framing error).

    Args:
        frames: sequence of ``(start, data)``: each device's start time, s (relative to
            one another), and its bytes.
        baudrate: bit/s of every device and of the receiver.

    Returns:
        The bytes received, in order (identical frames with a skew under half a bit come
        through intact; anything else is garbled).
    """
    frames = [(float(t), bytes(d)) for t, d in frames]
    t0 = min(t for t, _ in frames)
    per_bit = _OVERSAMPLING
    offsets = [round((t - t0) * baudrate * per_bit) for t, _ in frames]
    total = max(o + 10 * per_bit * len(d) for o, (_, d) in zip(offsets, frames)) + 2 * per_bit
    line = bytearray(b"\x01" * total)
    zeros = bytes(per_bit)
    for offset, (_, data) in zip(offsets, frames):
        for n, byte in enumerate(data):
            base = offset + 10 * per_bit * n
            for bit in range(9):  # start bit, then the data bits; the stop bit is idle high
                if bit == 0 or not (byte >> (bit - 1)) & 1:
                    at = base + bit * per_bit
                    line[at:at + per_bit] = zeros
    out = bytearray()
    i, half = 0, per_bit // 2
    while True:
        i = line.find(0, i)
        if i < 0 or i + 9 * per_bit + half >= total:
            return bytes(out)
        if line[i + half]:  # a glitch shorter than half a bit: no start bit
            i += 1
            continue
        byte = sum(line[i + half + b * per_bit] << (b - 1) for b in range(1, 9))
        stop = line[i + half + 9 * per_bit]
        out.append(byte if stop else 0)
        i += half + 9 * per_bit  # look for the next start bit from the stop bit's middle
