"""A Protocol 2.0 servo bus on a pseudo-terminal: the rig's servos for dry runs and tests.

:class:`BusEmulator` opens a pty (raw mode) and answers on it like a chain of XM430s on
a U2D2: it parses instruction packets (header search, stuffing, CRC-16), runs them on
:class:`~tentacle_sim.servo.EmulatedServo` control tables and writes status packets
back, each after the servo's Return Delay Time and after its wire time at the baud rate
(10 bits a byte), so the host sees the timing of the real bus. A servo only hears the
host when the port's baud (read from the pty's termios) matches its Baud Rate register; a
port speed that is no standard termios rate (a custom divisor) is heard by none.

As on an XM430, a WRITE to ID(7) or Baud Rate(8) is answered from the old ID at the old
baud, and from the next packet on the servo is known by its new ID and hears only the new
baud. Servos that share an ID all act on a packet sent to it and all answer: their
status packets collide on the half-duplex line and the host reads garbage.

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
import math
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

LOAD_STEP_S = 0.010  # s, longest step between load evaluations while a current cap is active

FAULT_COMMANDS = {
    "offline ID": "the servo stops answering (and hearing) the bus",
    "online ID": "it is back (it kept its state)",
    "hardware_error ID BITS": "latch Hardware Error Status bits, e.g. 0x20 overload",
    "late ID SECONDS": "add SECONDS before each reply of the servo (0 clears)",
    "turn ID TICKS": "turn the horn by hand to TICKS (true shaft angle; refused while torque is on)",
    "corrupt PROBABILITY": "flip one byte of each status packet with this probability",
    "corrupt_next N": "flip one byte in each of the next N status packets",
}

_BAUD_OF_TERMIOS = {getattr(termios, f"B{rate}"): rate for rate in
                    (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
                     1000000, 1152000, 2000000, 2500000, 3000000, 3500000, 4000000)
                    if hasattr(termios, f"B{rate}")}


class BusEmulator:
    """Emulated servos on a pseudo-terminal.

    The servos are units wired to one bus (:attr:`units`, in the order of ``ids``); the bus
    knows each by its present ID register, so a WRITE to ID(7) or a FACTORY_RESET re-keys
    :attr:`servos`. Two units at one ID both act on what is sent to it and answer together:
    their status packets collide on the half-duplex line (:func:`protocol.collide`).

    Args:
        ids: the servos' IDs at power-up, one unit each (wiring order).
        model: servo model (:data:`control_table.MODELS`).
        baudrate: the servos' configured baud rate (their Baud Rate register), bit/s.
        positions: initial shaft angle per power-up ID, ticks (true multi-turn frame; default 0).
        firmware_version: reported firmware; below 45 there is no Fast Sync Read.
        load_model: optional object with ``currents(shaft_ticks) -> {id: A}`` (e.g.
            :class:`~tentacle_sim.tendon_load.TendonLoad`), evaluated as the servos move;
            keyed by each unit's power-up ID (its place on the bus), whatever its ID now.
        boot_time_s: how long a servo stays silent after REBOOT / FACTORY_RESET, s.
        seed: for the corruption faults and the collisions' bit skew.
    """

    def __init__(self, ids=(1, 2), model: str = "XM430-W350", baudrate: int = 1_000_000,
                 positions: dict | None = None, firmware_version: int = 48, load_model=None,
                 boot_time_s: float = 0.05, seed: int | None = None, history: int = 2000):
        baud_register = {v: k for k, v in ct.BAUD_RATES.items()}.get(int(baudrate))
        if baud_register is None:
            raise ValueError(f"baudrate: must be one of {sorted(ct.BAUD_RATES.values())}, got {baudrate}")
        if not all(0 <= i <= p.MAX_ID for i in ids):
            raise ValueError(f"ids: must be servo IDs 0..252, got {list(ids)}")
        now = time.monotonic()
        positions = positions or {}
        self.labels = [int(i) for i in ids]
        self.units = [EmulatedServo(i, model, baud_register, positions.get(i, 0.0), firmware_version, now)
                      for i in self.labels]
        self.load_model = load_model
        self.boot_time_s = boot_time_s
        self.offline: set[int] = set()            # unit indices
        self.reply_delay: dict[int, float] = {}   # unit index -> s
        self.corrupt_probability = 0.0
        self.corrupt_count = 0
        self._rng = random.Random(seed)
        self._booting: dict[int, float] = {}      # unit index -> silent until, s
        self._lock = threading.RLock()
        self._parser = p.PacketParser()
        self.history = collections.deque(maxlen=history)  # (time, instruction name, packet id)
        self.stats = collections.Counter()
        self._master = self._slave = None
        self._thread = None
        self._stop = threading.Event()
        self.port = None
        self._bus_free_at = 0.0  # when the last packet (either way) leaves the wire

    @property
    def servos(self) -> dict:
        """{present ID: servo}; of units sharing an ID the first wired (see :attr:`units`)."""
        out = {}
        for s in self.units:
            out.setdefault(s.servo_id, s)
        return out

    def _at(self, servo_id: int) -> list:
        """Indices of the units whose ID register is ``servo_id`` now."""
        return [k for k, s in enumerate(self.units) if s.servo_id == servo_id]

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
        """The servo at ``servo_id`` now, advanced to now (hold :attr:`lock` while using it
        from another thread); ValueError if none has that ID."""
        with self._lock:
            self._require(servo_id)
            self._advance(time.monotonic())
            return self.units[self._at(servo_id)[0]]

    @property
    def lock(self):
        return self._lock

    def advance_now(self):
        """Every servo advanced to now (the Bus Watchdog and motion up to date)."""
        with self._lock:
            self._advance(time.monotonic())

    def set_offline(self, servo_id: int, offline: bool = True):
        with self._lock:
            for k in self._require(servo_id):
                (self.offline.add if offline else self.offline.discard)(k)

    def turn_by_hand(self, servo_id: int, ticks: float):
        """Set the true shaft angle (ticks), as a hand turning the horn: only with torque off
        (a torqued servo holds against a hand); Present Position follows at the next read."""
        with self._lock:
            units = [self.units[k] for k in self._require(servo_id)]
            if any(s.torque_on for s in units):
                raise ValueError(f"turn: ID {servo_id} has torque on: a hand cannot turn its horn")
            self._advance(time.monotonic())
            for s in units:
                s.position = float(ticks)
                s.velocity = 0.0

    def raise_hardware_error(self, servo_id: int, bits: int):
        with self._lock:
            units = self._require(servo_id)
            self._advance(time.monotonic())
            for k in units:
                self.units[k].raise_hardware_error(bits)

    def set_reply_delay(self, servo_id: int, seconds: float):
        with self._lock:
            for k in self._require(servo_id):
                self.reply_delay[k] = max(0.0, float(seconds))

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

        expected = {"offline": 1, "online": 1, "hardware_error": 2, "late": 2, "corrupt": 1, "corrupt_next": 1,
                    "turn": 2}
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
        elif verb == "turn":
            self.turn_by_hand(arg(0, int, "ID"), arg(1, float, "TICKS"))
        elif verb == "corrupt":
            self.set_corruption(arg(0, float, "PROBABILITY"))
        else:
            self.corrupt_next(arg(0, int, "N"))
        return " ".join(words)

    def _require(self, servo_id: int) -> list:
        units = self._at(servo_id)
        if not units:
            raise ValueError(f"ID: no servo {servo_id} on the bus (IDs {sorted(self.servos)})")
        return units

    # -- the bus ---------------------------------------------------------------------------

    def _host_baud(self):
        """The host's baud rate from the pty's termios, or None when it is no standard
        speed (a custom divisor, BOTHER): a rate no servo's UART can be assumed to match."""
        try:
            speed = termios.tcgetattr(self._slave)[5]
        except termios.error:
            return None
        return _BAUD_OF_TERMIOS.get(speed)

    def _advance(self, now: float):
        """Every servo up to ``now``; a mode-5 servo under a position-dependent load is
        advanced in steps of :data:`LOAD_STEP_S`, so that its current cap meets the load."""
        if self.load_model is not None:
            t = min(s._last for s in self.units)
            while t + LOAD_STEP_S < now and any(s.torque_on and s.current_cap_a() < math.inf
                                                for s in self.units):
                t += LOAD_STEP_S
                self._advance_to(t)
        self._advance_to(now)

    def _advance_to(self, now: float):
        for s in self.units:
            s.advance(now)
        if self.load_model is not None:
            currents = self.load_model.currents({i: s.position for i, s in zip(self.labels, self.units)})
            for i, s in zip(self.labels, self.units):
                s.load_current_a = currents[i]
                s._refresh(now)

    def _hears(self, k: int, host_baud, now: float) -> bool:
        """Unit ``k`` receives what the host sends (right baud, powered, booted)."""
        if k in self.offline or self._booting.get(k, 0.0) > now:
            return False
        return host_baud is not None and host_baud == self.units[k].baudrate

    def _hearing(self, host_baud, now: float) -> list:
        return [k for k in range(len(self.units)) if self._hears(k, host_baud, now)]

    def _run(self):
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], LOAD_STEP_S)
            except (OSError, ValueError):
                return
            if not ready:
                with self._lock:  # a servo's firmware runs whether or not the host talks
                    self._advance(time.monotonic())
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
        # wire times at the host's rate (nobody hears an unknown one, so nobody answers)
        baud = host_baud or self.units[0].baudrate
        now = time.monotonic()
        # half duplex: a packet starts on the wire once it was sent and the bus is free
        start = max(event.arrival, self._bus_free_at)
        end_of_instruction = max(now, start + p.wire_time(len(event.raw), baud))
        with self._lock:
            self._advance(end_of_instruction)
            hearing = self._hearing(host_baud, end_of_instruction)
            if isinstance(event, p.CrcMismatch):
                self.stats["crc_errors"] += 1
                self.history.append((now, "CRC_ERROR", event.packet_id))
                replies = []
                if event.packet_id != p.BROADCAST_ID:
                    replies = self._together(baud, [
                        _one(k, p.status_packet(event.packet_id, p.ERR_CRC | self.units[k].alert()))
                        for k in hearing if self.units[k].servo_id == event.packet_id])
            else:
                self.stats["instructions"] += 1
                self.history.append((now, event.name, event.packet_id))
                for k in hearing:  # what the Bus Watchdog counts as communication
                    if event.packet_id in (p.BROADCAST_ID, self.units[k].servo_id):
                        self.units[k].heard(end_of_instruction)
                replies = self._execute(event, host_baud, end_of_instruction)
        self._bus_free_at = self._send(replies, end_of_instruction, baud)

    def _delay(self, k: int) -> float:
        return self.units[k].return_delay_s + self.reply_delay.get(k, 0.0)

    def _together(self, baud: int, answers) -> list:
        """The replies of units that answer in the same slot (one ID): one reply, or the
        bytes their colliding status packets leave on the line.

        ``answers``: each unit's reply list (empty when it stays silent). Each unit starts
        after its Return Delay Time plus a skew of up to one bit (the units' UARTs share
        no bit clock), drawn from the seeded generator.
        """
        answers = [a for a in answers if a]
        if len(answers) <= 1:
            return answers[0] if answers else []
        self.stats["collisions"] += 1
        first = min(self._delay(a[0][1][0][0]) for a in answers)
        frames = [(self._delay(a[0][1][0][0]) - first + self._rng.random() / baud, a[0][0]) for a in answers]
        garbled = p.collide(frames, baud)
        k = min((a[0][1][0][0] for a in answers), key=self._delay)
        return [(garbled, [(k, len(garbled))])] if garbled else []

    def _send(self, replies, start: float, baud: int):
        """Write each reply when its last byte would have left the bus.

        ``replies``: ``(packet, segments)`` with ``segments`` the ``(unit index, n_bytes)``
        each unit puts on the wire in turn (one segment, or one per servo of a fast read).
        """
        t = start
        for packet, segments in replies:
            for k, n_bytes in segments:
                t += self._delay(k) + p.wire_time(n_bytes, baud)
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

    def _status(self, k: int, error: int, params: bytes = b"", is_read: bool = False,
                level: int | None = None, servo_id: int | None = None):
        """Unit ``k``'s status packet, if its Status Return Level sends one (``servo_id``:
        the ID it answers from, when that is not its ID register now)."""
        s = self.units[k]
        level = s.mem[68] if level is None else level
        if level == 0 or (level == 1 and not is_read):
            return []
        return _one(k, p.status_packet(s.servo_id if servo_id is None else servo_id, error | s.alert(), params))

    def _execute(self, pk: p.Packet, host_baud, now: float):
        """The replies to instruction ``pk`` (host at ``host_baud``, None: unknown), executed at ``now``."""
        inst, params, target = pk.instruction, pk.params, pk.packet_id
        hearing = self._hearing(host_baud, now)
        baud = host_baud or self.units[0].baudrate
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE, p.BULK_READ, p.FAST_BULK_READ, p.BULK_WRITE):
            if target != p.BROADCAST_ID:
                return self._together(baud, [self._status(k, p.ERR_INSTRUCTION)
                                             for k in hearing if self.units[k].servo_id == target])
            return self._group(pk, hearing, baud, now)
        if target == p.BROADCAST_ID:
            replies = []
            for servo_id in sorted({self.units[k].servo_id for k in hearing}):
                # each ID answers in its own slot; units sharing one collide there
                outs = [self._unicast(k, inst, params, now, broadcast=True)
                        for k in hearing if self.units[k].servo_id == servo_id]
                if inst == p.PING:
                    replies += self._together(baud, outs)
            return replies
        return self._together(baud, [self._unicast(k, inst, params, now, broadcast=False)
                                     for k in hearing if self.units[k].servo_id == target])

    def _unicast(self, k: int, inst: int, params: bytes, now: float, broadcast: bool):
        s = self.units[k]
        if inst == p.PING:
            if params:
                return self._status(k, p.ERR_DATA_LENGTH)
            info = s.get("Model Number").to_bytes(2, "little") + bytes((s.get("Firmware Version"),))
            return _one(k, p.status_packet(s.servo_id, s.alert(), info))  # always answered
        if inst == p.READ:
            if len(params) != 4:
                return self._status(k, p.ERR_DATA_LENGTH, is_read=True)
            error, data = s.read(params[0] | params[1] << 8, params[2] | params[3] << 8)
            return [] if broadcast else self._status(k, error, data, is_read=True)
        if inst in (p.WRITE, p.REG_WRITE):
            if len(params) < 3:
                return self._status(k, p.ERR_DATA_LENGTH)
            address, data = params[0] | params[1] << 8, params[2:]
            # a write that changes Status Return Level is answered per the old one, and one
            # that changes the ID from the old ID (the new one holds from the next packet)
            level, old_id = s.mem[68], s.servo_id
            error = s.write(address, data, now) if inst == p.WRITE else s.reg_write(address, data)
            return self._status(k, error, level=level, servo_id=old_id)
        if inst == p.ACTION:
            old_id = s.servo_id
            return self._status(k, s.action(now) if not params else p.ERR_DATA_LENGTH, servo_id=old_id)
        if inst == p.REBOOT:
            if params:
                return self._status(k, p.ERR_DATA_LENGTH)
            reply = self._status(k, p.ERR_NONE)
            s.reboot(now + self.boot_time_s)
            self._booting[k] = now + self.boot_time_s
            return reply
        if inst == p.FACTORY_RESET:
            return self._factory_reset(k, params, now, broadcast)
        if inst == p.CLEAR:
            if bytes(params) != b"\x01\x44\x58\x4c\x22":
                return self._status(k, p.ERR_DATA_RANGE if params[:1] != b"\x01" else p.ERR_DATA_LENGTH)
            return self._status(k, s.clear_multi_turn(now))
        return self._status(k, p.ERR_INSTRUCTION)

    def _factory_reset(self, k: int, params: bytes, now: float, broadcast: bool):
        s = self.units[k]
        if len(params) != 1:
            return self._status(k, p.ERR_DATA_LENGTH)
        if broadcast and params[0] == 0xFF:
            return []  # firmware >= 42 ignores a broadcast "reset all"
        if params[0] not in (0xFF, 0x01, 0x02):
            return self._status(k, p.ERR_DATA_RANGE)
        reply = self._status(k, p.ERR_NONE)  # from the old ID, at the old baud
        s.factory_reset(params[0], now + self.boot_time_s)  # "reset all": ID 1 at 57,600
        self._booting[k] = now + self.boot_time_s
        return reply

    def _group(self, pk: p.Packet, hearing: list, baud: int, now: float):
        inst, params = pk.instruction, pk.params
        at = collections.defaultdict(list)  # ID -> hearing units there now
        for k in hearing:
            at[self.units[k].servo_id].append(k)
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE):
            if len(params) < 4:
                return []
            address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            body = params[4:]
            if inst == p.SYNC_WRITE:
                if length == 0 or len(body) % (length + 1):
                    return []  # malformed: nobody can tell where its data starts
                for j in range(0, len(body), length + 1):
                    for k in at.get(body[j], ()):
                        self.units[k].write(address, body[j + 1:j + 1 + length], now)
                return []
            requests = [(i, address, length) for i in body]
        elif inst in (p.BULK_READ, p.FAST_BULK_READ):
            if len(params) % 5:
                return []
            requests = [(params[j], params[j + 1] | params[j + 2] << 8, params[j + 3] | params[j + 4] << 8)
                        for j in range(0, len(params), 5)]
        else:  # BULK_WRITE
            j = 0
            while j + 5 <= len(params):
                i, address, length = params[j], params[j + 1] | params[j + 2] << 8, params[j + 3] | params[j + 4] << 8
                data = params[j + 5:j + 5 + length]
                if len(data) != length:
                    return []
                for k in at.get(i, ()):
                    self.units[k].write(address, data, now)
                j += 5 + length
            return []
        if inst in (p.FAST_SYNC_READ, p.FAST_BULK_READ):
            return self._fast_read(requests, at, baud)
        replies = []
        for i, address, length in requests:
            outs = []
            for k in at.get(i, ()):
                error, data = self.units[k].read(address, length)
                outs.append(_one(k, p.status_packet(i, error | self.units[k].alert(), data)))
            replies += self._together(baud, outs)
        return replies

    def _fast_read(self, requests, at: dict, baud: int):
        """One packet that the servos build in turn: the first present one sends the header,
        whose LEN announces every requested servo (so a missing one leaves it short). Units
        sharing a requested ID each build their version of the packet: they collide."""
        variants = [[]]  # each: the (error, id, data, unit) chunks one combination puts on the wire
        for i, address, length in requests:
            units = [k for k in at.get(i, ()) if self.units[k].firmware_version >= ct.FAST_SYNC_READ_MIN_FIRMWARE]
            if not units:
                continue  # missing, or older firmware that does not know the instruction: silent
            chunks = []
            for k in units:
                s = self.units[k]
                error, data = s.read(address, length)
                chunks.append((error | s.alert(), i, data if not error else bytes(length), k))
            variants = [v + [c] for v in variants for c in chunks[:1]] + \
                [v + [c] for v in variants[:1] for c in chunks[1:]]
        if not variants[0]:
            return []
        announced = 1 + sum(4 + ln for _, _, ln in requests)
        outs = []
        for chunks in variants:
            packet = p.fast_status_packet([c[:3] for c in chunks], announced)
            segments = [(k, 4 + len(data)) for _, _, data, k in chunks]
            segments[0] = (segments[0][0], segments[0][1] + 8)
            outs.append([(packet, segments)])
        if len(outs) == 1:
            return outs[0]
        replies = self._together(baud, [[(o[0][0], [(o[0][1][0][0], len(o[0][0]))])] for o in outs])
        return replies


def _one(k: int, packet: bytes):
    """A reply that unit ``k`` puts on the wire alone."""
    return [(packet, [(k, len(packet))])]
