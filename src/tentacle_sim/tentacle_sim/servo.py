"""One emulated XM430: its control table with the firmware's rules, and its motion.

Semantics taken from the e-manual and modelled here:

* EEPROM items (addresses < 64) are locked while Torque Enable is 1 (access error);
  read-only items reject writes (access error); a write that covers only part of an item
  is a data length error; values outside an item's range are a data range error; Goal
  Position outside the position limits in position mode, and goal current / velocity /
  PWM above their limits, are a data limit error. A write is checked in full before any
  byte of it is applied. Reserved bytes inside the table read as 0 and reject writes.
* Indirect Data n reads and writes the byte that Indirect Address n points at.
* Goal Position is followed with a velocity-based trapezoidal profile: Profile Velocity
  (0 = as fast as the motor goes, at most Velocity Limit and the no-load speed) and
  Profile Acceleration (0 = unlimited).
* Extended position mode counts turns; a reboot (and a mode change) keeps only the
  angle within one turn, as the firmware does: Present Position restarts in 0..4095
  (plus Homing Offset).
* Bus Watchdog (98, 1..127 x 20 ms) watches only while Torque Enable is 1: once no
  instruction packet reached the servo (addressed to it, or broadcast) for longer than
  that, the servo stops where it is (goal := present, velocity 0, as with a zero profile),
  Bus Watchdog reads -1, and a write to Goal PWM / Current / Velocity / Position is a data
  range error until 0 is written to Bus Watchdog. Emulator choices where the manual is
  silent: the host cannot write -1 itself, and while the error stands only 0 is accepted.
* Current-based position control (mode 5, multi-turn like mode 4): |Goal Current| caps
  the motor current. A tendon load that needs more than the cap to wind further stalls the
  shaft there; a load above the cap back-drives it (at the motor's speed-torque slope:
  no-load speed x excess / stall current) until the load is down to the cap. Present
  Current then saturates at the cap, and the overload error never comes (the motor never
  draws more than the cap).
* Hardware errors (Hardware Error Status, 70) that are enabled in Shutdown (63) turn
  torque off and latch until REBOOT; every status packet then carries the Alert bit.
  A persistent load above the stall current for 1 s raises the overload error.
"""
from __future__ import annotations

import math

from tentacle_driver import control_table as ct
from . import protocol as p

_T = ct.BY_NAME
_STEP = 0.001  # s, integration step of the motion
WATCHDOG_UNIT_S = 0.020  # Bus Watchdog(98) unit
WATCHDOG_ERROR = -1      # Bus Watchdog(98) after it fired
GOAL_ITEMS = ("Goal PWM", "Goal Current", "Goal Velocity", "Goal Position")
CURRENT_BASED_POSITION_MODE = 5


