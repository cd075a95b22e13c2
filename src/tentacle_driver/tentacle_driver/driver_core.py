"""The winch driver over dynamixel-sdk: set-up, the control cycle, safety, recovery.

Plain Python (no ROS). :class:`DriverCore` owns the port; :class:`ControlLoop` runs
its cycle at the configured rate in a thread and executes requests (homing, reboot)
between cycles, so only one thread ever touches the bus.

Each cycle: one SYNC_WRITE of every goal position, then one FAST_SYNC_READ (or
SYNC_READ) of a 14-byte indirect block per servo: Hardware Error Status, Present
Current, Velocity, Position, Input Voltage, Temperature. A failed group read is followed
by up to :data:`READ_RETRIES` READs of each servo it did not bring: a single lost status
packet costs nothing but the retry. A servo that nothing of a cycle brought an answer from
misses that cycle; after ``offline_after_failures`` such cycles in a row it is offline and is
pinged every ``reconnect_period_s``; when it answers again it is set up again and its turn
count is recovered. Every transaction of the set-up is retried the same way (up to
:data:`SETUP_ATTEMPTS` tries when its status packet is lost or corrupted). The reply timeout
follows the measured round trips, at least the configured figure (:mod:`.transport`).

A lost port (U2D2 unplugged, hub reset, the emulator's pty gone) is closed and reopened
by its path every :data:`PORT_RETRY_S` with a new port handler; each servo is then set
up again from scratch (a power-cycled servo has forgotten it) and holds the position it
came back at until a winch_commands newer than its return arrives.
"""
from __future__ import annotations

import dataclasses
import os
import queue
import stat
import termios
import threading
import time
from concurrent.futures import Future

import numpy as np
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead, GroupSyncWrite

from tentacle_model.commands import CommandError, clamp_to_limits, parse_winch_command
from tentacle_model.names import winch_names

from . import control_table as ct
from . import safety, scan
from .config import DriverConfig, goal_current_a
from .transport import BusPort, RoundTrips, TimedPacketHandler, check_latency_timer, read_latency_timer_ms, reply_floor_ms

# The block each cycle reads, through Indirect Address 1.. (one group read for all of it).
BLOCK_ITEMS = ("Hardware Error Status", "Present Current", "Present Velocity", "Present Position",
               "Present Input Voltage", "Present Temperature", "Bus Watchdog")
BLOCK_ADDRESS = ct.indirect_data_item(1).address
BLOCK_LENGTH = sum(ct.BY_NAME[n].size for n in BLOCK_ITEMS)

OK, WARN, ERROR = 0, 1, 2
REBOOT_WAIT_S = 0.2  # s before the first ping after REBOOT
SETUP_ATTEMPTS = 3  # tries of a servo's set-up, and of each of its transactions whose reply was lost
READ_RETRIES = 2    # READs of a servo after a group read that did not bring it, in the same cycle
LOST_REPLY = (COMM_RX_TIMEOUT, COMM_RX_CORRUPT)  # no (valid) status packet: worth another try
STALE_REPLY_WAIT_S = 0.05  # s before a second ping when the first named another model
PORT_RETRY_S = 0.25  # s between attempts to reopen a lost port (at most reconnect_period_s)
REOPEN_FAST_RETRY_S = 2.0  # for this long after reopening, silent servos are pinged every PORT_RETRY_S

# What a port that went away raises in the middle of a transaction: pyserial's
# SerialException (an OSError) from read/write/open, OSError from ioctls, and
# termios.error -- not an OSError -- from tcflush (the SDK's clearPort before every
# packet) or tcgetattr on a hung-up tty.
PORT_ERRORS = (OSError, termios.error)
UNIX98_PTY_SLAVE_MAJORS = range(136, 144)  # /dev/pts/N device majors (Linux)


class DriverError(RuntimeError):
    """The driver cannot run (port, wrong servo model...); the message says why."""


@dataclasses.dataclass
class ServoState:
    """What the driver knows of one winch servo (mutated by the loop thread only)."""

    name: str
    servo_id: int
    zero_offset: int
    direction: int
    online: bool = False
    firmware: int = 0
    turn_offset: int = 0           # added to raw Present Position (ticks)
    ticks: float | None = None     # continuous position, last good read
    hardware_error: int = 0
    failures: int = 0              # cycles in a row in which no read of it was answered
    comm_errors: int = 0           # all such cycles
    reads: int = 0                 # status reads of it in the cycles (group reads, their retries)
    missed_reads: int = 0          # ...that brought no valid status packet from it
    retries_recovered: int = 0     # retries that read it after a missed read, in the same cycle
    last_attempt: float = -1e9
    problem: str = "not set up yet"
    current_a: float = 0.0
    effort: float = 0.0
    velocity: float = 0.0
    voltage: float = 0.0
    temperature: int = 0
    overload: int = 0
    fresh: bool = False            # read in this cycle
    goal_ticks: int | None = None  # last goal written (continuous ticks)
    resume_after: float | None = None  # set up at (clock): commands received before are not followed
    resume_ticks: int = 0              # ...it holds this goal (its position then, ticks) until a newer one
    lost_at: float | None = None       # wall time it last stopped answering (or the port went)
    back_at: float | None = None       # wall time it was last set up again after that
    recoveries: int = 0
    goal_current: int = 0              # Goal Current(102) in current-based position mode, units
    bus_watchdog_fired: bool = False   # Bus Watchdog(98) read -1: it stopped, to be cleared and held again
    bus_watchdog_trips: int = 0

    @property
    def position(self) -> float:
        return safety.ticks_to_winch(self.ticks, self.zero_offset, self.direction)


@dataclasses.dataclass(frozen=True)
class WinchReading:
    name: str
    position: float   # rad
    velocity: float   # rad/s
    effort: float     # N m
    current: float    # A


