"""A Protocol 2.0 servo bus on a pseudo-terminal: the rig's servos for dry runs and tests.

:class:`BusEmulator` opens a pty (raw mode) and answers on it like a chain of XM430s on
a U2D2: it parses instruction packets (header search, stuffing, CRC-16), runs them on
:class:`~tentacle_sim.servo.EmulatedServo` control tables and writes status packets
back, each after the servo's Return Delay Time and after its wire time at the baud rate
(10 bits a byte), so the host sees the timing of the real bus. A servo only hears the
host when the port's baud (read from the pty's termios) matches its Baud Rate register.

Instructions: PING (also broadcast), READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET,
REBOOT, CLEAR, SYNC_READ, SYNC_WRITE, FAST_SYNC_READ (firmware >= 45), BULK_READ,
BULK_WRITE, FAST_BULK_READ. Status packets follow Status Return Level; broadcast
instructions other than PING and the reads get none.

Faults (:meth:`BusEmulator.command` takes them as text, see :data:`FAULT_COMMANDS`): a
servo drops off the bus, corrupted status bytes, hardware-error bits, late replies.
Emulator choices where the manual is silent: in a sync/bulk read every present servo
answers in turn even when one before it is missing (a fast read then comes back short);
a packet with a bad CRC addressed to one servo gets a CRC-error status; an instruction
with the wrong number of parameters gets a data length error.
"""
from __future__ import annotations

import collections
import os
import random
import select
import termios
import threading
import time
import tty

from tentacle_driver import control_table as ct
from . import protocol as p
from .servo import EmulatedServo

FAULT_COMMANDS = {
    "offline ID": "the servo stops answering (and hearing) the bus",
    "online ID": "it is back (it kept its state)",
    "hardware_error ID BITS": "latch Hardware Error Status bits, e.g. 0x20 overload",
    "late ID SECONDS": "add SECONDS before each reply of the servo (0 clears)",
    "corrupt PROBABILITY": "flip one byte of each status packet with this probability",
    "corrupt_next N": "flip one byte in each of the next N status packets",
}

_BAUD_OF_TERMIOS = {getattr(termios, f"B{rate}"): rate for rate in
                    (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
                     1000000, 1152000, 2000000, 2500000, 3000000, 3500000, 4000000)
                    if hasattr(termios, f"B{rate}")}