class EmulatedServo:
    """The control table and motion of one servo on the emulated bus.

    Args:
        servo_id: its ID (0..252).
        model: a :data:`control_table.MODELS` name.
        baud_register: initial Baud Rate(8) value.
        position_ticks: initial shaft angle, encoder ticks (continuous, multi-turn).
        firmware_version: reported at address 6 and in PING.
        now: the bus clock at power-up, s.
    """

    def __init__(self, servo_id: int, model: str = "XM430-W350", baud_register: int = 3,
                 position_ticks: float = 0.0, firmware_version: int = 48, now: float = 0.0):
        self.spec = ct.model_spec(model)
        self.firmware_version = firmware_version
        self.mem = bytearray(ct.TABLE_SIZE)
        self.position = float(position_ticks)  # true shaft angle, ticks
        self.load_current_a = 0.0             # set by the bus's load model
        self._factory_defaults(servo_id, baud_register)
        self._power_up(now)

    # -- memory --------------------------------------------------------------------------

    def get(self, name: str) -> int:
        it = _T[name]
        return it.decode(self.mem[it.address:it.address + it.size])

    def _set(self, name: str, value: int):
        it = _T[name]
        self.mem[it.address:it.address + it.size] = it.encode(value)

    @property
    def servo_id(self) -> int:
        return self.mem[_T["ID"].address]

    @property
    def torque_on(self) -> bool:
        return self.mem[64] == 1

    @property
    def hardware_error(self) -> int:
        return self.mem[70]

    @property
    def baudrate(self) -> int:
        return ct.BAUD_RATES[self.mem[8]]

    @property
    def return_delay_s(self) -> float:
        return self.mem[9] * ct.RETURN_DELAY_UNIT_S

    def alert(self) -> int:
        """The Alert bit for the ERROR field of this servo's status packets."""
        return p.ALERT if self.hardware_error else 0

    def _factory_defaults(self, servo_id: int, baud_register: int, keep: tuple = ()):
        kept = {name: self.get(name) for name in keep}
        for it in ct.ITEMS:
            self.mem[it.address:it.address + it.size] = it.encode(it.initial)
        self._set("Model Number", self.spec.model_number)
        self._set("Firmware Version", self.firmware_version)
        for name, value in self.spec.initial.items():
            self._set(name, value)
        self._set("Goal Current", self.get("Current Limit"))
        self._set("ID", servo_id)
        self._set("Baud Rate", baud_register)
        for name, value in kept.items():
            self._set(name, value)

    def _reset_ram(self):
        for it in ct.ITEMS:
            if it.area == ct.RAM and it.access == ct.RW:
                self.mem[it.address:it.address + it.size] = it.encode(it.initial)
        self._set("Goal Current", self.get("Current Limit"))
        self._set("Goal PWM", self.get("PWM Limit"))
        self._set("Hardware Error Status", 0)
        self._set("Registered Instruction", 0)

    def _power_up(self, now: float):
        """Boot: RAM to initial values, multi-turn count lost, hardware errors cleared."""
        self._reset_ram()
        self._registered = None
        self._overload_since = None
        self._last = now
        self._boot_time = now
        self._last_heard = now
        self.velocity = 0.0          # ticks/s
        # Present Position = position + turn_base + Homing Offset; after boot it is in 0..4095
        self.turn_base = -TICKS * math.floor(self.position / TICKS)
        self.goal = self.position    # true-angle goal, ticks
        self._refresh(now)

    def reboot(self, now: float):
        self._power_up(now)

    def factory_reset(self, option: int, now: float) -> int:
        """Instruction FACTORY_RESET; returns the error number."""
        if option not in (0xFF, 0x01, 0x02):
            return p.ERR_DATA_RANGE
        keep = {0xFF: (), 0x01: ("ID",), 0x02: ("ID", "Baud Rate")}[option]
        # 0xFF resets the ID to 1 and the baud to 57,600 (value 1), as on a new servo
        self._factory_defaults(1, 1, keep)
        self._power_up(now)
        return p.ERR_NONE

    # -- motion --------------------------------------------------------------------------

    def _limits(self):
        speed_units = self.get("Profile Velocity")
        vmax_units = self.get("Velocity Limit")
        if speed_units:
            vmax_units = min(speed_units, vmax_units)
        vmax = min(ct.velocity_units_to_ticks_s(vmax_units),
                   self.spec.no_load_speed_rpm / 60.0 * TICKS)
        acc_units = self.get("Profile Acceleration")
        amax = ct.acceleration_units_to_ticks_s2(acc_units) if acc_units else math.inf
        return vmax, amax

    def heard(self, now: float):
        """An instruction packet for this servo (or broadcast) arrived at ``now`` (s)."""
        self._last_heard = max(self._last_heard, now)

    def watchdog_deadline(self):
        """Bus clock time (s) at which Bus Watchdog fires without another packet, or None."""
        units = self.get("Bus Watchdog")
        if not self.torque_on or units <= 0:
            return None
        return self._last_heard + units * WATCHDOG_UNIT_S

    def advance(self, now: float):
        """Move along the profile up to ``now`` (s), the Bus Watchdog firing on the way."""
        deadline = self.watchdog_deadline()
        if deadline is not None and deadline < now:
            self._move(max(deadline, self._last))
            self._watchdog_stop()
        self._move(now)

    def _watchdog_stop(self):
        # stop at once (profile treated as 0): hold the present angle
        self.goal = self.position
        self.velocity = 0.0
        self._set("Goal Position", round(self.position + self.turn_base) + self.get("Homing Offset"))
        self._set("Bus Watchdog", WATCHDOG_ERROR)

    def _move(self, now: float):
        if now - self._last <= 0:
            return
        moving = self.torque_on and self.mode_follows_position()
        if moving:
            vmax, amax = self._limits()
            t = self._last
            while t < now - 1e-12:
                dt = min(_STEP, now - t)
                if not self._current_capped(dt):
                    self._step(dt, vmax, amax)
                t += dt
        else:
            self.velocity = 0.0
        self._check_overload(now)
        self._last = now
        self._refresh(now)

    def current_cap_a(self) -> float:
        """The motor current the firmware allows, A: |Goal Current| in mode 5, else inf."""
        if self.mem[11] != CURRENT_BASED_POSITION_MODE:
            return math.inf
        return abs(self.get("Goal Current")) * self.spec.current_unit_a

    def _current_capped(self, dt: float) -> bool:
        """Mode 5 against the tendon load over ``dt`` s: True if the cap decided the motion."""
        cap, load = self.current_cap_a(), self.load_current_a
        if abs(load) < cap:
            return False
        winding = math.copysign(1.0, load)  # the sense the load resists
        excess = abs(load) - cap
        if excess > 0.0:
            speed = min(1.0, excess / self.spec.stall_current_a) * self.spec.no_load_speed_rpm / 60.0 * TICKS
            self.velocity = -winding * speed
            self.position += self.velocity * dt
            return True
        if (self.goal - self.position) * winding > 0.0:
            self.velocity = 0.0  # stalled: the cap is all the load gets
            return True
        return False

    def mode_follows_position(self) -> bool:
        return self.mem[11] in (3, 4, 5)

    def _step(self, dt: float, vmax: float, amax: float):
        remaining = self.goal - self.position
        if remaining == 0.0 and self.velocity == 0.0:
            return
        # fastest speed from which the profile can still stop at the goal
        v_stop = math.sqrt(2.0 * amax * abs(remaining)) if math.isfinite(amax) else math.inf
        v_want = math.copysign(min(vmax, v_stop), remaining) if remaining else 0.0
        dv = v_want - self.velocity
        if math.isfinite(amax):
            dv = max(-amax * dt, min(amax * dt, dv))
        self.velocity += dv
        step = self.velocity * dt
        reaches = step >= remaining if remaining > 0 else step <= remaining if remaining < 0 else True
        if reaches and (not math.isfinite(amax) or abs(self.velocity) <= 2.0 * amax * dt):
            self.position = self.goal
            self.velocity = 0.0
        else:
            self.position += step  # includes overshooting a goal that came too close to stop for

    def _check_overload(self, now: float):
        drawn = min(abs(self.load_current_a), self.current_cap_a())
        if not self.torque_on or drawn < self.spec.stall_current_a:
            self._overload_since = None
            return
        if self._overload_since is None:
            self._overload_since = now
        elif now - self._overload_since >= 1.0:
            self.raise_hardware_error(0x20)

    def raise_hardware_error(self, bits: int):
        """Latch Hardware Error Status bits; those enabled in Shutdown turn torque off."""
        self._set("Hardware Error Status", self.hardware_error | bits)
        if bits & self.get("Shutdown"):
            self._set("Torque Enable", 0)
            self.velocity = 0.0

    def present_current_units(self) -> int:
        if not self.torque_on:
            return 0
        cap = self.current_cap_a()
        units = round(max(-cap, min(cap, self.load_current_a)) / self.spec.current_unit_a)
        return max(-32768, min(32767, units))

    def _refresh(self, now: float):
        present = round(self.position + self.turn_base) + self.get("Homing Offset")
        vel_units = round(self.velocity / ct.velocity_units_to_ticks_s(1.0))
        self._set("Present Position", max(-2**31, min(2**31 - 1, present)))
        self._set("Present Velocity", vel_units)
        self._set("Position Trajectory", round(self.goal + self.turn_base) + self.get("Homing Offset")
                  if not self.torque_on else present)
        self._set("Velocity Trajectory", vel_units)
        self._set("Present Current", self.present_current_units())
        self._set("Moving", 1 if abs(vel_units) > self.get("Moving Threshold") else 0)
        self._set("Realtime Tick", int((now - self._boot_time) * 1000) % 32768)

    # -- instructions --------------------------------------------------------------------

    def _resolve(self, address: int, length: int):
        """Byte addresses behind a READ/WRITE range (Indirect Data redirected), or None."""
        if address < 0 or length < 0 or address + length > ct.TABLE_SIZE:
            return None
        out = []
        for a in range(address, address + length):
            if a in ct.INDIRECT_DATA:
                target = self.get(f"Indirect Address {ct.INDIRECT_DATA[a]}")
                out.append(target if 0 <= target < ct.TABLE_SIZE else a)
            else:
                out.append(a)
        return out

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """Instruction READ: (error number, data)."""
        addrs = self._resolve(address, length)
        if addrs is None or length == 0:
            return p.ERR_ACCESS, b""
        return p.ERR_NONE, bytes(self.mem[a] for a in addrs)

    def check_write(self, address: int, data: bytes) -> int:
        """The error number a WRITE of ``data`` at ``address`` would get (0: accepted)."""
        addrs = self._resolve(address, len(data))
        if addrs is None or not data:
            return p.ERR_ACCESS
        staged = bytearray(self.mem)
        touched = {}
        for a, b in zip(addrs, data):
            it = ct.OWNER[a]
            if it is None or it.access != ct.RW:
                return p.ERR_ACCESS
            if it.area == ct.EEPROM and self.torque_on:
                return p.ERR_ACCESS
            staged[a] = b
            touched.setdefault(it.name, set()).add(a)
        for name, addrs_of in touched.items():
            it = _T[name]
            if len(addrs_of) != it.size:
                return p.ERR_DATA_LENGTH
            value = it.decode(staged[it.address:it.address + it.size])
            if not it.low <= value <= it.high:
                return p.ERR_DATA_RANGE
            if name == "Operating Mode" and value not in ct.OPERATING_MODES:
                return p.ERR_DATA_RANGE
            if name == "Baud Rate" and value not in ct.BAUD_RATES:
                return p.ERR_DATA_RANGE
            error = self._check_limit(name, value, staged)
            if error:
                return error
        return p.ERR_NONE

    def _check_limit(self, name: str, value: int, staged: bytearray) -> int:
        def cur(item):
            it = _T[item]
            return it.decode(staged[it.address:it.address + it.size])

        if name == "Goal Position" and staged[11] == 3 and \
                not cur("Min Position Limit") <= value <= cur("Max Position Limit"):
            return p.ERR_DATA_LIMIT
        if name == "Goal Current" and abs(value) > cur("Current Limit"):
            return p.ERR_DATA_LIMIT
        if name == "Goal Velocity" and abs(value) > cur("Velocity Limit"):
            return p.ERR_DATA_LIMIT
        if name == "Goal PWM" and abs(value) > cur("PWM Limit"):
            return p.ERR_DATA_LIMIT
        if name in GOAL_ITEMS and self.get("Bus Watchdog") == WATCHDOG_ERROR:
            return p.ERR_DATA_RANGE  # read-only until Bus Watchdog is cleared (e-manual)
        if name == "Bus Watchdog" and (value == WATCHDOG_ERROR or
                                       (value and self.get("Bus Watchdog") == WATCHDOG_ERROR)):
            return p.ERR_DATA_RANGE  # only the firmware sets -1; only 0 clears it
        if name == "Torque Enable" and value == 1 and self.hardware_error:
            return p.ERR_RESULT_FAIL  # only REBOOT re-enables torque after a shutdown
        return p.ERR_NONE

    def write(self, address: int, data: bytes, now: float) -> int:
        """Instruction WRITE: check, then apply with the firmware's side effects."""
        error = self.check_write(address, data)
        if error:
            return error
        self.advance(now)
        addrs = self._resolve(address, len(data))
        before = {"mode": self.mem[11], "torque": self.mem[64]}
        names = []
        for a, b in zip(addrs, data):
            self.mem[a] = b
            it = ct.OWNER[a]
            if it.name not in names:
                names.append(it.name)
        if "Operating Mode" in names and self.mem[11] != before["mode"]:
            # mode change: profile and goals reset, the turn count is dropped (e-manual)
            self._set("Profile Velocity", 0)
            self._set("Profile Acceleration", 0)
            self._set("Goal Current", self.get("Current Limit"))
            self._set("Goal PWM", self.get("PWM Limit"))
            self.turn_base = -TICKS * math.floor(self.position / TICKS)
        if "Torque Enable" in names and self.mem[64] == 1 and before["torque"] == 0:
            # torque on: hold where the shaft is
            self.goal = self.position
            self.velocity = 0.0
            self._set("Goal Position", round(self.position + self.turn_base) + self.get("Homing Offset"))
        if "Goal Position" in names:
            self.goal = self.get("Goal Position") - self.get("Homing Offset") - self.turn_base
        self._refresh(now)
        return p.ERR_NONE

    def reg_write(self, address: int, data: bytes) -> int:
        error = self.check_write(address, data)
        if error:
            return error
        self._registered = (address, bytes(data))
        self._set("Registered Instruction", 1)
        return p.ERR_NONE

    def action(self, now: float) -> int:
        if self._registered is None:
            return p.ERR_INSTRUCTION  # ACTION without REG_WRITE
        address, data = self._registered
        self._registered = None
        self._set("Registered Instruction", 0)
        return self.write(address, data, now)

    def clear_multi_turn(self, now: float) -> int:
        """Instruction CLEAR (0x01 + 'DXL"'): Present Position back within one turn."""
        self.advance(now)
        if abs(self.velocity) > 0 or self.get("Moving"):
            return p.ERR_RESULT_FAIL
        self.turn_base = -TICKS * math.floor(self.position / TICKS)
        self.goal = self.position
        self._refresh(now)
        return p.ERR_NONE


TICKS = ct.TICKS_PER_REV