class DriverCore:
    """The driver's logic on a real dynamixel-sdk port.

    Args:
        config: the driver configuration.
        winch_limits: (M, 2) allowed θ_A per winch, rad (the design's winch_limits).
        winch_radii: (M,) R^A per winch, m (the design's winch_radii): with ``tension_limit_n``
            they set each servo's Goal Current in current-based position mode.
        log: ``log(level, message)`` with level 'info' | 'warn' | 'error'.
        clock: monotonic seconds.
        wall_clock: seconds since the epoch, for the event times in the diagnostics.
    """

    def __init__(self, config: DriverConfig, winch_limits, winch_radii, log=None, clock=time.monotonic,
                 wall_clock=time.time):
        self.config = config
        self.limits = np.asarray(winch_limits, dtype=float)
        if self.limits.shape != (config.num_winches, 2):
            raise DriverError(f"winch_limits: need {config.num_winches} rows [lower, upper], got "
                              f"shape {self.limits.shape}")
        radii = np.asarray(winch_radii, dtype=float)
        if radii.shape != (config.num_winches,):
            raise DriverError(f"winch_radii: need {config.num_winches} values (m), got shape {radii.shape}")
        self.spec = ct.model_spec(config.model)
        self.names = winch_names(config.num_winches)
        self.servos = [ServoState(n, w.servo_id, w.zero_offset, w.direction,
                                  goal_current=round(goal_current_a(config, r) / self.spec.current_unit_a))
                       for n, w, r in zip(self.names, config.winches, radii)]
        self.mode = ct.WINCH_MODES[config.operating_mode]
        self.bus_watchdog_units = round(config.bus_watchdog / ct.BUS_WATCHDOG_UNIT_S)
        self.estop_reason = ""         # '' while no e-stop is engaged
        self.estop_at = None           # wall time it was engaged
        self.latency_timer_ms = None   # the port's, from sysfs (None: it has none; the config's figure)
        self.log = log or (lambda level, msg: None)
        self.clock = clock
        self.wall_clock = wall_clock
        self.port = None
        self._port_target = None       # what the port path led to when it was opened
        self._port_link = None         # the path's symlink identity then (None: not a link)
        self._port_device = None       # the device node's identity then (dev, inode, ctime)
        self._port_is_pty = False
        self.round_trips = RoundTrips(reply_floor_ms(config.usb_latency_timer_ms))
        self.packet = TimedPacketHandler(self.round_trips)
        self.use_fast_read = False
        self._command = None           # (angles (M,), received at)
        self._command_lock = threading.Lock()
        self._hold = None              # (M,) angles held after the watchdog fired
        self.watchdog_active = False
        self.last_clamp = None         # (time, message)
        self.last_reject = None
        self.commands_accepted = 0
        self.last_write_command_time = None  # receive time of the command in the last sync write
        self.last_write_time = None          # when that sync write was sent
        self._torque_limit = config.overload_current * self.spec.torque_constant_nm_per_a
        self.port_problem = ""         # '' while the port works
        self._port_retry = 0.0
        self._port_retry_period = min(PORT_RETRY_S, config.reconnect_period)
        self.port_lost_at = None       # wall time of the last port loss
        self.port_reopened_at = None   # wall time it was reopened after that (None while lost)
        self.port_losses = 0
        self._reopen_error = ""        # why the last reopening failed
        self._reopened_clock = None    # clock() when it was last reopened

    # -- set-up ----------------------------------------------------------------------------

    def open(self):
        """Open the port and set up every servo; a missing servo is offline, not fatal."""
        self._open_and_set_up(torque=True)
        if not any(s.online for s in self.servos) and not self.port_problem:
            self.log("error", "no servo answered at start-up; retrying every "
                              f"{self.config.reconnect_period} s")

    def configure(self):
        """Open the port and set up every servo with its torque off (a lifecycle node's configure).

        Raises :class:`DriverError` (the port closed again) when the port cannot be opened or
        fails during the set-up, when a servo is of another model, or when no servo answers;
        a servo that does not answer while another does is offline, pinged again once the
        control loop runs. :meth:`enable` then holds and enables them.
        """
        try:
            self._open_and_set_up(torque=False)
            if self.port_problem:
                raise DriverError(self.port_problem)
            if not any(s.online for s in self.servos):
                silent = "; ".join(f"ID {s.servo_id}: {s.problem}" for s in self.servos)
                self.close()  # the scan opens the port itself
                # "There is no status packet!" alone does not say a factory-fresh servo is at 57,600
                raise DriverError(f"no servo answered ({silent}); "
                                  + scan.mismatch_hint(self.config.port, self.config.baudrate, self.config.ids))
        except DriverError:
            self.close()
            raise

    def enable(self):
        """Hold every configured servo where it is now and enable its torque (lifecycle activate).

        Raises :class:`DriverError` when the port is lost (it is then closed).
        """
        if self.port is None or self.port_problem:
            raise DriverError(self.port_problem or "port: not open (configure first)")
        if self.estop_reason:
            raise DriverError(f"e-stop engaged ({self.estop_reason}): call ~/release first")
        self._release_port()
        try:
            for k, s in enumerate(self.servos):
                if s.online and not s.hardware_error:
                    self._hold_where_it_is(s, k)  # it may have moved since configure
        except PORT_ERRORS as exc:
            self._port_lost(exc, self.clock())
            problem = self.port_problem
            self.close()
            raise DriverError(problem) from None
        self._choose_read()

    def _hold_where_it_is(self, s: ServoState, k: int) -> bool:
        """Read where ``s`` is now, hold it there with torque on; a servo that fails to is offline
        (the loop's reconnect sets it up again). Returns whether it holds."""
        block = self._read_block(s)
        if block is not None:
            self._apply_block(s, block)
        try:
            return self._hold_and_enable(s, k)
        except _ServoFault as fault:
            s.online = False
            s.problem = f"enabling torque failed: {fault}"
            self.log("warn", f"{s.name} (ID {s.servo_id}): {s.problem}")
            return False

    def _open_and_set_up(self, torque: bool):
        try:
            self._open_port()
        except _PortFault as exc:
            raise DriverError(f"port: cannot open {self.config.port}{exc}") from None
        self._use_latency_timer()
        try:
            for s in self.servos:
                for _ in range(SETUP_ATTEMPTS):  # one lost reply must not cost a servo its start
                    if self._set_up(s, self.clock(), torque) or s.hardware_error:
                        break
        except PORT_ERRORS as exc:  # gone already: the cycle reopens it
            self._port_lost(exc, self.clock())
        self._tune_reply_wait()
        self._choose_read()

    def _open_port(self):
        """Open the configured path with a new port handler (raises :class:`_PortFault`).

        A new handler each time: the SDK marks its handler busy (``is_using``) for a
        transaction and clears that only when the transaction ends normally, so one that
        an error interrupted would leave every later packet refused with COMM_PORT_BUSY.
        """
        port = BusPort(self.config.port, self.round_trips.wait_ms)
        try:
            opened = port.setBaudRate(self.config.baudrate)
        except (*PORT_ERRORS, ValueError) as exc:  # pyserial: SerialException (an OSError), ValueError
            _close_quietly(port)
            raise _PortFault(f": {_error_text(exc)}") from None
        if not opened:
            raise _PortFault(f" at {self.config.baudrate} bit/s")
        self.port = port
        self._port_target = os.path.realpath(self.config.port)  # by path: a link may be re-made
        self._port_link = _link_identity(self.config.port)
        try:
            st = os.fstat(port.ser.fd)
            self._port_device = (st.st_dev, st.st_ino, st.st_ctime_ns)
            self._port_is_pty = os.major(st.st_rdev) in UNIX98_PTY_SLAVE_MAJORS
        except (OSError, AttributeError, TypeError):
            self._port_device, self._port_is_pty = None, self._port_target.startswith("/dev/pts/")
        self._sync_write = GroupSyncWrite(port, self.packet, ct.address("Goal Position"), 4)

    def _use_latency_timer(self):
        """The reply wait's floor from the port's own latency timer (raises DriverError, the port
        closed, when it is too long for the cycle); the config's figure where it has none."""
        latency = read_latency_timer_ms(self.config.port)
        self.latency_timer_ms = latency
        if latency is None:
            self.log("info", f"port {self.config.port}: no USB latency timer in sysfs (not a USB serial "
                             f"adapter); assuming usb_latency_timer_ms = {self.config.usb_latency_timer_ms:g}")
            return
        try:
            check_latency_timer(self.config.port, latency, 1.0 / self.config.rate_hz)
        except ValueError as exc:
            self.close()
            raise DriverError(str(exc)) from None
        self.round_trips.floor_ms = reply_floor_ms(latency)
        self.log("info", f"port {self.config.port}: USB latency timer {latency} ms, reply wait at least "
                         f"{self.round_trips.floor_ms:g} ms")

    def _path_changed(self) -> bool:
        """The port path now leads elsewhere, or its symlink was re-made, since it was opened."""
        return (os.path.realpath(self.config.port) != self._port_target
                or _link_identity(self.config.port) != self._port_link)

    def _may_reopen(self) -> bool:
        """A pseudo-terminal that went away never comes back, and its number is soon another
        program's (another emulator, a terminal): reopen a lost pty only through a path that now
        leads elsewhere or was re-made, or when its node is the very same pty (it did not go)."""
        if not self._port_is_pty or self._path_changed():
            return True
        try:
            st = os.stat(self.config.port)
        except OSError:
            return True  # nothing there: the open fails and says why
        return (st.st_dev, st.st_ino, st.st_ctime_ns) == self._port_device

    def _release_port(self):
        """Clear a busy flag left by an interrupted transaction.

        Only the loop thread uses the bus and one transaction ends before the next starts,
        so between transactions a set ``is_using`` can only be such a leftover.
        """
        if self.port is not None:
            self.port.is_using = False

    def _choose_read(self):
        mode = self.config.fast_sync_read
        online = [s for s in self.servos if s.online]
        self.use_fast_read = mode == "on" or (
            mode == "auto" and bool(online) and all(s.firmware >= ct.FAST_SYNC_READ_MIN_FIRMWARE for s in online))

    def _check(self, s: ServoState, what: str, result):
        comm, error = result[-2], result[-1]
        if comm != COMM_SUCCESS:
            raise _ServoFault(f"{what}: {self.packet.getTxRxResult(comm)}")
        if error & 0x7F:
            raise _ServoFault(f"{what}: {self.packet.getRxPacketError(error & 0x7F)}")
        return result[0] if len(result) == 3 else None

    def _retry(self, op, *args):
        """``op(port, *args)``, an SDK transaction, tried again while its status packet is lost
        (at most :data:`SETUP_ATTEMPTS` tries); returns its last result. Only for transactions
        that may run twice: reads, and writes of a value (writing it again changes nothing)."""
        for _ in range(SETUP_ATTEMPTS):
            result = op(self.port, *args)
            if result[-2] not in LOST_REPLY:
                break
        return result

    def _ask(self, s: ServoState, what: str, op, *args):
        """:meth:`_retry`, then :meth:`_check`: the value read, or raises :class:`_ServoFault`."""
        return self._check(s, what, self._retry(op, *args))

    def _write_if_different(self, s: ServoState, name: str, value: int):
        """EEPROM items are written only when they differ (their write cycles are finite)."""
        it = ct.BY_NAME[name]
        read = {1: self.packet.read1ByteTxRx, 2: self.packet.read2ByteTxRx, 4: self.packet.read4ByteTxRx}[it.size]
        write = {1: self.packet.write1ByteTxRx, 2: self.packet.write2ByteTxRx, 4: self.packet.write4ByteTxRx}[it.size]
        for _ in range(SETUP_ATTEMPTS):
            if self._ask(s, f"read {name}", read, s.servo_id, it.address) == value & ((1 << (8 * it.size)) - 1):
                return
            result = write(self.port, s.servo_id, it.address, value)
            if result[-2] not in LOST_REPLY:
                self._check(s, f"write {name} = {value}", result)
                return
            # its status packet was lost, not necessarily the write: read it again before
            # spending another write cycle of the EEPROM
        self._check(s, f"write {name} = {value}", result)

    def _set_up(self, s: ServoState, now: float, torque: bool = True) -> bool:
        """Ping, check the model, configure with torque off, then (``torque``) hold and enable torque."""
        s.last_attempt = now
        cfg = self.config
        try:
            model = self._ask(s, "ping", self.packet.ping, s.servo_id)
            if model != self.spec.model_number:
                # a reply that came after its timeout is read as the next packet's (a ping after a
                # failed attempt): let it arrive -- the SDK flushes the input before each packet --
                # and ask again before calling the servo another model
                time.sleep(STALE_REPLY_WAIT_S)
                model = self._ask(s, "ping", self.packet.ping, s.servo_id)
            if model != self.spec.model_number:
                raise DriverError(f"servo ID {s.servo_id}: model number {model}, but the config says "
                                  f"{cfg.model} ({self.spec.model_number})")
            s.firmware = self._ask(s, "read firmware", self.packet.read1ByteTxRx, s.servo_id, 6)
            s.hardware_error = self._ask(s, "read hardware error", self.packet.read1ByteTxRx, s.servo_id, 70)
            self._ask(s, "torque off", self.packet.write1ByteTxRx, s.servo_id, 64, 0)
            # a Bus Watchdog left armed or fired by a driver that died: goals are read-only until cleared
            self._ask(s, "clear bus watchdog", self.packet.write1ByteTxRx, s.servo_id, 98, 0)
            self._write_if_different(s, "Operating Mode", self.mode)
            self._write_if_different(s, "Drive Mode", 0)  # velocity-based profile; direction is ours
            self._write_if_different(s, "Return Delay Time", cfg.return_delay_time_us // 2)
            self._write_if_different(s, "Current Limit", round(cfg.current_limit / self.spec.current_unit_a))
            if self.mode == ct.CURRENT_BASED_POSITION_MODE:  # the firmware's cap on the tendon tension
                self._ask(s, "goal current", self.packet.write2ByteTxRx, s.servo_id, 102, s.goal_current)
            self._ask(s, "profile velocity", self.packet.write4ByteTxRx, s.servo_id, 112,
                      max(1, round(ct.rad_s_to_velocity_units(cfg.profile_velocity))))
            self._ask(s, "profile acceleration", self.packet.write4ByteTxRx, s.servo_id, 108,
                      max(1, round(ct.rad_s2_to_acceleration_units(cfg.profile_acceleration))))
            indirect = b"".join(a.to_bytes(2, "little") for a in _block_byte_addresses())
            self._ask(s, "indirect addresses", self.packet.writeTxRx, s.servo_id,
                      ct.indirect_address_item(1).address, len(indirect), list(indirect))
            block = next((b for b in (self._read_block(s) for _ in range(SETUP_ATTEMPTS)) if b is not None), None)
            if block is None:
                raise _ServoFault("read state: no answer")
            raw = block["Present Position"]
            reference = s.ticks if s.ticks is not None else s.zero_offset
            s.turn_offset = safety.unwrap_near(raw, reference)
            self._apply_block(s, block)
            if s.hardware_error:
                s.online = True
                s.problem = "hardware error: " + ct.describe_hardware_error(s.hardware_error)
                self.log("error", f"{s.name} (ID {s.servo_id}): {s.problem}; call ~/reboot to clear it")
                return False
            if not torque or self.estop_reason:
                s.online, s.failures, s.problem = True, 0, ""
                self.log("info", f"{s.name} (ID {s.servo_id}): set up with torque off, firmware "
                                 f"v{s.firmware}, θ_A = {s.position:+.3f} rad")
                return True
            return self._hold_and_enable(s, self.servos.index(s))
        except _ServoFault as fault:
            s.online = False
            s.problem = f"set-up failed: {fault}"
            self.log("warn", f"{s.name} (ID {s.servo_id}): {s.problem}")
            return False

    def _hold_and_enable(self, s: ServoState, k: int) -> bool:
        """Goal = where it is (clamped into the limits by :meth:`_goal_raw`), then torque on;
        raises :class:`_ServoFault`."""
        goal = self._goal_raw(s, k, s.position)
        self._ask(s, "goal position", self.packet.write4ByteTxRx, s.servo_id, 116, goal & 0xFFFFFFFF)
        self._ask(s, "torque on", self.packet.write1ByteTxRx, s.servo_id, 64, 1)
        if self.bus_watchdog_units:  # from now on a silent driver stops this servo
            self._ask(s, "arm bus watchdog", self.packet.write1ByteTxRx, s.servo_id, 98, self.bus_watchdog_units)
        s.bus_watchdog_fired = False
        s.online = True
        s.failures = 0
        s.problem = ""
        # its goal is where it is now until a command newer than this set-up arrives: one
        # that came while it was away (or before the watchdog took over) is not followed
        s.resume_after = self.clock()
        s.resume_ticks = s.goal_ticks  # in ticks: homing may change the zero meanwhile
        if self._hold is not None:
            self._hold[k] = np.nan  # back: hold where it is now
        if s.lost_at is None:
            self.log("info", f"{s.name} (ID {s.servo_id}): ready, firmware v{s.firmware}, θ_A = {s.position:+.3f} rad")
        else:
            s.back_at = self.wall_clock()
            s.recoveries += 1
            hold = safety.ticks_to_winch(s.goal_ticks, s.zero_offset, s.direction)  # the goal just written
            self.log("info", f"{s.name} (ID {s.servo_id}): back at {_stamp(s.back_at)} (lost at "
                             f"{_stamp(s.lost_at)}), set up again, firmware v{s.firmware}; holding "
                             f"θ_A = {hold:+.3f} rad until a new winch_commands")
        return True

    # -- commands --------------------------------------------------------------------------

    def set_command(self, names, positions, now: float | None = None) -> str:
        """Validate and clamp a command (raises :class:`tentacle_model.commands.CommandError`); returns a
        warning text when it was clamped, else ''."""
        now = self.clock() if now is None else now
        try:
            angles = parse_winch_command(names, positions, len(self.names))
        except CommandError as exc:
            self.last_reject = (now, str(exc))
            raise
        clamped, changed = clamp_to_limits(angles, self.limits)
        warning = ""
        if changed:
            warning = "winch_commands clamped to the winch limits: " + ", ".join(
                f"{self.names[i]} {angles[i]:+.3f} -> {clamped[i]:+.3f} rad" for i in changed)
            self.last_clamp = (now, warning)
        with self._command_lock:
            self._command = (clamped, now)
            self.commands_accepted += 1
        return warning

    def _targets(self, now: float):
        """Winch angle each servo should go to this cycle (before the overload rule)."""
        with self._command_lock:
            command = self._command
        if command is not None and now - command[1] <= self.config.command_timeout:
            if self.watchdog_active:
                self.log("info", "winch_commands resumed: following them again")
            self.watchdog_active = False
            self._hold = None
            return command[0], command[1]
        if self._hold is None:
            # NaN: not known yet, filled in with the servo's position once it is read
            self._hold = np.array([s.position if s.ticks is not None else np.nan for s in self.servos])
            if command is not None:
                self.watchdog_active = True
                self.log("warn", f"watchdog: no winch_commands for {self.config.command_timeout} s, "
                                 "holding position")
        return self._hold, None

    def _goal_raw(self, s: ServoState, k: int, angle: float) -> int:
        """The Goal Position register value for winch ``k`` at ``angle`` rad, clamped to its winch
        limits: every goal the driver writes (commands, holds, set-up, shutdown) comes through
        here, so this is the one clip before a motor, whatever the goal's origin (a command was
        already clamped on arrival, but a hold or the overload rule starts from the servo's
        present position, which may lie outside the limits)."""
        angle = float(np.clip(angle, self.limits[k, 0], self.limits[k, 1]))
        ticks = safety.winch_to_ticks(angle, s.zero_offset, s.direction)
        s.goal_ticks = ticks
        return safety.clamp_goal_ticks(ticks - s.turn_offset)

    # -- the cycle -------------------------------------------------------------------------

    def cycle(self, now: float | None = None) -> list[WinchReading]:
        """Write all goals, read all states; returns the winches read in this cycle."""
        now = self.clock() if now is None else now
        for s in self.servos:
            s.fresh = False  # only what this cycle reads is published
        targets, command_time = self._targets(now)
        targets = np.array(targets, dtype=float)
        for k, s in enumerate(self.servos):
            if np.isnan(targets[k]) and s.ticks is not None:
                targets[k] = self._hold[k] = s.position
        active = [k for k, s in enumerate(self.servos)
                  if s.online and not s.hardware_error and s.ticks is not None and not self.estop_reason]
        sw = self._sync_write
        sw.clearParam()
        for k in active:
            s = self.servos[k]
            if s.resume_after is not None:  # set up again: hold until a newer command
                if command_time is not None and command_time > s.resume_after:
                    s.resume_after = None
                else:
                    targets[k] = safety.ticks_to_winch(s.resume_ticks, s.zero_offset, s.direction)
            target = safety.limit_overloaded(float(targets[k]), s.position, s.overload)
            sw.addParam(s.servo_id, list((self._goal_raw(s, k, target) & 0xFFFFFFFF).to_bytes(4, "little")))
        try:
            if self.port_problem:
                self._reopen(now)
            else:
                self._release_port()
                if active:
                    self.last_write_time = self.clock()
                    sw.txPacket()
                    self.last_write_command_time = command_time
                self._read_all(now)
                self._rearm_fired_watchdogs()
                self._reconnect(now)
        except PORT_ERRORS as exc:  # the U2D2 (or the emulator's pty) went away
            self._port_lost(exc, now)
        self._tune_reply_wait()
        readings = []
        for s in self.servos:
            if s.fresh:
                readings.append(WinchReading(s.name, s.position, s.velocity, s.effort, s.current_a))
        return readings

    def _tune_reply_wait(self):
        """The reply timeout from the measured round trips (:mod:`.transport`)."""
        wait = self.round_trips.update()
        if self.port is not None:
            self.port.reply_wait_ms = wait

    def _read_all(self, now: float):
        online = [s for s in self.servos if s.online]
        for s in self.servos:
            s.fresh = False
        if not online:
            return
        group = GroupSyncRead(self.port, self.packet, BLOCK_ADDRESS, BLOCK_LENGTH)
        for s in online:
            group.addParam(s.servo_id)
        start = time.monotonic()
        try:
            result = group.fastSyncRead() if self.use_fast_read else group.txRxPacket()
        except IndexError:
            # dynamixel-sdk 4.1 indexes an empty reply when a stale status packet (a reply
            # that came after its timeout) is taken for the fast read's answer
            result = None
        if result == COMM_SUCCESS:
            self.round_trips.add(time.monotonic() - start)
        for s in online:
            s.reads += 1
            data = group.data_dict.get(s.servo_id)
            # a plain sync read's status packets come one per servo, in turn: those before a
            # missing one are good; a fast read's single packet is whole or nothing
            if result == COMM_SUCCESS or (not self.use_fast_read and data is not None and len(data) == BLOCK_LENGTH):
                self._apply_block(s, _decode_block(data))
                continue
            s.missed_reads += 1
            for _ in range(READ_RETRIES):  # at once: one lost status packet must not count
                s.reads += 1
                block = self._read_block(s)
                if block is not None:
                    s.retries_recovered += 1
                    self._apply_block(s, block)
                    break
                s.missed_reads += 1
            else:
                self._missed_cycle(s, now)

    def _missed_cycle(self, s: ServoState, now: float):
        """No read of this cycle brought ``s``: one more toward offline."""
        s.failures += 1
        s.comm_errors += 1
        if s.failures >= self.config.offline_after_failures:
            s.online = False
            s.lost_at = self.wall_clock()
            s.problem = (f"not answering ({s.failures} cycles in a row, each read tried "
                         f"{1 + READ_RETRIES} times) since {_stamp(s.lost_at)}")
            s.last_attempt = now
            self.log("error", f"{s.name} (ID {s.servo_id}): {s.problem}; the other servos carry on")
            self._choose_read()

    def _read_block(self, s: ServoState):
        data, comm, error = self.packet.readTxRx(self.port, s.servo_id, BLOCK_ADDRESS, BLOCK_LENGTH)
        if comm != COMM_SUCCESS or len(data) != BLOCK_LENGTH or error & 0x7F:
            return None
        return _decode_block(data)

    def _apply_block(self, s: ServoState, block: dict):
        s.failures = 0
        s.fresh = True
        s.ticks = block["Present Position"] + s.turn_offset
        s.velocity = safety.winch_velocity(block["Present Velocity"], s.direction)
        s.current_a, s.effort = safety.winch_torque(block["Present Current"], s.direction, self.spec)
        s.voltage = block["Present Input Voltage"] * ct.VOLTAGE_UNIT_V
        s.temperature = block["Present Temperature"]
        errors = block["Hardware Error Status"]
        if errors and not s.hardware_error:
            s.problem = "hardware error: " + ct.describe_hardware_error(errors)
            self.log("error", f"{s.name} (ID {s.servo_id}): {s.problem}; torque is off, "
                              "call ~/reboot to clear it")
        s.hardware_error = errors
        if block["Bus Watchdog"] == ct.BUS_WATCHDOG_ERROR and not s.bus_watchdog_fired:
            s.bus_watchdog_fired = True
            s.bus_watchdog_trips += 1
            self.log("error", f"{s.name} (ID {s.servo_id}): its Bus Watchdog fired (no instruction for "
                              f"{self.config.bus_watchdog:g} s): it stopped; clearing it and holding here")
        overload = safety.overload_direction(s.effort, self._torque_limit, s.overload)
        if overload and not s.overload:
            self.log("warn", f"{s.name} (ID {s.servo_id}): tendon overload, {s.current_a:+.2f} A "
                             f"({s.effort:+.2f} N m) above {self.config.overload_current} A; "
                             f"winding {'in' if overload > 0 else 'out'} further is refused")
        elif s.overload and not overload:
            self.log("info", f"{s.name} (ID {s.servo_id}): overload cleared")
        s.overload = overload

    def _rearm_fired_watchdogs(self):
        """A servo whose Bus Watchdog fired (the loop stalled, or another program held the bus)
        takes no goals until it is cleared: clear it, hold where it stopped, arm it again."""
        for k, s in enumerate(self.servos):
            if not (s.bus_watchdog_fired and s.online) or s.hardware_error or self.estop_reason:
                continue
            try:
                self._ask(s, "clear bus watchdog", self.packet.write1ByteTxRx, s.servo_id, 98, 0)
                self._hold_and_enable(s, k)
            except _ServoFault as fault:
                self.log("warn", f"{s.name} (ID {s.servo_id}): clearing its Bus Watchdog failed: {fault}")

    # -- e-stop ------------------------------------------------------------------------------

    def engage_estop(self, reason: str) -> str:
        """Torque off on every servo that answers, and keep it off until :meth:`release_estop`.

        Every servo is told, whatever the driver thinks of it (offline, faulted): an e-stop
        must not trust the bookkeeping. Returns what was done, for the caller's answer.
        """
        first = not self.estop_reason
        self.estop_reason = reason or "requested"
        if first:
            self.estop_at = self.wall_clock()
        if self.port is None or self.port_problem:
            return f"e-stop engaged ({self.estop_reason}); the port is {'lost' if self.port else 'closed'}: no servo told"
        self._release_port()
        told = []
        try:
            for s in self.servos:
                comm, error = self._retry(self.packet.write1ByteTxRx, s.servo_id, 64, 0)
                told.append(f"ID {s.servo_id} torque off" if comm == COMM_SUCCESS else
                            f"ID {s.servo_id} did not answer ({self.packet.getTxRxResult(comm)})")
        except PORT_ERRORS as exc:
            self._port_lost(exc, self.clock())
            told.append(self.port_problem)
        with self._command_lock:
            self._command = None  # nothing from before the e-stop is followed after it
        self.log("warn", f"e-stop engaged ({self.estop_reason}): " + "; ".join(told))
        return f"e-stop engaged ({self.estop_reason}): " + "; ".join(told)

    def release_estop(self, torque: bool) -> str:
        """Clear the e-stop; with ``torque`` (the driver active) each servo holds where it is now."""
        if not self.estop_reason:
            return "no e-stop engaged"
        was = self.estop_reason
        self.estop_reason, self.estop_at = "", None
        if not torque or self.port is None or self.port_problem:
            return f"e-stop released (was: {was}); torque stays off until the driver is active"
        self._release_port()
        done = []
        try:
            for k, s in enumerate(self.servos):
                if not s.online or s.hardware_error:
                    done.append(f"ID {s.servo_id}: {s.problem or 'hardware error'}, left off")
                elif self._hold_where_it_is(s, k):  # where the bands left it while it was off
                    done.append(f"ID {s.servo_id} holding θ_A = {s.position:+.3f} rad")
                else:
                    done.append(f"ID {s.servo_id}: {s.problem}")
        except PORT_ERRORS as exc:  # gone: the loop reopens it and sets the servos up again
            self._port_lost(exc, self.clock())
            done.append(self.port_problem)
        self.log("info", f"e-stop released (was: {was}): " + "; ".join(done))
        return "e-stop released: " + "; ".join(done)

    def _port_lost(self, exc, now: float):
        """The port failed (``exc``: the exception, or why as text): close it, reopen it later."""
        wall = self.wall_clock()
        reason = exc if isinstance(exc, str) else _error_text(exc)
        self.port_problem = f"port error: {reason}"
        self.port_lost_at, self.port_reopened_at = wall, None
        self.port_losses += 1
        self._reopen_error = ""
        self._port_retry = now - self._port_retry_period  # first try in the next cycle
        _close_quietly(self.port)
        for s in self.servos:
            s.fresh = False
            if s.online:
                s.online = False
                s.lost_at = wall
            s.last_attempt = now - self.config.reconnect_period  # pinged as soon as it reopens
            s.problem = f"port lost at {_stamp(wall)}: {self.port_problem}"
        self.log("error", f"port lost at {_stamp(wall)}: {self.port_problem}; reopening "
                          f"{self.config.port} every {self._port_retry_period:g} s")

    def _reopen(self, now: float):
        if now - self._port_retry < self._port_retry_period:
            return
        self._port_retry = now
        if not self._may_reopen():
            self._reopen_error = (f"{self.config.port} still leads to {self._port_target}, a pseudo-terminal "
                                  "that went away and whose number may now be another program's; waiting for "
                                  "the path to be re-made (a link to a new pty)")
            return
        try:
            self._open_port()
        except _PortFault as exc:  # not back yet
            self._reopen_error = f"cannot open {self.config.port}{exc}"
            return
        self.port_problem = ""
        self.port_reopened_at = self.wall_clock()
        self._reopened_clock = now
        self.log("info", f"port {self.config.port} reopened at {_stamp(self.port_reopened_at)} (lost at "
                         f"{_stamp(self.port_lost_at)}, {self.port_reopened_at - self.port_lost_at:.2f} s "
                         "before); setting the servos up again")
        for s in self.servos:
            s.problem = (f"port lost at {_stamp(self.port_lost_at)}, reopened at "
                         f"{_stamp(self.port_reopened_at)}; not answering yet")
        self._reconnect(now)

    def _reconnect(self, now: float):
        # just after the port came back, servos that are still booting are pinged more often
        fast = self._reopened_clock is not None and now - self._reopened_clock < REOPEN_FAST_RETRY_S
        period = self._port_retry_period if fast else self.config.reconnect_period
        due = [s for s in self.servos if not s.online and now - s.last_attempt >= period]
        if not due:
            return
        if self._path_changed():  # e.g. an emulator restarted: its link leads to a new pty
            self._port_lost(f"{self.config.port} was re-made: it now leads to "
                            f"{os.path.realpath(self.config.port)} (opened: {self._port_target})", now)
            return
        changed = False
        self._release_port()
        for s in due:
            model, comm, _ = self.packet.ping(self.port, s.servo_id)
            s.last_attempt = now
            if comm != COMM_SUCCESS:
                continue
            self.log("info", f"{s.name} (ID {s.servo_id}): answering again, setting it up")
            try:
                for _ in range(SETUP_ATTEMPTS):  # one lost reply must not cost it another period
                    if self._set_up(s, now):
                        changed = True
                        break
                    if s.hardware_error:
                        break
            except DriverError as exc:
                s.problem = str(exc)
                self.log("error", str(exc))
        if changed:
            self._choose_read()

    # -- requests ----------------------------------------------------------------------------

    def home(self) -> list[int]:
        """Take the present positions as zero offsets (θ_A = 0 there); returns them, ticks.

        Read afresh, so it works with torque off too (configured, not active: the lab turns each
        winch by hand until its tendon is just taut, then homes)."""
        if self.port is None or self.port_problem:
            raise DriverError(f"homing needs the port: {self.port_problem or 'not open (configure first)'}")
        self._release_port()
        for s in self.servos:
            block = self._read_block(s) if s.online and not s.hardware_error else None
            if block is not None:
                self._apply_block(s, block)
            s.fresh = block is not None
        bad = [f"{s.name} (ID {s.servo_id}): {s.problem or 'no reading'}" for s in self.servos
               if not s.online or s.hardware_error or not s.fresh]
        if bad:
            raise DriverError("homing needs every servo answering and healthy: " + "; ".join(bad))
        zeros = [int(round(s.ticks)) for s in self.servos]
        for s, z in zip(self.servos, zeros):
            s.zero_offset = z
        self.config = self.config.with_zero_offsets(zeros)
        with self._command_lock:
            self._command = None
        self._hold = np.zeros(len(self.servos))  # stay put until the next command
        self.log("info", f"homed: zero offsets {zeros} ticks")
        return zeros

    def reboot_faulted(self) -> str:
        """REBOOT every servo with a hardware error or offline; they come back via reconnect."""
        if self.port_problem:
            return (f"{self.port_problem} (lost at {_stamp(self.port_lost_at)}): nothing rebooted; "
                    "the servos are set up again when the port is back")
        done = []
        self._release_port()
        for s in self.servos:
            if s.online and not s.hardware_error:
                continue
            try:
                comm, _ = self.packet.reboot(self.port, s.servo_id)
            except PORT_ERRORS as exc:
                self._port_lost(exc, self.clock())
                return "; ".join(done + [self.port_problem])
            ok = comm == COMM_SUCCESS
            done.append(f"ID {s.servo_id} {'rebooted' if ok else 'did not answer the reboot'}")
            s.online = False
            s.hardware_error = 0
            s.problem = "rebooting"
            # first ping once it has had time to boot, then every reconnect_period
            s.last_attempt = self.clock() - self.config.reconnect_period + REBOOT_WAIT_S
        return "; ".join(done) if done else "every servo is healthy: nothing to reboot"

    def shutdown(self):
        """Leave the servos per ``on_shutdown``: holding (torque on) or torque off; close."""
        self.park()
        self.close()

    def close(self):
        """Close the port, telling the servos nothing (they keep their torque and goal)."""
        _close_quietly(self.port)
        self.port = None

    def park(self):
        """Leave the servos per ``on_shutdown``: holding where they are (torque on) or torque off."""
        if self.port is None:
            return
        self._release_port()
        try:
            for k, s in enumerate(self.servos):
                if not s.online or self.port_problem:
                    continue
                # each write tried until a status packet says it arrived: the last word to the servos
                if self.config.on_shutdown == "disable":
                    self._retry(self.packet.write1ByteTxRx, s.servo_id, 64, 0)
                elif s.ticks is not None and not s.hardware_error:
                    # held with nobody talking to it: its Bus Watchdog would stop it, so off
                    self._retry(self.packet.write1ByteTxRx, s.servo_id, 98, 0)
                    block = self._read_block(s)  # where it is now, not a cycle ago
                    if block is not None:
                        s.ticks = block["Present Position"] + s.turn_offset
                    goal = self._goal_raw(s, k, s.position)
                    self._retry(self.packet.write4ByteTxRx, s.servo_id, 116, goal & 0xFFFFFFFF)
        except PORT_ERRORS as exc:  # gone: nothing more can be told to the servos
            self.log("warn", f"shutdown: port error: {_error_text(exc)}")

    # -- diagnostics -----------------------------------------------------------------------

    def diagnostics(self, now: float | None = None) -> list[dict]:
        """One status per servo: level (OK/WARN/ERROR), message, values (strings)."""
        now = self.clock() if now is None else now
        stats = self.round_trips.stats
        rtt = ("unknown", "unknown") if stats is None else tuple(f"{v:.2f}" for v in stats)
        out = []
        for s in self.servos:
            back = s.back_at if s.back_at is not None and (s.lost_at is None or s.back_at >= s.lost_at) else None
            level, message = OK, "ok"
            if self.port_problem:
                message = (f"port lost at {_stamp(self.port_lost_at)}: {self.port_problem}; reopening "
                           f"{self.config.port} every {self._port_retry_period:g} s")
                level, message = ERROR, message + (f" ({self._reopen_error})" if self._reopen_error else "")
            elif not s.online:
                level, message = ERROR, s.problem or "offline"
            elif s.hardware_error:
                level, message = ERROR, s.problem
            elif self.estop_reason:
                level, message = WARN, (f"e-stop engaged at {_stamp(self.estop_at)} ({self.estop_reason}): "
                                        "torque off until ~/release")
            elif s.bus_watchdog_fired:
                level, message = WARN, "Bus Watchdog fired: stopped, being cleared"
            elif s.overload:
                level, message = WARN, "tendon overload: winding further refused"
            elif self.watchdog_active:
                level, message = WARN, "watchdog: no commands, holding position"
            elif s.failures:
                level, message = WARN, f"{s.failures} unanswered cycle(s) in a row"
            values = {
                "servo_id": str(s.servo_id), "online": str(s.online),
                "hardware_error_status": f"0x{s.hardware_error:02X}",
                "hardware_error": ct.describe_hardware_error(s.hardware_error) or "none",
                "present_current_a": f"{s.current_a:.3f}", "effort_nm": f"{s.effort:.3f}",
                "position_rad": f"{s.position:.4f}" if s.ticks is not None else "unknown",
                "input_voltage_v": f"{s.voltage:.1f}", "temperature_c": str(s.temperature),
                "comm_errors": str(s.comm_errors), "firmware": str(s.firmware),
                # the cycle's status reads of this servo: attempted, without a valid status
                # packet, and misses a retry of the same cycle made good
                "reads": str(s.reads), "missed_reads": str(s.missed_reads),
                "retries_recovered": str(s.retries_recovered),
                # the bus: transaction round trips (p50, p99) and the reply wait they give
                "rtt_p50_ms": rtt[0], "rtt_p99_ms": rtt[1],
                "reply_timeout_ms": f"{self.round_trips.wait_ms:.1f}",
                "fast_sync_read": str(self.use_fast_read),
                "usb_latency_timer_ms": (str(self.latency_timer_ms) if self.latency_timer_ms is not None else
                                         f"{self.config.usb_latency_timer_ms:g} (config: the port has none)"),
                # the servo's own safety: its mode, its tension cap, its watchdog, the e-stop
                "operating_mode": self.config.operating_mode,
                "goal_current_a": (f"{s.goal_current * self.spec.current_unit_a:.3f}"
                                   if self.mode == ct.CURRENT_BASED_POSITION_MODE else "not used"),
                "bus_watchdog_s": f"{self.config.bus_watchdog:g}", "bus_watchdog_trips": str(s.bus_watchdog_trips),
                "estop": f"engaged at {_stamp(self.estop_at)}: {self.estop_reason}" if self.estop_reason else "off",
                # what happened and when (UTC): the port's last loss and reopening, this
                # servo's last loss (port or not answering) and return (set up again)
                "port": f"lost: {self.port_problem[len('port error: '):]}" if self.port_problem else "open",
                "port_lost_at": _stamp(self.port_lost_at), "port_reopened_at": _stamp(self.port_reopened_at),
                "port_losses": str(self.port_losses),
                "lost_at": _stamp(s.lost_at), "back_at": _stamp(back), "recoveries": str(s.recoveries),
                "goal": ("holding its position since it was set up, until a new winch_commands"
                         if s.online and s.resume_after is not None else
                         "watchdog hold" if self.watchdog_active else "winch_commands" if s.online else "none"),
            }
            if self.last_clamp and now - self.last_clamp[0] < 5.0:
                values["last_clamp"] = self.last_clamp[1]
            if self.last_reject and now - self.last_reject[0] < 5.0:
                values["last_rejected_command"] = self.last_reject[1]
            out.append({"name": f"tentacle_driver: {s.name}", "hardware_id": f"dynamixel ID {s.servo_id}",
                        "level": level, "message": message, "values": values})
        return out


class _ServoFault(Exception):
    """One servo did not do what it was asked during set-up."""


class _PortFault(Exception):
    """The port could not be opened; the message continues 'cannot open PATH'."""


def _error_text(exc) -> str:
    if isinstance(exc, termios.error):  # args (errno, text), printed as a tuple otherwise
        return f"termios: [Errno {exc.args[0]}] {exc.args[1]}" if len(exc.args) == 2 else f"termios: {exc}"
    return str(exc) or type(exc).__name__


def _close_quietly(port):
    try:
        if port is not None and port.ser is not None:
            port.closePort()
    except Exception:  # already gone: closing cannot fail usefully
        pass


def _link_identity(path):
    """(inode, mtime, ctime) of ``path`` if it is a symlink (re-making it changes them), else None."""
    try:
        st = os.lstat(path)
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_ctime_ns) if stat.S_ISLNK(st.st_mode) else None