class BusEmulator:
    """Emulated servos on a pseudo-terminal.

    Args:
        ids: servo IDs on the bus.
        model: servo model (:data:`control_table.MODELS`).
        baudrate: the servos' configured baud rate (their Baud Rate register), bit/s.
        positions: initial shaft angle per ID, ticks (true multi-turn frame; default 0).
        firmware_version: reported firmware; below 45 there is no Fast Sync Read.
        load_model: optional object with ``currents(shaft_ticks) -> {id: A}`` (e.g.
            :class:`~tentacle_sim.tendon_load.TendonLoad`), evaluated as the servos move.
        boot_time_s: how long a servo stays silent after REBOOT / FACTORY_RESET, s.
        seed: for the corruption faults.
    """

    def __init__(self, ids=(1, 2), model: str = "XM430-W350", baudrate: int = 1_000_000,
                 positions: dict | None = None, firmware_version: int = 48, load_model=None,
                 boot_time_s: float = 0.05, seed: int | None = None, history: int = 2000):
        baud_register = {v: k for k, v in ct.BAUD_RATES.items()}.get(int(baudrate))
        if baud_register is None:
            raise ValueError(f"baudrate: must be one of {sorted(ct.BAUD_RATES.values())}, got {baudrate}")
        if len(set(ids)) != len(ids) or not all(0 <= i <= p.MAX_ID for i in ids):
            raise ValueError(f"ids: must be distinct servo IDs 0..252, got {list(ids)}")
        now = time.monotonic()
        positions = positions or {}
        self.servos = {int(i): EmulatedServo(int(i), model, baud_register, positions.get(i, 0.0),
                                             firmware_version, now) for i in ids}
        self.load_model = load_model
        self.boot_time_s = boot_time_s
        self.offline: set[int] = set()
        self.reply_delay: dict[int, float] = {}
        self.corrupt_probability = 0.0
        self.corrupt_count = 0
        self._rng = random.Random(seed)
        self._booting: dict[int, float] = {}
        self._lock = threading.RLock()
        self._parser = p.PacketParser()
        self.history = collections.deque(maxlen=history)  # (time, instruction name, packet id)
        self.stats = collections.Counter()
        self._master = self._slave = None
        self._thread = None
        self._stop = threading.Event()
        self.port = None
        self._warned_baud = False
        self._bus_free_at = 0.0  # when the last packet (either way) leaves the wire

    # -- life cycle ----------------------------------------------------------------------

    def open(self) -> str:
        """Create the pty and start answering; returns the port path for the host."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing before the host configures it
        self.port = os.ttyname(self._slave)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="bus-emulator", daemon=True)
        self._thread.start()
        return self.port

    def close(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()

    # -- faults and inspection -------------------------------------------------------------

    def servo(self, servo_id: int) -> EmulatedServo:
        """The servo, advanced to now (hold :attr:`lock` while using it from another thread)."""
        with self._lock:
            s = self.servos[servo_id]
            self._advance(time.monotonic())
            return s

    @property
    def lock(self):
        return self._lock

    def set_offline(self, servo_id: int, offline: bool = True):
        with self._lock:
            self._require(servo_id)
            (self.offline.add if offline else self.offline.discard)(servo_id)

    def raise_hardware_error(self, servo_id: int, bits: int):
        with self._lock:
            self._require(servo_id)
            self._advance(time.monotonic())
            self.servos[servo_id].raise_hardware_error(bits)

    def set_reply_delay(self, servo_id: int, seconds: float):
        with self._lock:
            self._require(servo_id)
            self.reply_delay[servo_id] = max(0.0, float(seconds))

    def set_corruption(self, probability: float):
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"corrupt: probability must be in [0, 1], got {probability}")
        self.corrupt_probability = probability

    def corrupt_next(self, count: int):
        if count < 0:
            raise ValueError(f"corrupt_next: N must be >= 0, got {count}")
        self.corrupt_count = count

    def command(self, text: str) -> str:
        """Apply one fault command (:data:`FAULT_COMMANDS`); returns what was done."""
        words = text.split()
        if not words:
            raise ValueError("fault command: empty; known: " + "; ".join(FAULT_COMMANDS))
        verb, args = words[0], words[1:]

        def arg(i, kind, what):
            try:
                return kind(args[i], 0) if kind is int else kind(args[i])
            except (IndexError, ValueError):
                raise ValueError(f"fault command {text!r}: {what} must be a {kind.__name__}") from None

        expected = {"offline": 1, "online": 1, "hardware_error": 2, "late": 2, "corrupt": 1, "corrupt_next": 1}
        if verb not in expected:
            raise ValueError(f"fault command {text!r}: unknown verb {verb!r}; known: " + "; ".join(FAULT_COMMANDS))
        if len(args) != expected[verb]:
            raise ValueError(f"fault command {text!r}: {verb} takes {expected[verb]} argument(s)")
        if verb in ("offline", "online"):
            self.set_offline(arg(0, int, "ID"), verb == "offline")
        elif verb == "hardware_error":
            self.raise_hardware_error(arg(0, int, "ID"), arg(1, int, "BITS"))
        elif verb == "late":
            self.set_reply_delay(arg(0, int, "ID"), arg(1, float, "SECONDS"))
        elif verb == "corrupt":
            self.set_corruption(arg(0, float, "PROBABILITY"))
        else:
            self.corrupt_next(arg(0, int, "N"))
        return " ".join(words)

    def _require(self, servo_id: int):
        if servo_id not in self.servos:
            raise ValueError(f"ID: no servo {servo_id} on the bus (IDs {sorted(self.servos)})")

    # -- the bus ---------------------------------------------------------------------------

    def _host_baud(self):
        try:
            speed = termios.tcgetattr(self._slave)[5]
        except termios.error:
            return None
        return _BAUD_OF_TERMIOS.get(speed)

    def _advance(self, now: float):
        for s in self.servos.values():
            s.advance(now)
        if self.load_model is not None:
            currents = self.load_model.currents({i: s.position for i, s in self.servos.items()})
            for i, current in currents.items():
                self.servos[i].load_current_a = current
                self.servos[i]._refresh(now)

    def _hears(self, servo_id: int, host_baud, now: float) -> bool:
        s = self.servos.get(servo_id)
        if s is None or servo_id in self.offline:
            return False
        if self._booting.get(servo_id, 0.0) > now:
            return False
        return host_baud is None or host_baud == s.baudrate

    def _run(self):
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            now = time.monotonic()
            for event in self._parser.feed(data, now):
                try:
                    self._handle(event)
                except OSError:
                    return

    def _handle(self, event):
        host_baud = self._host_baud()
        if host_baud is None and not self._warned_baud:
            self._warned_baud = True  # a non-standard speed: every servo is assumed to match
        baud = host_baud or next(iter(self.servos.values())).baudrate
        now = time.monotonic()
        # half duplex: a packet starts on the wire once it was sent and the bus is free
        start = max(event.arrival, self._bus_free_at)
        end_of_instruction = max(now, start + p.wire_time(len(event.raw), baud))
        with self._lock:
            self._advance(end_of_instruction)
            if isinstance(event, p.CrcMismatch):
                self.stats["crc_errors"] += 1
                self.history.append((now, "CRC_ERROR", event.packet_id))
                replies = []
                if event.packet_id != p.BROADCAST_ID and self._hears(event.packet_id, host_baud, now):
                    s = self.servos[event.packet_id]
                    replies = _one(event.packet_id, p.status_packet(event.packet_id, p.ERR_CRC | s.alert()))
            else:
                self.stats["instructions"] += 1
                self.history.append((now, event.name, event.packet_id))
                replies = self._execute(event, host_baud, end_of_instruction)
        self._bus_free_at = self._send(replies, end_of_instruction, baud)

    def _send(self, replies, start: float, baud: int):
        """Write each reply when its last byte would have left the bus.

        ``replies``: ``(packet, segments)`` with ``segments`` the ``(servo_id, n_bytes)``
        each servo puts on the wire in turn (one segment, or one per servo of a fast read).
        """
        t = start
        for packet, segments in replies:
            for servo_id, n_bytes in segments:
                s = self.servos[servo_id]
                t += s.return_delay_s + self.reply_delay.get(servo_id, 0.0) + p.wire_time(n_bytes, baud)
            self._write_at(t, packet)
        return t

    def _write_at(self, when: float, packet: bytes):
        delay = when - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        packet = self._maybe_corrupt(packet)
        os.write(self._master, packet)
        self.stats["replies"] += 1

    def _maybe_corrupt(self, packet: bytes) -> bytes:
        hit = False
        if self.corrupt_count > 0:
            self.corrupt_count -= 1
            hit = True
        elif self.corrupt_probability and self._rng.random() < self.corrupt_probability:
            hit = True
        if not hit:
            return packet
        self.stats["corrupted"] += 1
        data = bytearray(packet)
        i = self._rng.randrange(len(data))
        data[i] ^= self._rng.randrange(1, 256)
        return bytes(data)

    # -- instructions ----------------------------------------------------------------------

    def _status(self, s: EmulatedServo, error: int, params: bytes = b"", is_read: bool = False,
                level: int | None = None):
        level = s.mem[68] if level is None else level
        if level == 0 or (level == 1 and not is_read):
            return []
        return _one(s.servo_id, p.status_packet(s.servo_id, error | s.alert(), params))

    def _execute(self, pk: p.Packet, host_baud, now: float):
        inst, params, target = pk.instruction, pk.params, pk.packet_id
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE, p.BULK_READ, p.FAST_BULK_READ, p.BULK_WRITE):
            if target != p.BROADCAST_ID:
                if self._hears(target, host_baud, now):
                    return self._status(self.servos[target], p.ERR_INSTRUCTION)
                return []
            return self._group(pk, host_baud, now)
        if target == p.BROADCAST_ID:
            ids = [i for i in sorted(self.servos) if self._hears(i, host_baud, now)]
            replies = []
            for i in ids:
                out = self._unicast(self.servos[i], inst, params, now, broadcast=True)
                if inst == p.PING:
                    replies += out
            return replies
        if not self._hears(target, host_baud, now):
            return []
        return self._unicast(self.servos[target], inst, params, now, broadcast=False)

    def _unicast(self, s: EmulatedServo, inst: int, params: bytes, now: float, broadcast: bool):
        if inst == p.PING:
            if params:
                return self._status(s, p.ERR_DATA_LENGTH)
            info = s.get("Model Number").to_bytes(2, "little") + bytes((s.get("Firmware Version"),))
            return _one(s.servo_id, p.status_packet(s.servo_id, s.alert(), info))  # always answered
        if inst == p.READ:
            if len(params) != 4:
                return self._status(s, p.ERR_DATA_LENGTH, is_read=True)
            error, data = s.read(params[0] | params[1] << 8, params[2] | params[3] << 8)
            return [] if broadcast else self._status(s, error, data, is_read=True)
        if inst in (p.WRITE, p.REG_WRITE):
            if len(params) < 3:
                return self._status(s, p.ERR_DATA_LENGTH)
            address, data = params[0] | params[1] << 8, params[2:]
            level = s.mem[68]  # a write that changes Status Return Level is answered per the old one
            error = s.write(address, data, now) if inst == p.WRITE else s.reg_write(address, data)
            return self._status(s, error, level=level)
        if inst == p.ACTION:
            return self._status(s, s.action(now) if not params else p.ERR_DATA_LENGTH)
        if inst == p.REBOOT:
            if params:
                return self._status(s, p.ERR_DATA_LENGTH)
            reply = self._status(s, p.ERR_NONE)
            s.reboot(now + self.boot_time_s)
            self._booting[s.servo_id] = now + self.boot_time_s
            return reply
        if inst == p.FACTORY_RESET:
            if len(params) != 1:
                return self._status(s, p.ERR_DATA_LENGTH)
            if broadcast and params[0] == 0xFF:
                return []  # firmware >= 42 ignores a broadcast "reset all"
            old_id = s.servo_id
            reply = self._status(s, p.ERR_NONE) if params[0] in (0xFF, 0x01, 0x02) else \
                self._status(s, p.ERR_DATA_RANGE)
            if params[0] in (0xFF, 0x01, 0x02):
                s.factory_reset(params[0], now + self.boot_time_s)
                self._booting[old_id] = now + self.boot_time_s
                if s.servo_id != old_id:  # "reset all" gives the servo ID 1
                    self.servos.pop(old_id)
                    self.servos[s.servo_id] = s
                    self._booting[s.servo_id] = now + self.boot_time_s
            return reply
        if inst == p.CLEAR:
            if bytes(params) != b"\x01\x44\x58\x4c\x22":
                return self._status(s, p.ERR_DATA_RANGE if params[:1] != b"\x01" else p.ERR_DATA_LENGTH)
            return self._status(s, s.clear_multi_turn(now))
        return self._status(s, p.ERR_INSTRUCTION)

    def _group(self, pk: p.Packet, host_baud, now: float):
        inst, params = pk.instruction, pk.params
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE):
            if len(params) < 4:
                return []
            address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            body = params[4:]
            if inst == p.SYNC_WRITE:
                if length == 0 or len(body) % (length + 1):
                    return []  # malformed: nobody can tell where its data starts
                for k in range(0, len(body), length + 1):
                    i = body[k]
                    if self._hears(i, host_baud, now):
                        self.servos[i].write(address, body[k + 1:k + 1 + length], now)
                return []
            requests = [(i, address, length) for i in body]
        elif inst in (p.BULK_READ, p.FAST_BULK_READ):
            if len(params) % 5:
                return []
            requests = [(params[k], params[k + 1] | params[k + 2] << 8, params[k + 3] | params[k + 4] << 8)
                        for k in range(0, len(params), 5)]
        else:  # BULK_WRITE
            k = 0
            while k + 5 <= len(params):
                i, address, length = params[k], params[k + 1] | params[k + 2] << 8, params[k + 3] | params[k + 4] << 8
                data = params[k + 5:k + 5 + length]
                if len(data) != length:
                    return []
                if self._hears(i, host_baud, now):
                    self.servos[i].write(address, data, now)
                k += 5 + length
            return []
        fast = inst in (p.FAST_SYNC_READ, p.FAST_BULK_READ)
        replies, chunks = [], []
        for i, address, length in requests:
            if not self._hears(i, host_baud, now):
                continue
            s = self.servos[i]
            if fast and s.firmware_version < ct.FAST_SYNC_READ_MIN_FIRMWARE:
                continue  # older firmware does not know the instruction: it stays silent
            error, data = s.read(address, length)
            if fast:
                chunks.append((error | s.alert(), i, data if not error else bytes(length)))
            else:
                replies += _one(i, p.status_packet(i, error | s.alert(), data))
        if not chunks:
            return replies
        # One packet that the servos build in turn: the first present one sends the header,
        # whose LEN announces every requested servo (so a missing one leaves it short).
        announced = 1 + sum(4 + ln for _, _, ln in requests)
        packet = p.fast_status_packet(chunks, announced)
        segments = [(i, 4 + len(data)) for _, i, data in chunks]
        segments[0] = (segments[0][0], segments[0][1] + 8)
        return [(packet, segments)]


def _one(servo_id: int, packet: bytes):
    return [(packet, [(servo_id, len(packet))])]