def _stamp(wall: float | None) -> str:
    """UTC time with milliseconds, e.g. 2026-03-01T12:00:01.234Z ('-' for None)."""
    if wall is None:
        return "-"
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(wall)) + f".{int(wall * 1000) % 1000:03d}Z"


def _block_byte_addresses() -> list[int]:
    return [a for n in BLOCK_ITEMS for a in range(ct.address(n), ct.address(n) + ct.BY_NAME[n].size)]


def _decode_block(data) -> dict:
    out, k = {}, 0
    for n in BLOCK_ITEMS:
        it = ct.BY_NAME[n]
        out[n] = it.decode(bytes(data[k:k + it.size]))
        k += it.size
    return out


class ControlLoop:
    """Runs :meth:`DriverCore.cycle` at the configured rate in its own thread.

    ``on_cycle(readings, stamp)`` gets each cycle's readings. :meth:`call` runs a
    function on the loop thread between cycles (bus access stays single-threaded).
    Cycle start times are kept (``starts``) for the period statistics.
    """

    def __init__(self, core: DriverCore, on_cycle=None, keep: int = 100000):
        self.core = core
        self.on_cycle = on_cycle or (lambda readings, t: None)
        self.period = 1.0 / core.config.rate_hz
        self._requests: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread = None
        self.starts: list[float] = []
        self.keep = keep
        self.error = None

    def start(self):
        self._thread = threading.Thread(target=self._run, name="driver-loop", daemon=True)
        self._thread.start()

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def call(self, fn, timeout: float = 5.0):
        """Run ``fn()`` on the loop thread; returns its result or raises its exception."""
        future: Future = Future()
        self._requests.put((fn, future))
        return future.result(timeout)

    def _run(self):
        next_start = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_start:
                time.sleep(next_start - now)
                now = time.monotonic()
            if len(self.starts) < self.keep:
                self.starts.append(now)
            while not self._requests.empty():
                fn, future = self._requests.get_nowait()
                try:
                    future.set_result(fn())
                except Exception as exc:  # handed to the caller
                    future.set_exception(exc)
            try:
                readings = self.core.cycle(now)
                self.on_cycle(readings, now)
            except Exception as exc:  # a bug must not leave the servos uncommanded silently
                if repr(exc) != repr(self.error):
                    self.core.log("error", f"control cycle failed: {exc!r}")
                self.error = exc
            next_start += self.period
            if next_start < time.monotonic() - self.period:
                next_start = time.monotonic()  # overran by more than a period: do not burst
